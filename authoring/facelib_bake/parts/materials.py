"""A model's own parts by material name (ICT-FaceKit: sclera, iris, teeth, gums+tongue, lashes, …).

Each part (usemtl material / glTF material) gets one FaceLib material kind from its name;
the face glb then carries `_MATERIAL` (the index into `geometry.materials`) per vertex so
the runtime shades each with its own material instead of skin everywhere. Eyes found this
way also get a side, a centre of rotation and a rest axis, so the runtime turns them with the
gaze (eye_ball below).
"""
from __future__ import annotations

import re

import numpy as np

# first match wins; names are matched lower-case
RULES = [
    (r"occlusion|eyeblend|eye_blend|lacrimal|tear", "hidden"),   # shadow / wetness helper strips
    (r"lash|brow", "hidden"),     # hair cards: drawn opaque they read as thick black rings
    (r"iris|pupil|cornea|sclera|eyeball|^eye(s)?$|[^a-z]eye(ball)?[^a-z]?$", "eye"),
    (r"teeth|tooth", "teeth"),
    (r"gum", "gums"),
    (r"tongue", "tongue"),
    (r"mouth|cavity|socket", "mouth"),
]
KINDS = ("skin", "eye", "teeth", "gums", "tongue", "mouth", "lashes", "hidden")
# sRGB albedo by kind; an iris (by name) is brown, a sclera white
COLOUR = {"skin": (0.80, 0.60, 0.50), "eye": (0.92, 0.90, 0.86), "teeth": (0.93, 0.90, 0.80),
          "gums": (0.80, 0.42, 0.44), "tongue": (0.78, 0.38, 0.40), "mouth": (0.16, 0.05, 0.05),
          "lashes": (0.10, 0.07, 0.06), "hidden": (0.0, 0.0, 0.0)}
IRIS = (0.30, 0.20, 0.11)
# kinds that move rigidly (the jaw carries the lower teeth, gums and tongue; the skull the
# upper): the bake holds their maps in the model axes (bake.displacement_frames) and the atlas
# does not grow their charts (uv/deform_atlas)
RIGID_KINDS = ("teeth", "gums", "tongue")


def kind_of(part: str) -> str:
    p = part.lower()
    for pat, kind in RULES:
        if re.search(pat, p):
            return kind
    return "skin"


def fit_sphere(P: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere |p − c|² = r² (linear in c and r² − |c|²)."""
    A = np.c_[2 * P, np.ones(len(P))]
    b = np.sum(P * P, axis=1)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = x[:3]
    return c, float(np.sqrt(max(x[3] + c @ c, 0.0)))


CORNEA_CAP_DEG = 45.0   # the cornea bulges out of the ball within this angle of the iris axis


def eye_ball(sclera: np.ndarray, iris: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """-> (centre, radius, rest axis) of an eyeball: the sphere through its sclera outside the
    cornea's cap (ICT-FaceKit's cornea stands 0.22 cm proud of the ball: fitted with it, the
    centre sits 0.09 cm forward, and the eye turned about it would swing out of its socket),
    refitted until the cap stops changing; the axis points from the centre to the pupil."""
    c, r = fit_sphere(sclera)
    keep = np.ones(len(sclera), bool)
    for _ in range(5):
        axis = pupil_axis(iris, c, r)
        Q = sclera - c
        new = Q @ axis < np.cos(np.radians(CORNEA_CAP_DEG)) * np.linalg.norm(Q, axis=1)
        if new.sum() < 10 or (new == keep).all():
            break
        keep = new
        c, r = fit_sphere(sclera[keep])
    return c, r, pupil_axis(iris, c, r)


def pupil_axis(iris: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """The direction from the centre to the pupil: the iris vertices within 0.3 r of the axis,
    refitted from the iris's mean (ICT-FaceKit's iris mesh reaches further on the temple side:
    its mean lies 3.9° off its pupil)."""
    axis = iris.mean(0) - c
    for _ in range(10):
        axis /= np.linalg.norm(axis)
        Q = iris - c
        near = np.linalg.norm(Q - np.outer(Q @ axis, axis), axis=1) < 0.3 * r
        if near.sum() < 3:
            break
        axis = Q[near].mean(0)
    return axis / np.linalg.norm(axis)


def model_materials(mesh) -> tuple[list[dict], np.ndarray] | None:
    """-> (materials entries, (N,) material index per render vertex), or None when every part
    is skin (nothing to tell apart: the manifest stays as before)."""
    kinds = [kind_of(p) for p in mesh.parts]
    if all(k == "skin" for k in kinds):
        return None
    vp = mesh.vertex_part()
    entries = []
    mid_x = float(np.median(mesh.positions[:, 0]))
    eye_parts = [i for i, k in enumerate(kinds) if k == "eye"]
    for i, (p, k) in enumerate(zip(mesh.parts, kinds)):
        e = {"part": p, "material": k, "colour": list(IRIS if k == "eye" and "iris" in p.lower() else COLOUR[k])}
        if k == "eye":
            e["side"] = _side(p, mesh.positions[vp == i], mid_x)
        entries.append(e)
    # one eyeball per side: its sclera (or all its eye parts when none is named sclera)
    for side in ("left", "right"):
        ids = [i for i in eye_parts if entries[i]["side"] == side]
        fit = [i for i in ids if "sclera" in mesh.parts[i].lower()] or ids
        iris = [i for i in ids if "iris" in mesh.parts[i].lower()] or ids
        if ids:
            c, r, axis = eye_ball(mesh.positions[np.isin(vp, fit)], mesh.positions[np.isin(vp, iris)])
            for i in ids:
                entries[i].update(centre=[float(x) for x in c], radius=r, axis=[float(x) for x in axis])
    per_vertex = np.maximum(vp, 0).astype(np.float64)
    _cornea(mesh, entries, vp, per_vertex)
    return entries, per_vertex


def _cornea(mesh, entries, vp, per_vertex):
    """A sclera mesh that also covers the iris (ICT-FaceKit: the cornea is part of it) would
    hide the iris drawn opaque: its vertices in front of the iris disc (closer to the eye's
    axis than the iris's radius) become a hidden 'cornea' entry; the iris mesh's outer ring
    is coloured as sclera and its centre as the pupil."""
    for side in ("left", "right"):
        sclera = [i for i, e in enumerate(entries) if e.get("side") == side and "sclera" in e["part"].lower()]
        iris = [i for i, e in enumerate(entries) if e.get("side") == side and "iris" in e["part"].lower()]
        if not sclera or not iris or "centre" not in entries[sclera[0]]:
            continue
        c = np.asarray(entries[sclera[0]]["centre"])
        Pi = mesh.positions[np.isin(vp, iris)] - c
        axis = np.asarray(entries[sclera[0]]["axis"])
        perp = lambda Q: np.linalg.norm(Q - np.outer(Q @ axis, axis), axis=1)
        r_iris = float(np.quantile(perp(Pi), 0.98))      # the iris disc's radius about the axis
        sel = np.isin(vp, sclera)
        Ps = mesh.positions - c
        front = sel & (Ps @ axis > 0) & (perp(Ps) < r_iris)
        if front.any():
            entries.append(dict(entries[sclera[0]], part=f"{entries[sclera[0]]['part']} (cornea)",
                                material="hidden", colour=[0.0, 0.0, 0.0]))   # turns with the ball
            per_vertex[front] = len(entries) - 1
        # an untextured iris mesh covers more than the iris: past a human iris (0.49 of the
        # eyeball's radius from the axis) it is sclera, inside 0.15 the pupil
        r_eye = float(entries[sclera[0]].get("radius", 1.0))
        on_iris = np.isin(vp, iris)
        d = perp(Ps)
        for name, mask, colour in (("sclera", on_iris & (d > 0.49 * r_eye), COLOUR["eye"]),
                                   ("pupil", on_iris & (d < 0.15 * r_eye), (0.02, 0.02, 0.025))):
            if mask.any():
                e = {k: v for k, v in entries[iris[0]].items() if k != "colour"}
                entries.append(dict(e, part=f"{entries[iris[0]]['part']} ({name})", colour=list(colour)))
                per_vertex[mask] = len(entries) - 1


def _side(name: str, P: np.ndarray, mid_x: float) -> str:
    n = name.lower()
    if re.search(r"left|_l$|\.l$", n):
        return "left"
    if re.search(r"right|_r$|\.r$", n):
        return "right"
    return "left" if len(P) and P[:, 0].mean() > mid_x else "right"   # the subject's left is +X


def own_kinds(entries: list[dict] | None) -> set[str]:
    return {e["material"] for e in entries or []}
