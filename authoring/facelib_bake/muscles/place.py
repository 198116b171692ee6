"""Placing a template on a face: fit the face frame to the landmarks, turn every template
point into a model-space point (landmark mean + side-mirrored offset, projected onto the skin,
bony ends pushed inward along the normal), and write the placed rig (schemas/muscles.schema.json).
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from ..mesh.load import FaceMesh
from .frame import FaceFrame, fit_frame
from .skin import Skin, build_skin, check_part_names
from .template import landmarks_used, points_of

RIG_FORMAT = "facelib-muscles"


# eye line to inner-lip centroid on ICT-FaceKit, in IOD: points with "unit": "face_height" scale
# their offsets by this face's height instead of its eye spacing (docs/FACS-MUSCLES.md numbers are in
# ICT's IOD), so a wide-set or narrow face keeps its jaw joint where its depth says
ICT_FACE_HEIGHT_IOD = 1.078


def face_height_scale(lm: dict, frame: FaceFrame) -> float:
    """This face's eye-to-mouth height over ICT-FaceKit's, both in IOD."""
    mouth = [lm[i] for i in range(60, 68) if i in lm] or [lm[i] for i in range(48, 68) if i in lm]
    return float(-frame.to_frame(np.mean(mouth, axis=0))[1]) / ICT_FACE_HEIGHT_IOD


def _point(p: dict, side: str, lm: dict, frame: FaceFrame, skin: Skin) -> np.ndarray:
    w = np.asarray(p.get("weights", [1.0] * len(p["at"])), dtype=np.float64)
    base = (w[:, None] * np.array([lm[i] for i in p["at"]])).sum(0) / w.sum()
    scale = face_height_scale(lm, frame) if p.get("unit") == "face_height" else 1.0
    q = base + scale * frame.side_offset(p["offset"], side)
    if p["surface"] == "free":
        return q
    pt, n = skin.project(q, frame.axes[2], 0.5 * frame.iod)
    if p["surface"] == "bone":
        pt = pt - n * p["depth"] * frame.iod
    return pt


def _eye_centre(ids, lm):
    eye = list(range(36, 42)) if min(ids) < 42 else list(range(42, 48))
    return np.mean([lm[i] for i in eye], axis=0)


def place_muscle(m: dict, lm: dict, frame: FaceFrame, skin: Skin) -> dict:
    g, side, iod = m["geometry"], m["side"], frame.iod
    pts = {k: _point(p, side, lm, frame, skin) for k, p in points_of(g)}
    t = m["type"]
    if t == "linear":
        length = float(np.linalg.norm(pts["insertion"] - pts["attachment"]))
        if length <= 1e-6 * iod:
            raise FaceLibError(f"{m['name']}: attachment and insertion coincide on this face", "muscles.degenerate")
        geo = {"attachment": pts["attachment"], "insertion": pts["insertion"], "rs": g["rs"] * length,
               "rf": g["rf"] * length, "zone_deg": g["zone_deg"]}
    elif t == "sheet":
        d = frame.side_offset(g["direction"], side)
        geo = {"insertion": pts["insertion"], "direction": d / np.linalg.norm(d), "length": g["length"] * iod,
               "half_width": g["half_width"] * iod, "taper": g["taper"], "depth": g["depth"] * iod}
    elif t == "sphincter":
        geo = {"centre": pts["centre"], "semi_axes": [a * iod for a in g["semi_axes"]], "inner": g["inner"],
               "gain": g["gain"], "depth": g["depth"] * iod}
    elif t == "lid":
        from .openings import lid_margins
        mid = _eye_centre(g["margin"], lm)
        coarse = np.array([lm[i] for i in g["margin"]])
        upper = bool(coarse[1:-1].mean(0) @ frame.axes[1] > mid @ frame.axes[1])
        margin, opposite, _ = lid_margins(skin, g["margin"], lm, frame)
        geo = {"pivot": pts["pivot"], "margin": margin, "opposite": opposite, "radius": g["radius"] * iod,
               "angle_deg": g["angle_deg"], "opening_mid": mid, "upper": upper}
        if "close" in g:
            geo["close"] = g["close"]
    elif t == "jaw":
        tilt = np.radians(g["teeth_plane"]["tilt_deg"])
        geo = {"hinge": pts["hinge"], "angle_deg": g["angle_deg"], "slide": g["slide"] * iod,
               "lip_line": np.array([np.mean([lm[i] for i in grp], axis=0) for grp in g["lip_line"]]),
               "region": {"centre": pts["region.centre"], "semi_axes": [a * iod for a in g["region"]["semi_axes"]],
                          "inner": g["region"]["inner"]},
               "teeth_plane": {"point": pts["teeth_plane.point"],
                               "normal": np.cos(tilt) * frame.axes[1] + np.sin(tilt) * frame.axes[2]},
               "lip_blend": g["lip_blend"] * iod, "corner_rise": g["corner_rise"]}
    else:  # the schema admits no other type
        raise FaceLibError(f"{m['name']}: unknown muscle type {t!r}", "template.invalid")
    facs = [a + (side if side in "RL" else "") for a in m["facs"]]
    out = {"name": m["name"], "muscle": m["muscle"], "side": side, "type": t, "facs": facs,
           "arkit": "+".join(m["arkit"]), "geometry": _jsonable(geo)}
    if "strength" in m:
        out["strength"] = m["strength"] * iod
    return out


def _jsonable(v):
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def mouth_centre(landmarks: dict) -> np.ndarray:
    pts = [landmarks[i] for i in range(60, 68) if i in landmarks] or [landmarks[i] for i in range(48, 68) if i in landmarks]
    return np.mean(pts, axis=0)


def place(mesh: FaceMesh, template: dict, landmarks: dict[int, np.ndarray], landmark_source: str,
          parts: dict[str, list[str]] | None = None) -> dict:
    """The placed rig for `mesh` (a dict valid against schemas/muscles.schema.json). parts:
    {"skin": [...], "jaw": [...]} named by the user (--parts), else found (skin.build_skin)."""
    need = set()
    for m in template["muscles"]:
        need |= landmarks_used(m)
    missing = sorted(need - set(landmarks))
    if missing:
        raise FaceLibError(
            f"the template needs landmarks {missing} that {landmark_source} does not give; supply all 68 iBUG points "
            "with --landmarks FILE (a JSON list of 68 vertex indices or [x, y, z] positions)", "muscles.landmarks_missing")
    frame = fit_frame(landmarks)
    parts = parts or {}
    for role, names in parts.items():
        check_part_names(mesh, names, f"--parts {role}=")
    skin = build_skin(mesh, np.array(list(landmarks.values())), skin_parts=parts.get("skin"),
                      jaw_parts=parts.get("jaw"), frame=frame, mouth=mouth_centre(landmarks))
    muscles = [place_muscle(m, landmarks, frame, skin) for m in template["muscles"]]
    return {"format": RIG_FORMAT, "version": 1, "template": template["name"], "mesh": mesh.source,
            "frame": frame.to_json(), "skin_parts": skin.parts, "jaw_parts": skin.jaw_parts,
            "landmarks": {"source": landmark_source, "points": {str(k): np.asarray(v).tolist() for k, v in sorted(landmarks.items())}},
            "muscles": muscles}
