"""Finding the face's eye and mouth openings anywhere on a mesh: a head, or a whole character
with arms, legs, clothes, helper geometry beside it (issue 10).

Every boundary loop of every part is a candidate opening. A face is two eye openings and a
mouth opening that

- lie on one connected piece of surface (parts touching at shared positions count as one), so
  helper objects floating beside the character, and pieces hidden inside it, cannot pair up
  with the face;
- look like a face, in units of the eye spacing d (centre to centre): eyes of similar size
  (perimeters within a factor 1.7), each 0.2-0.8 d wide, level (height difference < 0.35 d);
  a mouth centred under them (< 0.35 d aside), 0.6-1.8 d below the eye line, 0.3-1.5 d wide;
- sit at the top of the mesh along +Y (docs/DESIGN.md §2.3: +Y up, +Z forward): the eye line less
  than 4 d under the mesh's top, and the openings face forward (their mean surface normal has
  z > 0);
- when the model's units are known, are a human face's size: d = 40-90 mm (mean ≈ 63 mm).

Of the plausible triples the most typical wins (mouth 1.1 d under the eyes, eyes 0.45 d wide,
all three in one part: ICT's eye-occlusion liners have eye-like loops just inside the lids).
When none is plausible, `FaceNotFound` names the openings that were found and why the best of
them failed, so the user can tell a missing face from a face the search did not expect.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import FaceLibError
from .load import FaceMesh

MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "dm": 100.0, "m": 1000.0, "in": 25.4}
IOD_MM = (40.0, 90.0)   # adult and child inter-ocular (pupil) distance, roughly 63 ± 25%
MIN_PERIMETER = 0.01    # of the mesh's diagonal: smaller loops are not considered


@dataclass
class Opening:
    loop: np.ndarray        # render-vertex ids, in loop order
    part: int
    piece: int              # connected piece of surface (by position, across parts)
    centre: np.ndarray
    width: float            # extent along x (model units)
    perimeter: float
    normal: np.ndarray      # mean outward normal of the skin around it


@dataclass
class FaceOpenings:
    eyes: list[Opening] = field(default_factory=list)   # subject's right (smaller x), left
    mouth: Opening | None = None
    candidates: int = 0                                  # openings considered
    why: str = ""                                        # when not found: what was found and why not a face


class FaceNotFound(FaceLibError):
    def __init__(self, message: str):
        super().__init__(message, "face.not_found")


def _pieces(mesh: FaceMesh) -> np.ndarray:
    """(N,) connected piece of each render vertex, joining parts where they share positions."""
    from ..muscles.skin import position_pieces

    _, key = np.unique(mesh.positions, axis=0, return_inverse=True)
    return position_pieces(key.ravel(), np.asarray(mesh.faces, dtype=np.int64))


def _vertex_normals(mesh: FaceMesh) -> np.ndarray:
    P, F = mesh.positions, mesh.faces
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    N = np.zeros_like(P)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    return N


def openings(mesh: FaceMesh) -> list[Opening]:
    from .face_region import boundary_loops
    piece = _pieces(mesh)
    N = _vertex_normals(mesh)
    P = mesh.positions
    used = np.unique(mesh.faces)
    diag = float(np.linalg.norm(P[used].max(0) - P[used].min(0))) or 1.0
    out = []
    for part in range(len(mesh.parts)):
        faces = np.nonzero(mesh.face_part == part)[0]
        if not len(faces):
            continue
        ring_faces = None
        for L in boundary_loops(mesh, faces):
            V = P[L]
            per = float(np.linalg.norm(V - np.roll(V, 1, axis=0), axis=1).sum())
            if per < MIN_PERIMETER * diag:      # lash strips, cracks: no eye or mouth is that small
                continue
            if ring_faces is None:
                ring_faces = mesh.faces[faces]
            # the outward normal around the opening: the part's vertices within one opening
            # width of its centre (a loop's own normals are half inside)
            c = V.mean(0)
            w = float(np.ptp(V[:, 0])) or per / np.pi
            near = np.unique(ring_faces)
            near = near[np.linalg.norm(P[near] - c, axis=1) < w]
            n = N[near].sum(0)
            out.append(Opening(L, part, int(piece[L[0]]), c, float(np.ptp(V[:, 0])), per,
                               n / (np.linalg.norm(n) or 1.0)))
    return out


def _describe(o: Opening) -> str:
    return f"{o.perimeter:.3g} round at ({o.centre[0]:.3g}, {o.centre[1]:.3g}, {o.centre[2]:.3g})"


def find_face_openings(mesh: FaceMesh, units: str | None = None) -> FaceOpenings:
    """The face's eyes and mouth (see the module doc); FaceOpenings with no eyes when none is
    plausible, its `why` saying what was found."""
    cands = openings(mesh)
    res = FaceOpenings(candidates=len(cands))
    P = mesh.positions
    top = float(P[:, 1].max())
    scale = MM_PER_UNIT.get(units or "", None)
    best, reasons = None, {}

    def reject(why):
        reasons[why] = reasons.get(why, 0) + 1

    for i, a in enumerate(cands):
        for j, b in enumerate(cands):
            if j <= i or a.piece != b.piece:
                continue
            r, l = (a, b) if a.centre[0] < b.centre[0] else (b, a)
            d = float(np.linalg.norm(l.centre - r.centre))
            if d <= 0:
                continue
            if not (1 / 1.7 < r.perimeter / l.perimeter < 1.7):
                reject("eye pairs of unlike size"); continue
            if not all(0.2 * d < o.width < 0.8 * d for o in (r, l)):
                reject("eye pairs too wide or too narrow for their spacing"); continue
            if abs(r.centre[1] - l.centre[1]) > 0.35 * d:
                reject("eye pairs not level"); continue
            mid = 0.5 * (r.centre + l.centre)
            if top - mid[1] > 4.0 * d:
                reject("eye pairs far below the top of the mesh"); continue
            if scale is not None and not (IOD_MM[0] < d * scale < IOD_MM[1]):
                reject(f"eye pairs not {IOD_MM[0]:.0f}-{IOD_MM[1]:.0f} mm apart in {units}"); continue
            for k, m in enumerate(cands):
                if k in (i, j) or m.piece != a.piece:
                    continue
                h = (mid[1] - m.centre[1]) / d
                aside = abs(m.centre[0] - mid[0]) / d
                if not (0.6 < h < 1.8 and aside < 0.35 and 0.3 * d < m.width < 1.5 * d):
                    reject("no mouth under an eye pair"); continue
                nz = (r.normal + l.normal + m.normal)[2]
                if nz <= 0:
                    reject("openings facing backward"); continue
                score = abs(h - 1.1) + abs(0.5 * (r.width + l.width) / d - 0.45) + aside
                score += 1.0 * (len({r.part, l.part, m.part}) > 1)   # the skin's own openings, not a liner's
                if best is None or score < best[0]:
                    best = (score, r, l, m)
    if best is not None:
        res.eyes, res.mouth = [best[1], best[2]], best[3]
        return res
    shown = sorted(cands, key=lambda o: -o.perimeter)[:6]
    res.why = (f"{len(cands)} openings found" + (": " + "; ".join(_describe(o) for o in shown) if shown else "")
               + (f" (and {len(cands) - 6} smaller)" if len(cands) > 6 else "")
               + ("; rejected: " + ", ".join(f"{k} ({v}×)" for k, v in sorted(reasons.items(), key=lambda x: -x[1])[:4])
                  if reasons else ""))
    return res


def require_face(mesh: FaceMesh, units: str | None = None) -> FaceOpenings:
    """find_face_openings, raising FaceNotFound (with what was found) when there is no face."""
    res = find_face_openings(mesh, units)
    if not res.eyes:
        raise FaceNotFound(
            f"{mesh.source or 'the mesh'}: no face found: need two eye openings and a mouth opening on one surface, "
            f"eyes level and of like size, the mouth 0.6-1.8 eye spacings under them, near the top of the mesh (+Y up), "
            f"facing +Z; {res.why}. Cut the eye and mouth openings, or give `facelib-bake muscles` a landmark file "
            "(--landmarks)")
    return res
