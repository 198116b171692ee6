"""Tangent frames: the (T, B, N) basis each deformation map's RGB is expressed in.

T follows TEXCOORD_0 (u direction) where the vertex's UV triangles are valid, so the
artist's normal maps and our maps agree; where they are not (no UVs, zero-area or
degenerate UV triangles) T is a deterministic vector from the normal alone. T is made
orthogonal to N (Gram-Schmidt); w = ±1 is the UV handedness and B = w·(N × T), exactly as
the glb stores it and the runtime reads it (it never recomputes the frame).
"""
from __future__ import annotations

import numpy as np

EPS = 1e-12


def norm3(v: np.ndarray) -> np.ndarray:
    """np.linalg.norm(v, axis=-1) of (..., 3) vectors: the same sums in the same order (bit
    for bit, tests/authoring/test_frames.py), without numpy's slow reduction over a
    length-3 axis (~3x faster on the bake's per-map arrays)."""
    s = v * v
    return np.sqrt((s[..., 0] + s[..., 1]) + s[..., 2])


def _normalize(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1)
    ok = n > EPS
    out = np.zeros_like(v)
    out[ok] = v[ok] / n[ok, None]
    return out, ok


def vertex_normals(positions: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted vertex normals; with `weld`, render vertices split at UV seams share one
    normal (so the surface does not crack along seams when displaced)."""
    p = positions[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])       # length = 2·area: area weighting
    ids = faces if weld is None else weld[faces]
    n_ids = len(positions) if weld is None else int(weld.max()) + 1
    acc = np.zeros((n_ids, 3))
    for k in range(3):
        np.add.at(acc, ids[:, k], fn)
    acc = acc if weld is None else acc[weld]
    n, ok = _normalize(acc)
    n[~ok] = (0.0, 0.0, 1.0)     # unused or fully degenerate vertex: any unit vector
    return n


def fold_weld(positions: np.ndarray, faces: np.ndarray, weld: np.ndarray, min_dot: float = 0.0) -> np.ndarray:
    """`weld` with the copies of a vertex split where a chart cut runs along a fold: copies
    whose own one-ring normals point apart (dot < `min_dot`, a crease past 90°) get their
    own id. The closed mouth's inner lip folds back by ~140° within half a millimetre; an
    atlas chart ends there, and a welded normal that mixes both sides flips the fold-line
    vertices' frames against their neighbours a fraction of a texel away (LPS mouth
    corner: texels 6x the largest displacement, 56% error). Each side keeps its own frame
    (a hard edge in NORMAL); copies on one smooth side stay welded."""
    weld = np.asarray(weld, dtype=np.int64)
    own = vertex_normals(positions, faces)           # per copy, from its own chart's faces
    p = positions[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = np.zeros(len(positions))
    for k in range(3):
        np.add.at(area, faces[:, k], np.linalg.norm(fn, axis=1))
    # reference per welded vertex: the copy with the largest one-ring area
    order = np.lexsort((-area, weld))
    first = np.r_[True, weld[order][1:] != weld[order][:-1]]
    ref = np.empty(int(weld.max()) + 1 if len(weld) else 0, dtype=np.int64)
    ref[weld[order][first]] = order[first]
    apart = np.einsum("ij,ij->i", own, own[ref[weld]]) < min_dot
    out = weld.copy()
    if apart.any():
        # one new id per welded vertex for its copies on the far side of the fold
        far, inv = np.unique(weld[apart], return_inverse=True)
        out[apart] = int(weld.max()) + 1 + inv
    return out


def _fallback_tangent(n: np.ndarray) -> np.ndarray:
    """A deterministic unit tangent ⟂ n: the world axis least aligned with n, projected."""
    axis = np.argmin(np.abs(n), axis=1)
    e = np.zeros_like(n)
    e[np.arange(len(n)), axis] = 1.0
    t = e - (e * n).sum(1, keepdims=True) * n
    return _normalize(t)[0]


def tangent_frames(positions: np.ndarray, faces: np.ndarray, normals: np.ndarray | None,
                   uv: np.ndarray | None, weld: np.ndarray | None = None,
                   min_uv_area: float = 1e-14):
    """(T, B, N, w) per vertex: T, B, N (N, 3) orthonormal, w (N,) ±1, B = w·(N × T).

    uv is in the OBJ convention (v up), the one every FaceLib array uses."""
    positions = np.asarray(positions, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    N = vertex_normals(positions, faces, weld) if normals is None else _normalize(np.asarray(normals, float))[0]
    nv = len(positions)
    t_acc = np.zeros((nv, 3))
    b_acc = np.zeros((nv, 3))
    if uv is not None and len(faces):
        uv = np.asarray(uv, dtype=np.float64)
        p = positions[faces]
        q = uv[faces]
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        du1, dv1 = q[:, 1, 0] - q[:, 0, 0], q[:, 1, 1] - q[:, 0, 1]
        du2, dv2 = q[:, 2, 0] - q[:, 0, 0], q[:, 2, 1] - q[:, 0, 1]
        det = du1 * dv2 - du2 * dv1                      # 2·signed UV area
        ok = (np.abs(det) > min_uv_area) & np.isfinite(det)
        r = np.zeros_like(det)
        r[ok] = 1.0 / det[ok]
        # dP/du and dP/dv of each UV-valid triangle, weighted by its 3D area (|e1 x e2|/|det|
        # would weight by UV area; 3D area keeps tiny UV triangles from dominating)
        area3 = np.linalg.norm(np.cross(e1, e2), axis=1)
        dpdu = (e1 * dv2[:, None] - e2 * dv1[:, None]) * r[:, None]
        dpdv = (e2 * du1[:, None] - e1 * du2[:, None]) * r[:, None]
        dpdu = _normalize(dpdu)[0] * area3[:, None]
        dpdv = _normalize(dpdv)[0] * area3[:, None]
        dpdu[~ok] = 0.0
        dpdv[~ok] = 0.0
        for k in range(3):
            np.add.at(t_acc, faces[:, k], dpdu)
            np.add.at(b_acc, faces[:, k], dpdv)
    T = t_acc - (t_acc * N).sum(1, keepdims=True) * N
    T, ok = _normalize(T)
    fb = _fallback_tangent(N)
    T[~ok] = fb[~ok]
    w = np.where((np.cross(N, T) * b_acc).sum(1) < 0.0, -1.0, 1.0)
    w[~ok] = 1.0
    B = w[:, None] * np.cross(N, T)
    return T, B, N, w


def _welded_adjacency(faces, ids, m):
    import scipy.sparse as sp

    f = ids[np.asarray(faces, dtype=np.int64)]
    r = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    c = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    A = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(m, m))
    A.data[:] = 1.0
    return A + sp.identity(m, format="csr")


def smooth_normals(normals: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None, iterations: int = 2):
    """Vertex normals averaged with their neighbours' `iterations` times (over welded
    vertices). Inside a crease crowded into a few texels (a mouth corner, where the lip's
    inner surface folds back within half a millimetre) the plain normals turn by 180°
    between vertices that share texels, which no tangent-space map can represent."""
    n = len(normals)
    ids = np.arange(n) if weld is None else np.asarray(weld)
    m = int(ids.max()) + 1 if n else 0
    A = _welded_adjacency(faces, ids, m)
    Nw = np.zeros((m, 3))
    np.add.at(Nw, ids, normals)
    for _ in range(int(iterations)):
        Nw = A @ _normalize(Nw)[0]
    out, ok = _normalize(Nw[ids])
    out[~ok] = normals[~ok]
    return out


def smooth_frames(frames, faces: np.ndarray, weld: np.ndarray | None = None, iterations: int = 20):
    """Smooth the tangent field over the surface, keeping N: each pass replaces T by the mean
    of itself and its neighbours' T (over welded vertices, so UV seams do not cut it),
    projected into the tangent plane. Maps store displacement in this frame and are
    interpolated across texels, so T must turn slowly from vertex to vertex; tangents from
    folded or flipped UV triangles (eyelid slits) otherwise flip between neighbours that
    share texels. w (handedness) is kept; B = w·(N × T) is recomputed."""
    import scipy.sparse as sp

    T, _, N, w = frames
    n = len(T)
    ids = np.arange(n) if weld is None else np.asarray(weld)
    m = int(ids.max()) + 1 if n else 0
    f = ids[np.asarray(faces, dtype=np.int64)]
    r = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    c = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    A = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(m, m))
    A.data[:] = 1.0
    A = A + sp.identity(m, format="csr")
    # welded copies share one field value; their N agree (welded normals)
    cnt = np.bincount(ids, minlength=m).astype(float)
    Nw = np.zeros((m, 3))
    np.add.at(Nw, ids, N)
    Nw = _normalize(Nw)[0]
    Tw = np.zeros((m, 3))
    np.add.at(Tw, ids, T * w[:, None])      # w-signed: mirrored copies agree on the surface direction
    Tw /= np.maximum(cnt, 1)[:, None]
    for _ in range(int(iterations)):
        Tw = A @ Tw
        Tw -= (Tw * Nw).sum(1, keepdims=True) * Nw
        Tw, ok = _normalize(Tw)
        Tw[~ok] = _fallback_tangent(Nw[~ok])
    Tn = Tw[ids] * w[:, None]
    Tn -= (Tn * N).sum(1, keepdims=True) * N
    Tn, ok = _normalize(Tn)
    Tn[~ok] = _fallback_tangent(N[~ok])
    return Tn, w[:, None] * np.cross(N, Tn), N, w


def to_tangent(d: np.ndarray, frames) -> np.ndarray:
    """Model-space vectors (N, 3) -> (d·T, d·B, d·N)."""
    T, B, N = frames[0], frames[1], frames[2]
    return np.stack([(d * T).sum(1), (d * B).sum(1), (d * N).sum(1)], axis=1)


def from_tangent(d: np.ndarray, frames) -> np.ndarray:
    """(d_T, d_B, d_N) (N, 3) -> model space d_T·T + d_B·B + d_N·N."""
    T, B, N = frames[0], frames[1], frames[2]
    return d[:, 0:1] * T + d[:, 1:2] * B + d[:, 2:3] * N
