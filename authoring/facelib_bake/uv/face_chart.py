"""One seamless chart over the face region, for `unwrap`.

xatlas cuts a head into many charts by curvature, and some seams land across the face,
where the skin simulation would tear. The face region (mesh/face_region.py) is a disk,
possibly with eye and mouth holes, so least-squares conformal maps (libigl `lscm`) flatten
it in one piece; the rest of the mesh is left to xatlas. If the flattening folds any
triangle, the caller falls back to xatlas alone.
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components


def _face_components(faces: np.ndarray) -> np.ndarray:
    """(F,) label of each face's edge-connected component."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e.sort(axis=1)
    fid = np.tile(np.arange(len(faces)), 3)
    _, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n_e = int(inv.max()) + 1 if len(inv) else 0
    g = coo_matrix((np.ones(len(fid)), (fid, inv)), shape=(len(faces), n_e)).tocsr()
    _, labels = connected_components((g @ g.T).tocoo(), directed=False)
    return labels


def face_chart_faces(faces: np.ndarray, in_region: np.ndarray) -> np.ndarray:
    """Indices of `faces` making one disk over the region: the largest edge-connected piece
    of the faces wholly inside, with the islands it encloses (nostrils, a jagged border's
    pockets) filled back in, so the chart has no holes but the mesh's own."""
    inside = in_region[faces].all(axis=1)
    if inside.sum() < 8:
        return np.zeros(0, np.int64)
    sel = np.nonzero(inside)[0]
    lab = _face_components(faces[sel])
    chart = np.zeros(len(faces), bool)
    chart[sel[lab == np.bincount(lab).argmax()]] = True
    rest = np.nonzero(~chart)[0]
    if len(rest):
        lab = _face_components(faces[rest])
        outside = np.bincount(lab).argmax()
        chart[rest[lab != outside]] = True
    return np.nonzero(chart)[0]


def _lscm(positions: np.ndarray, faces: np.ndarray):
    import igl
    ids, local = np.unique(faces, return_inverse=True)
    local = local.reshape(-1, 3).astype(np.int64)
    V = np.ascontiguousarray(positions[ids], dtype=np.float64)
    try:
        loops = igl.boundary_loop_all(local)
        if not loops:
            return None
        outer = max(loops, key=len)
        a = outer[0]
        b = outer[int(np.argmax(np.linalg.norm(V[outer] - V[a], axis=1)))]
        uv = igl.lscm(V, local, np.array([a, b], dtype=np.int64), np.array([[0.0, 0.0], [1.0, 0.0]]))[0]
    except Exception:   # libigl refuses non-manifold input
        return None
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape != (len(ids), 2) or not np.isfinite(uv).all():
        return None
    p, q, r = uv[local[:, 0]], uv[local[:, 1]], uv[local[:, 2]]
    area = 0.5 * ((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (r[:, 0] - p[:, 0]) * (q[:, 1] - p[:, 1]))
    if area.sum() < 0:
        uv[:, 0] = -uv[:, 0]
        area = -area
    return ids, local, uv, area


def lscm_chart(positions: np.ndarray, faces: np.ndarray, tries: int = 4):
    """Conformal flattening of `faces` as one chart, oriented like the 3D triangles.
    Returns (kept (K,) indices into `faces`, vertex ids (M,), local faces (K, 3), uv (M, 2)),
    or None. Triangles that fold (a surface doubling back, e.g. an eyeball inside its
    socket) are cut out with their neighbours and left to xatlas; a few tries at most."""
    kept = np.arange(len(faces))
    for _ in range(tries):
        got = _lscm(positions, faces[kept])
        if got is None:
            return None
        ids, local, uv, area = got
        bad = area <= 1e-12 * area.sum()
        if not bad.any():
            uv -= uv.min(axis=0)
            return kept, ids, local, uv
        # cut the folded triangles and their one-ring out of the chart, then try again
        ring = np.isin(local, np.unique(local[bad])).any(axis=1)
        kept = kept[~ring]
        if len(kept) < 8:
            return None
        from .face_chart import _face_components
        lab = _face_components(faces[kept])
        kept = kept[lab == np.bincount(lab).argmax()]
    return None
