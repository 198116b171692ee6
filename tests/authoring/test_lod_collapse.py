"""Half-edge collapse (lod_collapse.py) on a small synthetic sheet: a bumpy 21×21 grid cut by a
UV seam down its middle (two charts, the seam's vertices in two copies) with a hole."""
from __future__ import annotations

import numpy as np

from facelib_bake.lod_collapse import collapse

N = 21


def _sheet():
    xs = np.linspace(0.0, 1.0, N)
    X, Y = np.meshgrid(xs, xs)
    Z = 0.05 * np.sin(5 * X) * np.cos(4 * Y)
    P = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(N * N).reshape(N, N)
    quads = [(idx[j, i], idx[j, i + 1], idx[j + 1, i + 1], idx[j + 1, i]) for j in range(N - 1) for i in range(N - 1)
             if not (7 <= i < 10 and 7 <= j < 10)]                  # a hole left of the seam
    faces = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    # the seam: column N//2; the right chart's triangles use copies of its vertices, UVs shifted
    col = idx[:, N // 2]
    copy = np.full(N * N, -1)
    copy[col] = N * N + np.arange(N)
    right = P[faces].mean(1)[:, 0] > xs[N // 2]
    faces[right] = np.where(np.isin(faces[right], col), copy[faces[right]], faces[right])
    uv = np.r_[P[:, :2], P[col, :2] + [0.2, 0.0]]
    uv[:N * N][P[:, 0] > xs[N // 2]] += [0.2, 0.0]
    positions = np.r_[P, P[col]]
    weld = np.r_[np.arange(N * N), col]
    return positions, faces, uv, weld, right, col, copy


def _area2(uv, f):
    q = uv[f]
    return (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0])


def test_collapse_keeps_vertices_seams_borders_and_winding():
    positions, faces, uv, weld, right, col, copy = _sheet()
    locked = np.zeros(len(positions), bool)
    target = len(faces) // 4
    out, kept = collapse(positions, faces, uv, weld, locked, target)
    assert abs(len(out) - target) <= 2
    # triangles keep their identity: each keeps its chart, and so uses only that chart's copies
    seam_left, seam_right = set(col.tolist()), set(copy[col].tolist())
    for f, k in zip(out, kept):
        assert not set(f.tolist()) & (seam_left if right[k] else seam_right)
    # no triangle turned over in UV or in 3D
    assert (_area2(uv, out) > 0).all()
    n = np.cross(positions[out[:, 1]] - positions[out[:, 0]], positions[out[:, 2]] - positions[out[:, 0]])
    assert (n[:, 2] > 0).all()
    used = np.unique(out)
    # the seam's two ends (where it meets the outer border: corners) and the sheet's corners stay
    for v in (col[0], col[-1], copy[col[0]], copy[col[-1]], 0, N - 1, N * N - N, N * N - 1):
        assert v in used
    # where the seam survives, both copies of a vertex do
    on_seam = [v for v in col if v in used]
    assert len(on_seam) >= 2 and all(copy[v] in used for v in on_seam)
    # open borders (outer square and the hole: a face's slits) keep every edge
    def border(F):
        e = np.sort(weld[np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])], axis=1)
        u, c = np.unique(e, axis=0, return_counts=True)
        return {tuple(x) for x in u[c == 1]}
    assert border(out) == border(faces) and len(border(faces)) == 4 * (N - 1) + 12


def test_locked_vertices_stay():
    positions, faces, uv, weld, *_ = _sheet()
    locked = np.zeros(len(positions), bool)
    locked[np.arange(0, N * N, 3)] = True
    locked[np.setdiff1d(np.arange(len(positions)), faces)] = False      # the hole's inner vertices
    out, _ = collapse(positions, faces, uv, weld, locked, len(faces) // 4)
    assert len(out) < 0.6 * len(faces)
    assert set(np.flatnonzero(locked).tolist()) <= set(np.unique(out).tolist())
