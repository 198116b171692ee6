"""Where the face is: the skin part, its eye and mouth openings, and the face region.

The openings are boundary loops of the skin part (libigl `boundary_loop_all` on the
welded skin triangles). On ICT-FaceKit the skin part (M_Face) ends at the eye and mouth
openings, which other parts (the sockets in M_BackHead) close from behind: the loops of
M_Face alone are exactly the openings. A closed head (Lee Perry-Smith) has none, and then
the face region is estimated from the nose tip (the most forward point, +Z forward, +Y up,
as docs/DESIGN.md §2.3 fixes the axes).

The face region is an elliptic cylinder along +Z in the face's own proportions, measured
in eye distances `e` (from the eye openings, or estimated as 0.42 × the head's width at
the nose): ±1.0 e across from the midline, from 0.9 e under the mouth to 0.9 e over the
eyes, in front of the plane 0.8 e behind the eyes. It is where the skin moves most and where a UV seam
would tear the skin simulation.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..findings import Finding
from .load import FaceMesh

SKIN_NAMES = ("face", "skin", "head", "body")


@dataclass
class FaceRegion:
    skin_part: int                          # index into mesh.parts
    eyes: list[np.ndarray] = field(default_factory=list)    # render-vertex loops, (right, left) of the subject when found
    mouth: np.ndarray | None = None
    other_holes: list[np.ndarray] = field(default_factory=list)
    outer: list[np.ndarray] = field(default_factory=list)   # the skin's outer boundary (neck, face rim)
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))   # (x mid, eye height, eye depth)
    eye_distance: float = 0.0
    mouth_y: float = 0.0
    how: str = ""                           # "openings" or "nose"
    why: str = ""                           # no face found: the openings seen and why they are not one
    vertex_mask: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))   # (N,) render vertices in the region


def skin_part(mesh: FaceMesh) -> int:
    """The part that is the face's skin: the largest one named like skin, else the largest."""
    counts = np.bincount(mesh.face_part, minlength=len(mesh.parts))
    named = [i for i, p in enumerate(mesh.parts)
             if any(k in p.lower() for k in SKIN_NAMES) and "back" not in p.lower() and counts[i] > 0]
    pool = named or list(range(len(mesh.parts)))
    return max(pool, key=lambda i: counts[i])


def boundary_loops(mesh: FaceMesh, faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of the welded triangles `faces` (render-vertex ids, one per welded vertex)."""
    import igl
    corners = mesh.faces[faces].ravel()
    _, first, local = np.unique(mesh.weld[corners], return_index=True, return_inverse=True)
    local = local.reshape(-1, 3)
    try:
        loops = igl.boundary_loop_all(local.astype(np.int64))
    except Exception:   # libigl refuses some non-manifold input; then no loops are trusted
        return []
    rep = corners[first].astype(np.int64)        # each welded vertex's first render vertex
    return [rep[np.asarray(L, dtype=np.int64)] for L in loops if len(L) >= 3]


def _plausible_pair(a: np.ndarray, b: np.ndarray, top: float) -> bool:
    """Two loops that could be a face's eyes by themselves (face_openings.py's pair rules)."""
    d = float(np.linalg.norm(a.mean(0) - b.mean(0)))
    pa = float(np.linalg.norm(a - np.roll(a, 1, axis=0), axis=1).sum())
    pb = float(np.linalg.norm(b - np.roll(b, 1, axis=0), axis=1).sum())
    return (d > 0 and 1 / 1.7 < pa / pb < 1.7 and all(0.2 * d < np.ptp(v[:, 0]) < 0.8 * d for v in (a, b))
            and top - 0.5 * (a.mean(0)[1] + b.mean(0)[1]) < 4.0 * d)


def find_face_region(mesh: FaceMesh, units: str | None = None) -> FaceRegion:
    """The face region; the openings are searched on every part (face_openings.py: a whole
    character, helper geometry beside it), the file's declared units used when it has them."""
    from .face_openings import find_face_openings
    from .load import declared_units
    if units is None and mesh.source:
        units = declared_units(mesh.source)
    found = find_face_openings(mesh, None if units == "unit" else units)
    sp = found.eyes[0].part if found.eyes else skin_part(mesh)
    faces = np.nonzero(mesh.face_part == sp)[0]
    region = FaceRegion(skin_part=sp)
    region.why = found.why
    P = mesh.positions
    skin_v = np.unique(mesh.faces[faces])
    lo, hi = P[skin_v].min(0), P[skin_v].max(0)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    mid_x = 0.5 * (lo[0] + hi[0])

    holes = []
    for L in boundary_loops(mesh, faces):
        d = float(np.linalg.norm(P[L].max(0) - P[L].min(0)))
        if d > 0.5 * diag:
            region.outer.append(L)
        elif d > 0.02 * diag:
            holes.append(L)
        else:
            region.other_holes.append(L)

    centres = [P[L].mean(0) for L in holes]
    straddle = [P[L][:, 0].min() < mid_x < P[L][:, 0].max() for L in holes]
    best = None
    if found.eyes:
        key = {frozenset(L.tolist()): i for i, L in enumerate(holes)}
        ids = [key.get(frozenset(o.loop.tolist())) for o in found.eyes + [found.mouth]]
        if None not in ids:
            region.eyes, region.mouth = [holes[ids[0]], holes[ids[1]]], holes[ids[2]]
            region.other_holes += [h for i, h in enumerate(holes) if i not in ids]
            holes, best = [], None
    for i in range(len(holes)):
        for j in range(len(holes)):
            if straddle[i] or straddle[j] or centres[i][0] >= mid_x or centres[j][0] <= mid_x:
                continue
            dx = centres[j][0] - centres[i][0]
            # no face was found: an eye pair is still only one of a face's size (a pair of
            # holes half a body apart is not)
            if not _plausible_pair(P[holes[i]], P[holes[j]], float(P[:, 1].max())):
                continue
            if abs(centres[j][1] - centres[i][1]) < 0.5 * dx and (best is None or dx > best[0]):
                best = (dx, i, j)
    used = set()
    if best:
        region.eyes = [holes[best[1]], holes[best[2]]]
        used = {best[1], best[2]}
    eye_y = np.mean([P[L][:, 1].mean() for L in region.eyes]) if region.eyes else None
    mouths = [i for i in range(len(holes)) if straddle[i] and i not in used
              and (eye_y is None or centres[i][1] < eye_y)]
    if mouths and eye_y is not None:
        # the mouth sits about 1.2 eye distances under the eyes (0.5..2 allowed): not the
        # neck opening further down, not the nostrils just under the eyes
        e = best[0]
        mouths = [i for i in mouths if eye_y - 2.0 * e < centres[i][1] < eye_y - 0.5 * e]
        pick = (lambda i: abs(centres[i][1] - (eye_y - 1.2 * e))) if mouths else None
    else:
        pick = lambda i: -np.ptp(P[holes[i]][:, 0])     # no eyes to measure from: the widest
    if mouths:
        m = min(mouths, key=pick)
        region.mouth = holes[m]
        used.add(m)
    region.other_holes += [holes[i] for i in range(len(holes)) if i not in used]

    if region.eyes:
        cl, cr = P[region.eyes[0]].mean(0), P[region.eyes[1]].mean(0)
        e = float(np.linalg.norm(cr - cl))
        region.centre = np.array([mid_x, 0.5 * (cl[1] + cr[1]), 0.5 * (cl[2] + cr[2])])
        region.mouth_y = float(P[region.mouth][:, 1].mean()) if region.mouth is not None else region.centre[1] - 1.05 * e
        region.how = "openings"
    else:
        nose = P[skin_v[np.argmax(P[skin_v, 2])]]
        band = skin_v[np.abs(P[skin_v, 1] - nose[1]) < 0.05 * (hi[1] - lo[1])]
        width = float(np.ptp(P[band, 0])) if len(band) else float(hi[0] - lo[0])
        e = 0.42 * width
        region.centre = np.array([nose[0], nose[1] + 0.5 * e, nose[2] - 0.6 * e])
        region.mouth_y = float(nose[1] - 0.55 * e)
        region.how = "nose"
    region.eye_distance = e
    if not e > 0:          # a flat or degenerate "face": no region to speak of
        region.vertex_mask = np.zeros(mesh.n_vertices, bool)
        return region
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    y_lo, y_hi = region.mouth_y - 0.9 * e, region.centre[1] + 0.9 * e
    cy, hy = 0.5 * (y_lo + y_hi), 0.5 * (y_hi - y_lo)
    inside = ((((x - region.centre[0]) / e) ** 2 + ((y - cy) / hy) ** 2 < 1.0)
              & (z > region.centre[2] - 0.8 * e))
    region.vertex_mask = inside & (mesh.vertex_part() == sp)
    return region


def check_holes(mesh: FaceMesh, region: FaceRegion) -> list[Finding]:
    skin = mesh.parts[region.skin_part]
    out = []
    if not region.eyes:
        out.append(Finding("face.no_eye_holes", "warning",
                           f"the skin ({skin}) has no eye openings (boundary loops left and right of the "
                           "midline): the eyelids cannot part from the eyeballs, and `muscles` cannot find "
                           "the eye landmarks from the mesh (paper §4.1)",
                           "cut the eye openings (delete the faces over the eyes), or give `facelib-bake "
                           "muscles` a landmark file" + (f" (face search: {region.why})" if region.why else ""),
                           count=1, part=skin))
    if region.mouth is None:
        out.append(Finding("face.no_mouth_hole", "warning",
                           f"the skin ({skin}) has no mouth opening (a boundary loop across the midline "
                           "below the eyes): the lips cannot part, a jaw-open shape stretches the skin "
                           "across the mouth, and `muscles` cannot find the mouth landmarks",
                           "cut the mouth open between the lips (`facelib-bake open MESH --landmarks FILE --out "
                           "OUT.obj` does it along the lip line), or give `facelib-bake muscles` a landmark file",
                           count=1, part=skin))
    found = ([f"eyes ({len(region.eyes[0])} and {len(region.eyes[1])} vertices, {region.eye_distance:.3g} units apart)"]
             if region.eyes else []) + ([f"mouth ({len(region.mouth)} vertices)"] if region.mouth is not None else [])
    if found:
        verts = np.concatenate(region.eyes + ([region.mouth] if region.mouth is not None else []))
        out.append(Finding("face.openings", "info",
                           f"openings of the skin ({skin}): {', '.join(found)}"
                           + (f"; {len(region.other_holes)} other holes" if region.other_holes else ""),
                           "nothing to do", count=len(found), vertices=verts, part=skin))
    return out
