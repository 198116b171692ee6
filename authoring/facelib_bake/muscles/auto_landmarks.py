"""Landmarks found on a face with eye and mouth holes (no landmark file needed).

1. The eye and mouth openings are searched on every part (mesh/face_openings.py: a head or a
   whole character, helper geometry beside it, sizes and spacing plausible for a face, near
   the top of the mesh); nothing plausible is an error that names what was found.
2. A first frame from the holes' centroids; "out of the face" is the mean vertex normal there,
   which also tells the subject's right eye from the left.
3. From the loops, in that frame: eye corners (extreme x) and the lid points at 1/3 and 2/3
   between them (36-47); mouth corners and the lip points at 1/4, 1/2, 3/4 (60-67; 48 and 54
   are taken equal to the inner corners 60 and 64, since the hole is the lip line).
4. From the surface, in the refitted frame: nose tip (30) = the most forward point on the
   midline between eyes and mouth; chin (8) = the midline point furthest down-and-forward
   below the mouth; brows (17-26) = surface points above the eye corners at the heights the
   ICT-FaceKit landmarks have (docs/FACS-MUSCLES.md: frame units), projected onto the skin.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from ..mesh.load import FaceMesh
from .frame import fit_frame
from .skin import build_skin

HOW_TO = ("supply the 68 iBUG landmarks with --landmarks FILE (a JSON list of 68 vertex indices or [x, y, z] "
          "positions, null where unknown)")
# brows on ICT-FaceKit, frame units: x as a fraction t from the inner (0) to the outer (1) eye
# corner, height above the higher upper-lid point
BROW = {17: (1.517, 0.252), 18: (1.179, 0.324), 19: (0.744, 0.332), 20: (0.219, 0.296), 21: (-0.249, 0.245)}
BROW_L = {17: 26, 18: 25, 19: 24, 20: 23, 21: 22}


def _part_triangles(mesh: FaceMesh, part: int):
    """Positions (welded within the part) and triangles of one part."""
    F = mesh.weld[mesh.faces[mesh.face_part == part]]
    ids, Fl = np.unique(F, return_inverse=True)
    rep = np.zeros(int(mesh.weld.max()) + 1, dtype=np.int64)
    rep[mesh.weld] = np.arange(len(mesh.weld))
    return mesh.positions[rep[ids]], Fl.reshape(-1, 3)


def _chain_points(q, lo_corner, hi_corner, upper, fracs):
    """Loop points (frame coords q) on one side of the corner line nearest the given x fractions."""
    a, b = q[lo_corner], q[hi_corner]
    t = (q[:, 0] - a[0]) / (b[0] - a[0])
    line_y = a[1] + t * (b[1] - a[1])
    side = (q[:, 1] > line_y) if upper else (q[:, 1] < line_y)
    side &= (t > 0) & (t < 1)
    if not side.any():
        return None
    idx = np.nonzero(side)[0]
    return [int(idx[np.argmin(np.abs(t[idx] - f))]) for f in fracs]


def landmarks_from_holes(mesh: FaceMesh, units: str | None = None) -> dict[int, np.ndarray]:
    from ..mesh.face_openings import FaceNotFound, require_face
    try:
        face = require_face(mesh, units)
    except FaceNotFound as e:
        raise FaceLibError(f"cannot find landmarks automatically: {e}; the template needs eyes (36-47), mouth "
                           f"(48, 54, 60-67), nose tip (30), chin (8) and brows (17-26): {HOW_TO}",
                           "muscles.landmarks_missing") from e
    part = face.eyes[0].part
    V, F = _part_triangles(mesh, part)
    loops = [mesh.positions[o.loop] for o in (face.eyes[0], face.eyes[1], face.mouth)]
    a, b, mo = 0, 1, 2
    ea, eb, mc = (L.mean(0) for L in loops)
    # outward: mean vertex normal near the eyes and mouth
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    cen = V[F].mean(1)
    c = (ea + eb + mc) / 3
    near = np.linalg.norm(cen - c, axis=1) < 1.5 * np.linalg.norm(eb - ea)
    n_out = fn[near].sum(0)
    y = 0.5 * (ea + eb) - mc
    if np.cross(eb - ea, y) @ n_out < 0:
        a, b = b, a
        ea, eb = eb, ea
    from .frame import FaceFrame
    x = (eb - ea) / np.linalg.norm(eb - ea)
    y = y - x * (y @ x)
    y /= np.linalg.norm(y)
    fr = FaceFrame(0.5 * (ea + eb), np.stack([x, y, np.cross(x, y)]), float(np.linalg.norm(eb - ea)))
    lm = {}

    def eye(pts, corner_lo, corner_hi, up, down):
        q = fr.to_frame(pts)
        lo, hi = int(np.argmin(q[:, 0])), int(np.argmax(q[:, 0]))
        u = _chain_points(q, lo, hi, True, [1 / 3, 2 / 3])
        d = _chain_points(q, lo, hi, False, [1 / 3, 2 / 3])
        if u is None or d is None:
            raise FaceLibError(f"an eye hole has no upper or lower lid edge: {HOW_TO}", "muscles.landmarks_missing")
        lm[corner_lo], lm[corner_hi] = pts[lo], pts[hi]
        for k, i in zip(up, u):
            lm[k] = pts[i]
        for k, i in zip(down, d):
            lm[k] = pts[i]

    # subject's right eye (smaller x): 36 lateral = lo, 39 medial = hi; 37/38 upper, 41/40 lower from 36
    eye(loops[a], 36, 39, (37, 38), (41, 40))
    # left eye: 42 medial = lo, 45 lateral = hi; 43/44 upper, 47/46 lower from 42
    eye(loops[b], 42, 45, (43, 44), (47, 46))
    q = fr.to_frame(loops[mo])
    lo, hi = int(np.argmin(q[:, 0])), int(np.argmax(q[:, 0]))
    u = _chain_points(q, lo, hi, True, [0.25, 0.5, 0.75])
    d = _chain_points(q, lo, hi, False, [0.25, 0.5, 0.75])
    if u is None or d is None:
        raise FaceLibError(f"the mouth hole has no upper or lower lip edge: {HOW_TO}", "muscles.landmarks_missing")
    ml = loops[mo]
    lm[60], lm[64] = ml[lo], ml[hi]
    lm[48], lm[54] = lm[60], lm[64]
    for k, i in zip((61, 62, 63), u):
        lm[k] = ml[i]
    for k, i in zip((67, 66, 65), d):
        lm[k] = ml[i]
    return complete_from_surface(mesh, lm, [mesh.parts[part]])


def _chin(V, q, n, mid, y66):
    """Menton (8): walking down the midline profile from 0.3 IOD below the lip line (past the lower
    lip's underside), the first point whose normal faces mostly down (else the most downward one)
    before the profile turns to face forward again (the neck)."""
    best, best_ny, seen_under = None, 0.0, False
    for y in np.arange(y66 - 0.3, y66 - 1.3, -0.05):   # from below the lower lip
        s = mid & (np.abs(q[:, 1] - y) < 0.025) & (n[:, 2] > -0.3)
        if not s.any():
            continue
        i = np.nonzero(s)[0][np.argmax(q[s, 2])]       # the profile: front-most point at this height
        if n[i, 1] < -0.5:
            seen_under = True
        elif seen_under and n[i, 2] > 0.85:
            break                                      # the neck
        if n[i, 1] < best_ny:
            best, best_ny = i, n[i, 1]
        if n[i, 1] < -0.85:
            break
    if best is None:
        raise FaceLibError(f"no chin found below the mouth (no downward-facing midline surface): {HOW_TO}",
                           "muscles.landmarks_missing")
    return V[best]


def complete_from_surface(mesh: FaceMesh, lm: dict, skin_parts: list[str]) -> dict:
    """Add nose tip (30), chin (8) and brows (17-26) to eye and mouth landmarks, from the surface."""
    lm = dict(lm)
    fr = fit_frame(lm)
    skin = build_skin(mesh, np.array(list(lm.values())), skin_parts=skin_parts)
    V = skin.P[skin.is_skin]
    qv = fr.to_frame(V)
    y62, y66 = fr.to_frame(lm[62])[1], fr.to_frame(lm[66])[1]
    mid = np.abs(qv[:, 0]) < 0.08
    nose = mid & (qv[:, 1] < -0.15) & (qv[:, 1] > y62 + 0.15)
    if not nose.any():
        raise FaceLibError(f"no midline surface between the eyes and the mouth: {HOW_TO}", "muscles.landmarks_missing")
    lm[30] = V[np.nonzero(nose)[0][np.argmax(qv[nose, 2])]]
    lm[8] = _chin(V, qv, skin.N[skin.is_skin] @ fr.axes.T, mid, y66)
    for side, (inner, outer, top) in {"R": (39, 36, (37, 38)), "L": (42, 45, (43, 44))}.items():
        qi, qo = fr.to_frame(lm[inner]), fr.to_frame(lm[outer])
        ytop = max(fr.to_frame(lm[t])[1] for t in top)
        for k, (t, h) in BROW.items():
            idx = k if side == "R" else BROW_L[k]
            p = fr.to_model([qi[0] + t * (qo[0] - qi[0]), ytop + h, 0.2])
            lm[idx] = skin.project(p, fr.axes[2], 0.5 * fr.iod)[0]
    return lm
