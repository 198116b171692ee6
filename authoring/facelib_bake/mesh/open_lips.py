"""Cutting a sealed mouth (and sealed lids) open along the line the landmarks give.

Scanned heads (Lee Perry-Smith) are one closed sheet over the mouth: a jaw then stretches
skin across it and no tooth can show. `open_along` finds the chain of mesh edges from one
corner landmark to the other through the midline points (Dijkstra on the welded edge graph,
waypoint to waypoint), duplicates the chain's inner vertices and gives the copies to the
triangles on the lower side (right of the chain's nearest segment, walking from the
subject's right corner to the left; +Y up). The two sides are then
moved `gap` apart (upper up, lower down, each half the gap, fading to nothing at the
corners) so that welding by position does not close the cut again and each side's normal
turns toward the slit — the jaw's lip weighting tells upper from lower lip by it.
Mouth: corners 60 → 64 through the inner lip points 61-63 (and 67-65); eyes: 36 → 39 through
37, 38 and 42 → 45 through 43, 44 (iBUG).
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from .load import FaceMesh

MOUTH = [60, 61, 62, 63, 64]
EYES = [[36, 37, 38, 39], [42, 43, 44, 45]]


def _graph(mesh: FaceMesh, faces: np.ndarray):
    import scipy.sparse as sp
    W = mesh.weld
    F = W[mesh.faces[faces]]
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    e = e[e[:, 0] != e[:, 1]]
    rep = np.zeros(W.max() + 1, dtype=np.int64)
    rep[W] = np.arange(len(W))
    P = mesh.positions[rep]
    w = np.linalg.norm(P[e[:, 0]] - P[e[:, 1]], axis=1)
    n = W.max() + 1
    return sp.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr(), P


def edge_chain(mesh: FaceMesh, faces: np.ndarray, points: list[np.ndarray]) -> np.ndarray:
    """Welded vertex ids of the shortest edge path through the vertices nearest `points`."""
    from scipy.sparse.csgraph import dijkstra
    G, P = _graph(mesh, faces)
    used = np.unique(mesh.weld[mesh.faces[faces]])
    snap = [int(used[np.argmin(np.linalg.norm(P[used] - p, axis=1))]) for p in points]
    chain = [snap[0]]
    for a, b in zip(snap[:-1], snap[1:]):
        if a == b:
            continue
        _, pred = dijkstra(G, indices=a, return_predecessors=True)
        if pred[b] < 0:
            raise FaceLibError("the lip/lid landmarks are not connected on the skin", "open.disconnected")
        path = [b]
        while path[-1] != a:
            path.append(int(pred[path[-1]]))
        chain += path[::-1][1:]
    return np.asarray(chain, dtype=np.int64)


def open_along(mesh: FaceMesh, points: list[np.ndarray], gap: float, part: int) -> tuple[FaceMesh, int]:
    """Cut `mesh` along the chain through `points` (first and last = the corners) on part
    `part`; returns the new mesh and the number of vertices duplicated."""
    faces = np.nonzero(mesh.face_part == part)[0]
    chain = edge_chain(mesh, faces, points)
    inner = chain[1:-1]
    if len(inner) == 0:
        raise FaceLibError("the corners are neighbours: nothing to cut", "open.too_short")
    W = mesh.weld
    Pw = np.zeros((W.max() + 1, 3))
    Pw[W] = mesh.positions
    if Pw[chain[-1], 0] < Pw[chain[0], 0]:
        chain = chain[::-1]
    cx = Pw[chain, 0]
    span = max(float(np.ptp(cx)), 1e-9)
    in_chain = np.isin(W, inner)
    F = mesh.faces.copy()
    P = [mesh.positions]
    new_index = {}
    nv = len(mesh.positions)
    touched = np.nonzero(np.isin(W[F[faces]], inner).any(1))[0]
    # a triangle is on the lower side when its centroid lies right of the chain's nearest
    # segment (the chain runs from the subject's right corner, −X, to the left, +X; +Y up)
    A, B = Pw[chain[:-1], :2], Pw[chain[1:], :2]
    lower = []
    for t in faces[touched]:
        c = mesh.positions[F[t]].mean(0)[:2]
        ab = B - A
        u = np.clip(np.sum((c - A) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-24), 0, 1)
        k = int(np.argmin(np.linalg.norm(A + u[:, None] * ab - c, axis=1)))
        if ab[k, 0] * (c[1] - A[k, 1]) - ab[k, 1] * (c[0] - A[k, 0]) < 0:
            lower.append(t)
    extra_pos, extra_uv, extra_part = [], [], []
    for t in lower:
        for k in range(3):
            v = F[t, k]
            if not in_chain[v]:
                continue
            if v not in new_index:
                new_index[v] = nv + len(extra_pos)
                extra_pos.append(mesh.positions[v].copy())
                extra_uv.append(None if mesh.uv is None else mesh.uv[v].copy())
            F[t, k] = new_index[v]
    if not new_index:
        raise FaceLibError("no triangle lies under the cut line: is +Y up?", "open.no_lower_side")
    pos = np.concatenate([mesh.positions, np.asarray(extra_pos)])
    # part the sides: half the gap each, fading to 0 at the corners (a lens, not a step)
    x0, x1 = float(cx.min()), float(cx.max())

    def fade(x):   # never quite 0 on an inner vertex: equal positions would weld the cut shut
        s = np.clip((x - x0) / span, 0, 1)
        return np.maximum(np.sin(np.pi * s), 0.15)
    up_ids = np.array(list(new_index.keys()), dtype=np.int64)
    lo_ids = np.array(list(new_index.values()), dtype=np.int64)
    pos[up_ids, 1] += 0.5 * gap * fade(pos[up_ids, 0])
    pos[lo_ids, 1] -= 0.5 * gap * fade(pos[lo_ids, 0])
    uv = None if mesh.uv is None else np.concatenate([mesh.uv, np.asarray(extra_uv)])
    from dataclasses import replace
    from .load import _weld
    out = replace(mesh, positions=pos, faces=F, uv=uv)
    out.weld = _weld(out.positions, out.vertex_part())
    return out, len(new_index)


def open_mesh(mesh: FaceMesh, landmarks: dict, mouth: bool = True, eyes: bool = False,
              gap_fraction: float = 0.015) -> tuple[FaceMesh, list[str]]:
    """Cut the mouth (and with eyes=True the lids) open; -> (mesh, notes)."""
    from .face_region import skin_part
    part = skin_part(mesh)
    notes = []
    lines = ([MOUTH] if mouth else []) + (EYES if eyes else [])
    for ids in lines:
        missing = [k for k in ids if k not in landmarks]
        if missing:
            raise FaceLibError(f"landmarks {missing} are missing: give all of {ids} (iBUG 68-point numbering)",
                               "open.landmarks")
        pts = [np.asarray(landmarks[k], float) for k in ids]
        width = float(np.linalg.norm(pts[-1] - pts[0]))
        mesh, n = open_along(mesh, pts, gap_fraction * width * (1.0 if ids is MOUTH else 0.5), part)
        notes.append(f"cut {'the mouth' if ids is MOUTH else 'an eye'} open along {n + 2} vertices "
                     f"(landmarks {ids[0]} → {ids[-1]})")
    return mesh, notes
