"""One seamless chart over the face region, for `unwrap`.

xatlas cuts a head into many charts by curvature, and some seams land across the face,
where the skin simulation would tear. The face region (mesh/face_region.py) is a disk,
possibly with eye and mouth holes, so it can be flattened in one piece: a Tutte embedding
(border on a circle, each vertex the mean of its neighbours, holes filled by fans so the
eyelid and lip slits open into round holes in UV; libigl finds the boundary loops). It
cannot fold, unlike a conformal map's free border (libigl `lscm` overlapped itself on
ICT-FaceKit). The rest of the mesh is left to xatlas.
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


def _tutte(positions: np.ndarray, faces: np.ndarray):
    """Tutte embedding: the outer boundary on a circle (by arc length), every other vertex
    the average of its neighbours. Inner holes (eyes, mouth) are filled with a fan around an
    extra vertex first, so they open up in UV as round holes instead of collapsing into
    slits: with positive weights and a convex border no triangle can fold."""
    import igl
    from scipy.sparse import csr_matrix
    from scipy.sparse.linalg import spsolve
    ids, local = np.unique(faces, return_inverse=True)
    local = local.reshape(-1, 3).astype(np.int64)
    V = np.asarray(positions[ids], dtype=np.float64)
    try:
        loops = [np.asarray(L, dtype=np.int64) for L in igl.boundary_loop_all(local)]
    except Exception:   # libigl refuses non-manifold input
        return None
    if not loops:
        return None
    perim = [np.linalg.norm(V[L] - V[np.roll(L, -1)], axis=1).sum() for L in loops]
    outer = loops[int(np.argmax(perim))]
    n = len(ids)
    fans = [local]
    for k, L in enumerate(l for i, l in enumerate(loops) if i != int(np.argmax(perim))):
        c = n + k
        fans.append(np.stack([L, np.full(len(L), c), np.roll(L, -1)], axis=1))
    allf = np.concatenate(fans)
    m = n + len(loops) - 1
    # fan centres at their loop's centroid, so the fill triangles have real angles
    VV = np.concatenate([V] + [V[f[:, 0]].mean(axis=0, keepdims=True) for f in fans[1:]])
    # Floater's mean-value weights: w_ij = (tan(a/2) + tan(b/2)) / |p_j - p_i| from the two
    # angles at i beside edge ij; always positive, so the embedding stays fold-free while
    # following the surface's shape far better than uniform (Tutte) weights
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, l = allf[:, k], allf[:, (k + 1) % 3], allf[:, (k + 2) % 3]
        a, b = VV[j] - VV[i], VV[l] - VV[i]
        la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        cos = np.clip(np.einsum("ij,ij->i", a, b) / np.maximum(la * lb, 1e-30), -1, 1)
        t = np.tan(0.5 * np.arccos(cos))
        rows += [i, i]
        cols += [j, l]
        vals += [t / np.maximum(la, 1e-30), t / np.maximum(lb, 1e-30)]
    W = csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m))
    deg = np.asarray(W.sum(axis=1)).ravel()
    seg = np.linalg.norm(V[outer] - V[np.roll(outer, -1)], axis=1)
    t = 2 * np.pi * np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / max(seg.sum(), 1e-30)
    fixed = np.zeros(m, bool)
    fixed[outer] = True
    uv = np.zeros((m, 2))
    uv[outer] = np.stack([np.cos(t), np.sin(t)], axis=1)
    free = np.nonzero(~fixed)[0]
    if len(free):
        from scipy.sparse import diags
        Lap = (diags(deg) - W).tocsr()
        rhs = -Lap[free][:, np.nonzero(fixed)[0]] @ uv[fixed]
        sol = spsolve(Lap[free][:, free].tocsc(), rhs)
        uv[free] = np.asarray(sol).reshape(-1, 2)
    uv = uv[:n]
    if not np.isfinite(uv).all():
        return None
    p, q, r = uv[local[:, 0]], uv[local[:, 1]], uv[local[:, 2]]
    area = 0.5 * ((q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (r[:, 0] - p[:, 0]) * (q[:, 1] - p[:, 1]))
    if area.sum() < 0:
        uv[:, 0] = -uv[:, 0]
        area = -area
    return ids, local, uv, area


def flatten_chart(positions: np.ndarray, faces: np.ndarray, tries: int = 4):
    """Flattening of `faces` as one chart (Tutte embedding), oriented like the 3D triangles.
    Returns (kept (K,) indices into `faces`, vertex ids (M,), local faces (K, 3), uv (M, 2)),
    or None. Triangles that fold (a surface doubling back, e.g. an eyeball inside its
    socket) are cut out with their neighbours and left to xatlas; a few tries at most."""
    kept = np.arange(len(faces))
    for _ in range(tries):
        got = _tutte(positions, faces[kept])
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
