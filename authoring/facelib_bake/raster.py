"""Texture space: the UV rasteriser, dilation, the bilinear sampler and the texel fit.

Convention (docs/CONTRACTS.md): texel (x, y) of a W×H map, y = 0 the top row, has its
centre at u = (x+0.5)/W, v = 1 − (y+0.5)/H (v up). In "pixel coordinates"
px = u·W − 0.5, py = (1 − v)·H − 0.5 texel centres sit on integers, which is where
GL_LINEAR sampling with CLAMP_TO_EDGE interpolates between them.

Plain rasterisation at texel centres does not reproduce the vertex values under bilinear
sampling (a vertex reads a blend of four texels, some of them set by other triangles), so
the baker fits the texels instead: least squares so that bilinear sampling at each
vertex's UV gives its value, plus a membrane (graph Laplacian) term that fills texels no
vertex pins smoothly. One sparse factorisation serves every map of a bake.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _to_px(uv: np.ndarray, size) -> np.ndarray:
    W, H = size
    return np.stack([uv[:, 0] * W - 0.5, (1.0 - uv[:, 1]) * H - 0.5], axis=1)


def texel_uv(x, y, size) -> np.ndarray:
    """UV (v up) of texel centres (x, y)."""
    W, H = size
    return np.stack([(np.asarray(x) + 0.5) / W, 1.0 - (np.asarray(y) + 0.5) / H], axis=-1)


def _edge_terms(P: np.ndarray):
    """Each face's edge terms and denominator (F, 7) from its pixel corners P (F, 3, 2), and
    whether the denominator is usable: a candidate texel then only gathers them."""
    a, b, cc = P[:, 0], P[:, 1], P[:, 2]
    e0, e1 = b[:, 1] - cc[:, 1], cc[:, 0] - b[:, 0]
    e2, e3 = cc[:, 1] - a[:, 1], a[:, 0] - cc[:, 0]
    den = e0 * (a[:, 0] - cc[:, 0]) + e1 * (a[:, 1] - cc[:, 1])
    okd = np.abs(den) > 1e-20
    den = np.where(okd, den, 1.0)
    return np.stack([e0, e1, e2, e3, cc[:, 0], cc[:, 1], den], axis=1), okd


def _lambdas(t: np.ndarray, tx, ty):
    """Barycentrics of texel centres (tx, ty) in the faces whose _edge_terms rows are t."""
    dx, dy = tx - t[:, 4], ty - t[:, 5]
    l0 = (t[:, 0] * dx + t[:, 1] * dy) / t[:, 6]
    l1 = (t[:, 2] * dx + t[:, 3] * dy) / t[:, 6]
    return l0, l1, 1.0 - l0 - l1


def _barycentrics(uv, faces, size, f: np.ndarray, tx: np.ndarray, ty: np.ndarray) -> np.ndarray:
    """(n, 3) barycentrics of texel centres (tx, ty) in faces f: _hits's numbers for those pairs."""
    P = _to_px(np.asarray(uv, dtype=np.float64), size)[np.asarray(faces, dtype=np.int64)[f]]
    return np.stack(_lambdas(_edge_terms(P)[0], tx, ty), axis=1)


def _hits(uv: np.ndarray, faces: np.ndarray, size, eps: float = 1e-9):
    """Yield batches (face ids, texel x, texel y, barycentrics (n, 3)) of every texel centre
    inside (or on the edge of) a UV triangle."""
    W, H = size
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return
    P = _to_px(np.asarray(uv, dtype=np.float64), size)[faces]          # (F, 3, 2)
    x0 = np.clip(np.ceil(P[:, :, 0].min(1) - eps), 0, W - 1).astype(np.int64)
    x1 = np.clip(np.floor(P[:, :, 0].max(1) + eps), 0, W - 1).astype(np.int64)
    y0 = np.clip(np.ceil(P[:, :, 1].min(1) - eps), 0, H - 1).astype(np.int64)
    y1 = np.clip(np.floor(P[:, :, 1].max(1) + eps), 0, H - 1).astype(np.int64)
    nx = np.maximum(x1 - x0 + 1, 0)
    ny = np.maximum(y1 - y0 + 1, 0)
    inside_img = (P[:, :, 0].max(1) >= -eps) & (P[:, :, 0].min(1) <= W - 1 + eps) & \
                 (P[:, :, 1].max(1) >= -eps) & (P[:, :, 1].min(1) <= H - 1 + eps)
    counts = np.where(inside_img, nx * ny, 0)
    terms, okd = _edge_terms(P)
    start, budget = 0, 4_000_000      # candidate texels per batch, to bound memory
    while start < len(faces):
        csum = np.cumsum(counts[start:])
        stop = start + max(1, int(np.searchsorted(csum, budget, side="right")))
        c = counts[start:stop]
        f = np.repeat(np.arange(start, stop), c)
        start = stop
        if not len(f):
            continue
        k = np.arange(len(f)) - np.repeat(np.cumsum(c) - c, c)
        dy_, dx_ = np.divmod(k, nx[f])
        tx = x0[f] + dx_
        ty = y0[f] + dy_
        l0, l1, l2 = _lambdas(terms[f], tx, ty)
        tol = -1e-7
        hit = okd[f] & (l0 >= tol) & (l1 >= tol) & (l2 >= tol)
        yield f[hit], tx[hit], ty[hit], np.stack([l0[hit], l1[hit], l2[hit]], axis=1)


def rasterize(uv: np.ndarray, faces: np.ndarray, values: np.ndarray, size=(512, 512)):
    """Barycentric interpolation of per-vertex `values` over the UV triangles at texel centres.

    Returns (img (H, W, C) float64, mask (H, W) bool, face_id (H, W) int, -1 = empty).
    Where triangles overlap, the one with the larger index wins (deterministic)."""
    W, H = size
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    img = np.zeros((H, W, values.shape[1]))
    face_id = np.full((H, W), -1, dtype=np.int64)
    faces = np.asarray(faces, dtype=np.int64)
    for f, tx, ty, lam in _hits(uv, faces, size):
        x = lam[:, :, None] * values[faces[f]]
        val = (x[:, 0] + x[:, 1]) + x[:, 2]              # .sum(1)'s sums, without its strided reduce
        srt = np.argsort(f, kind="stable")       # ascending: later faces overwrite earlier ones
        img[ty[srt], tx[srt]] = val[srt]
        face_id[ty[srt], tx[srt]] = f[srt]
    return img, face_id >= 0, face_id


def coverage_count(uv: np.ndarray, faces: np.ndarray, size) -> np.ndarray:
    """(H, W) int: how many UV triangles cover each texel centre (> 1 = overlap)."""
    W, H = size
    cnt = np.zeros(H * W, dtype=np.int64)
    for f, tx, ty, lam in _hits(uv, faces, size):
        inside = lam.min(1) > 1e-6      # a centre on a shared edge is no overlap
        np.add.at(cnt, ty[inside] * W + tx[inside], 1)
    return cnt.reshape(H, W)


_NEIGH8 = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _ring(mask: np.ndarray, allowed: np.ndarray) -> np.ndarray:
    """The texels a 3×3 binary dilation of `mask` adds, within `allowed`."""
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    grown[:-1] |= mask[1:]
    ring = grown.copy()
    ring[:, 1:] |= grown[:, :-1]
    ring[:, :-1] |= grown[:, 1:]
    return ring & ~mask & allowed


def upsample(img: np.ndarray, scale: int, axes=(0, 1)) -> np.ndarray:
    """img (H, W, ...) linearly interpolated to (H·scale, W·scale) texel centres, edges held
    (along `axes` only, when given)."""
    if scale == 1:
        return img
    for axis in axes:
        n = img.shape[axis]
        x = np.clip((np.arange(n * scale) + 0.5) / scale - 0.5, 0.0, n - 1)
        i0 = np.minimum(x.astype(np.int64), max(n - 2, 0))
        f = (x - i0).reshape((-1,) + (1,) * (img.ndim - 1 - axis))
        img = np.take(img, i0, axis) * (1.0 - f) + np.take(img, np.minimum(i0 + 1, n - 1), axis) * f
    return img


def dilate(img: np.ndarray, mask: np.ndarray, iterations: int = 2, only: np.ndarray | None = None):
    """Grow the defined region by `iterations` rings: each new texel takes the mean of its
    defined 8-neighbours, so bilinear sampling just past a chart border reads real values.
    `only` (H, W) bool: grow into these texels alone (the bake's maps: outside the fitted
    domain). Returns (img, mask) as new arrays.

    Only the ring's texels are worked out (gathered from channel planes padded by one empty
    texel), summed from 0 in the 3×3 kernel's order as scipy.ndimage.correlate of the masked
    image does: the same numbers as a full-image correlate per channel, at a fraction of its cost."""
    img = np.asarray(img)
    squeeze = img.ndim == 2
    if squeeze:
        img = img[:, :, None]
    H, W, C = img.shape
    W2 = W + 2
    planes = np.zeros((C, H + 2, W2))
    planes[:, 1:-1, 1:-1] = np.moveaxis(img, 2, 0)
    pmask = np.zeros((H + 2, W2), bool)
    pmask[1:-1, 1:-1] = mask
    planes, flat_mask = planes.reshape(C, -1), pmask.ravel()
    allowed = np.zeros((H + 2, W2), bool)
    allowed[1:-1, 1:-1] = True if only is None else only
    for _ in range(int(iterations)):
        at = np.flatnonzero(_ring(pmask, allowed))
        if not len(at):
            break
        cnt = np.zeros(len(at))
        acc = np.zeros((C, len(at)))
        for dy, dx in _NEIGH8:
            j = at + (dy * W2 + dx)
            m = flat_mask[j]
            cnt += m
            acc += np.where(m, planes[:, j], 0.0)
        planes[:, at] = acc / cnt
        flat_mask[at] = True                        # pmask is its view
    out = np.moveaxis(planes.reshape(C, H + 2, W2)[:, 1:-1, 1:-1], 0, 2)
    mask = pmask[1:-1, 1:-1].copy()
    return (out[:, :, 0].copy() if squeeze else out.copy()), mask


def dilate_ring(img: np.ndarray, mask: np.ndarray, only: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One ring of `dilate(img, mask, iterations=1, only=only)`, worked out at the ring alone:
    (flat ids of the new texels, their (n, C) values), the same sums in the same order.
    `img` (H, W, C) with zeros outside `mask` need not be copied into padded planes."""
    H, W = mask.shape
    at = np.flatnonzero(_ring(mask, only))
    y, x = at // W, at % W
    flat, fmask = img.reshape(H * W, -1), mask.ravel()
    cnt = np.zeros(len(at))
    acc = np.zeros((len(at), flat.shape[1]))
    for dy, dx in _NEIGH8:
        yy, xx = y + dy, x + dx
        j = np.clip(yy, 0, H - 1) * W + np.clip(xx, 0, W - 1)
        m = fmask[j] & (yy >= 0) & (yy < H) & (xx >= 0) & (xx < W)
        cnt += m
        acc += np.where(m[:, None], flat[j], 0.0)
    return at, acc / cnt[:, None]


def bilinear_weights(uv: np.ndarray, size):
    """GL_LINEAR + CLAMP_TO_EDGE footprint of each UV: (flat texel ids (N, 4), weights (N, 4)).
    Flat id = y·W + x."""
    W, H = size
    p = _to_px(np.asarray(uv, dtype=np.float64), size)
    x0 = np.floor(p[:, 0])
    y0 = np.floor(p[:, 1])
    fx = p[:, 0] - x0
    fy = p[:, 1] - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, W - 1), np.clip(x0 + 1, 0, W - 1)
    ya, yb = np.clip(y0, 0, H - 1), np.clip(y0 + 1, 0, H - 1)
    ids = np.stack([ya * W + xa, ya * W + xb, yb * W + xa, yb * W + xb], axis=1)
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], axis=1)
    return ids, w


def sample_bilinear(img: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample img (H, W, C) at uv (N, 2) as GL_LINEAR with CLAMP_TO_EDGE does -> (N, C)."""
    img = np.asarray(img)
    squeeze = img.ndim == 2
    if squeeze:
        img = img[:, :, None]
    H, W, C = img.shape
    ids, w = bilinear_weights(uv, (W, H))
    flat = img.reshape(H * W, C).astype(np.float64)
    out = (flat[ids] * w[:, :, None]).sum(1)
    return out[:, 0] if squeeze else out


def footprint_mask(uv: np.ndarray, size) -> np.ndarray:
    """(H, W) bool: every texel some UV's bilinear footprint touches."""
    W, H = size
    ids, _ = bilinear_weights(uv, size)
    m = np.zeros(H * W, bool)
    m[ids.ravel()] = True
    return m.reshape(H, W)


class TexelFit:
    """Least-squares texels over `domain` so that bilinear sampling at `uv` reproduces values.

    minimise  Σ_i |Σ_k w_ik x_k − b_i|²  +  smooth · Σ_(j,k) neighbours |x_j − x_k|²  +  ridge·|x|²
              + between² · Σ_f |bilinear(x, c_f) − mean_f(b)|²  +  interior · Σ_t |x_t − lin_t(b)|²

    Neighbours are 4-connected texel pairs inside the domain with the same `labels` value
    (so the membrane does not pull across a UV chart border). The tiny ridge keeps texels
    of a component no vertex reaches at zero. With `faces` (triangles over `uv`) the map is
    also held to the linear interpolation of the vertex values between them, where the
    runtime reads it too (LODs, wrinkle derivatives, skin springs): at each triangle's UV
    centroid (weight `between`, against the vertex rows' 1: the bilinear footprint of a
    centroid shares texels with its corners', so this is what stops neighbouring vertices
    that share texels from fitting by overshoot), and at texel centres inside a triangle
    that no vertex footprint touches (weight `interior`: those texels are free, so the
    linear interpolation costs no vertex accuracy; without it a membrane between point
    constraints sags like a tent, 45% off at an iris fan's centroid). The domain must then
    hold the centroids' footprints (`fit_domain`). `face_id`: rasterize(uv, faces)'s face ids
    (fit_domain(..., face_ids=True) has them: the interior rows then need no second raster).
    Factorised once; `solve` per map."""

    def __init__(self, uv: np.ndarray, size, domain: np.ndarray, labels: np.ndarray | None = None,
                 smooth: float = 1e-3, ridge: float = 1e-9, vertex_weight: np.ndarray | None = None,
                 faces: np.ndarray | None = None, between: float = 0.0, interior: float = 0.0,
                 face_id: np.ndarray | None = None):
        W, H = size
        self.size = (W, H)
        self.domain = np.asarray(domain, bool)
        dom_ids = np.flatnonzero(self.domain.ravel())
        col = np.full(W * H, -1, dtype=np.int64)
        col[dom_ids] = np.arange(len(dom_ids))
        self.dom_ids = dom_ids
        ids, w = bilinear_weights(uv, size)
        c = col[ids]
        if (c < 0).any():
            raise ValueError("texel fit: some bilinear footprints leave the domain")
        n = len(uv)
        rw = np.ones(n) if vertex_weight is None else np.asarray(vertex_weight, float)
        A = sp.csr_matrix(((w * np.sqrt(rw)[:, None]).ravel(), (np.repeat(np.arange(n), 4), c.ravel())),
                          shape=(n, len(dom_ids)))
        self.A = A
        self.row_scale = np.sqrt(rw)
        lab = None if labels is None else np.asarray(labels).ravel()
        rows, cols = [], []
        for off, okfun in ((1, lambda i: (i % W) < W - 1), (W, lambda i: i < (H - 1) * W)):
            i = dom_ids[okfun(dom_ids)]
            j = i + off
            keep = self.domain.ravel()[j]
            if lab is not None:
                keep &= lab[i] == lab[j]
            rows.append(col[i[keep]])
            cols.append(col[j[keep]])
        r = np.concatenate(rows)
        q = np.concatenate(cols)
        m = len(dom_ids)
        Adj = sp.csr_matrix((np.ones(len(r)), (r, q)), shape=(m, m))
        Adj = Adj + Adj.T
        L = sp.diags(np.asarray(Adj.sum(1)).ravel()) - Adj
        M = (A.T @ A) + smooth * L + ridge * sp.identity(m)
        # rhs = G · values: the vertex rows, plus the between-vertex rows' linear targets
        G = A.T @ sp.diags(self.row_scale)
        if faces is not None and (between > 0 or interior > 0):
            faces = np.asarray(faces, dtype=np.int64)
            nf = len(faces)
            third = sp.csr_matrix((np.full(faces.size, 1.0 / 3.0), (np.repeat(np.arange(nf), 3), faces.ravel())),
                                  shape=(nf, n))
            if between > 0:
                cids, cw = bilinear_weights(uv[faces].mean(1), size)
                cc = col[cids]
                if (cc < 0).any():
                    raise ValueError("texel fit: some triangle centroids' footprints leave the domain (fit_domain)")
                Ac = sp.csr_matrix((cw.ravel(), (np.repeat(np.arange(nf), 4), cc.ravel())), shape=(nf, m))
                M = M + between ** 2 * (Ac.T @ Ac)
                G = G + between ** 2 * (Ac.T @ third)
            if interior > 0:
                touched = np.zeros(W * H, bool)           # footprint_mask(uv, size), from A's footprints
                touched[ids.ravel()] = True
                free = self.domain.ravel() & ~touched
                R = _interior_rows(uv, faces, size, free, col, face_id)
                sel = np.asarray(R.sum(1)).ravel() > 0
                M = M + interior * sp.diags(sel.astype(np.float64))
                G = G + interior * R
        G = sp.csr_matrix(G)
        # M is block diagonal: texels couple only within a chart (the membrane stops at chart
        # borders, footprints rarely straddle two). Its connected pieces, gathered into blocks
        # of at least FIT_BLOCK unknowns, are factorised each on its own: the factors fill the
        # same, but factorising and solving the blocks costs ~20% less than the whole
        # (ICT 512²: 547 pieces, 50 blocks); a block with no right-hand side solves to zero.
        # M is symmetric positive definite: each block gets CHOLMOD's sparse Cholesky
        # (cholespy), whose solves cost about a third of SuperLU's LU of the same block (ICT
        # 512², 36 blocks: 0.04-0.05 s a map against 0.12-0.13 s; factorising costs the same).
        # The unknowns are kept in block order (G's rows and the texel ids permuted alike), so
        # that each block's right-hand side and solution are one slice, not gathered per map.
        M = sp.csr_matrix(M)
        self._blocks = []
        blocks = _fit_blocks(M, FIT_BLOCK)
        at = 0
        for ids in blocks:
            self._blocks.append((slice(at, at + len(ids)), _cholesky(sp.csc_matrix(M[ids][:, ids]))))
            at += len(ids)
        order = np.concatenate(blocks) if blocks else np.zeros(0, np.int64)
        self._G = G[order]
        self._ids = dom_ids[order]
        self._flat = {}

    def solve(self, values: np.ndarray) -> np.ndarray:
        """values (N, C) at the fit's UVs -> img (H, W, C), zero outside the domain."""
        W, H = self.size
        values = np.asarray(values, dtype=np.float64)
        squeeze = values.ndim == 1
        if squeeze:
            values = values[:, None]
        rhs = np.asarray(self._G @ values)
        x = np.zeros_like(rhs)
        for at, chol in self._blocks:
            b = rhs[at]
            if b.any():
                chol.solve(b, x[at])          # b and x[at]: C-contiguous row slices
        C = values.shape[1]
        if C not in self._flat:       # each unknown's C channels in the flat map, once per fit
            self._flat[C] = (self._ids[:, None] * C + np.arange(C)).ravel()
        out = np.zeros(H * W * C)
        out[self._flat[C]] = x.ravel()      # one flat scatter: ~2.5x faster than by rows
        out = out.reshape(H, W, C)
        return out[:, :, 0] if squeeze else out


FIT_BLOCK = 2000      # unknowns per factorised block of TexelFit (pieces gathered in atlas order)


def _cholesky(M: sp.csc_matrix):
    """CHOLMOD's Cholesky factorisation of the symmetric positive definite M (cholespy):
    .solve(b, x) writes M⁻¹b into x, for b (n,) or (n, k)."""
    from cholespy import CholeskySolverD, MatrixType

    return CholeskySolverD(M.shape[0], M.indptr.astype(np.int32), M.indices.astype(np.int32),
                           M.data.astype(np.float64), MatrixType.CSC)


def _fit_blocks(M: sp.csr_matrix, least: int) -> list[np.ndarray]:
    """The unknowns of M split by its connected pieces, pieces gathered (in the order of their
    first unknown: raster order of the atlas) into blocks of at least `least` unknowns."""
    from scipy.sparse.csgraph import connected_components

    n, lab = connected_components(M, directed=False)
    first = np.full(n, len(lab))
    np.minimum.at(first, lab, np.arange(len(lab)))
    sizes = np.bincount(lab, minlength=n)
    block = np.empty(n, dtype=np.int64)
    b = acc = 0
    for c in np.argsort(first):
        block[c] = b
        acc += sizes[c]
        if acc >= least:
            b, acc = b + 1, 0
    of = block[lab]
    order = np.argsort(of, kind="stable")
    return np.split(order, np.cumsum(np.bincount(of))[:-1])


def _interior_rows(uv, faces, size, free: np.ndarray, col: np.ndarray, face_id: np.ndarray | None = None) -> sp.csr_matrix:
    """(domain texels, vertices) barycentric interpolation at the centres of the `free`
    texels that a triangle covers (one triangle per texel, the last, as rasterize).
    `face_id`: rasterize's face ids of these triangles, when the caller has them: the
    barycentrics are then worked out at the free texels alone (_barycentrics: the same numbers)."""
    W, H = size
    m = int((col >= 0).sum())
    if face_id is not None:
        fid = np.asarray(face_id).ravel()
        t = np.flatnonzero(free & (fid >= 0))
        f = fid[t]
        b = _barycentrics(uv, faces, size, f, t % W, t // W)
    else:
        tl, fl, bl = [], [], []
        for f, tx, ty, lam in _hits(uv, faces, size):
            t = ty * W + tx
            ok = free[t]
            tl.append(t[ok])
            fl.append(f[ok])
            bl.append(lam[ok])
        if not tl or not sum(len(t) for t in tl):
            return sp.csr_matrix((m, len(uv)))
        t, f, b = np.concatenate(tl), np.concatenate(fl), np.concatenate(bl)
        _, last = np.unique(t[::-1], return_index=True)
        k = len(t) - 1 - last
        t, f, b = t[k], f[k], b[k]
    if not len(t):
        return sp.csr_matrix((m, len(uv)))
    return sp.csr_matrix((b.ravel(), (np.repeat(col[t], 3), faces[f].ravel())), shape=(m, len(uv)))


def edge_points(uv: np.ndarray, faces: np.ndarray, size, step: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Points along every triangle edge at most `step` texels apart (ends excluded), and the
    triangle each lies on."""
    uv = np.asarray(uv, dtype=np.float64)
    if not len(faces):
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    tri = np.tile(np.arange(len(faces)), 3)
    px = (uv[b] - uv[a]) * np.asarray(size, dtype=np.float64)
    n = np.ceil(np.abs(px).max(1) / step).astype(np.int64)     # pieces per edge
    cnt = np.maximum(n - 1, 0)
    e = np.repeat(np.arange(len(a)), cnt)
    k = np.arange(len(e)) - np.repeat(np.cumsum(cnt) - cnt, cnt) + 1
    t = (k / n[e])[:, None]
    return uv[a[e]] * (1 - t) + uv[b[e]] * t, tri[e]


def fit_domain(uv: np.ndarray, faces: np.ndarray, size, charts: bool = False, face_ids: bool = False):
    """(H, W) bool: the texels a fit over these triangles can use: texel centres inside a UV
    triangle, and the bilinear footprints of the vertices, of the triangles' centroids and of
    points along their edges.
    With `charts`, also (H, W) int: the UV chart (connected triangles) each of those texels
    belongs to, for TexelFit's `labels` (-1 outside; a vertex's footprint wins over a
    centroid's, a centroid's over a triangle's inside). With `face_ids`, also rasterize's
    (H, W) face ids (for TexelFit's `face_id`)."""
    faces = np.asarray(faces, dtype=np.int64)
    _, tri, fid = rasterize(uv, faces, np.zeros((len(uv), 1)), size)
    # each point set's footprints once: the domain and the labels both need them
    vids = bilinear_weights(uv, size)[0].ravel()
    cids = bilinear_weights(np.asarray(uv)[faces].mean(1), size)[0].ravel() if len(faces) else vids[:0]
    dom = np.ascontiguousarray(tri)
    flat = dom.reshape(-1)         # a view: writes through flat are writes to dom
    flat[vids] = True
    flat[cids] = True
    # what a point between vertices reads: the footprints along every edge (a sliver thinner
    # than a texel covers no texel centre, and its edges' midpoints read texels no vertex or
    # centroid footprint holds: weight 0 there, ICT 1024² refined 1→9: jawOpen 87% at a gum)
    pts, eid = edge_points(uv, faces, size)
    ids = bilinear_weights(pts, size)[0]
    along = np.zeros(size[0] * size[1], bool)
    along[ids.ravel()] = True
    along &= ~flat
    flat |= along
    if not charts:
        return (dom, fid) if face_ids else dom
    from .uv.deform_atlas import chart_ids      # (deform_atlas imports this module)

    lab_v = chart_ids(faces, len(uv))
    lab = np.full(size[0] * size[1], -1, dtype=np.int64)
    if along.any():            # the edges' own texels: their chart, where no other claims them
        new = along[ids]
        lab[ids[new]] = lab_v[faces[eid, 0]][np.nonzero(new)[0]]
    inside = fid.ravel() >= 0
    if len(faces):
        lab[inside] = lab_v[faces[fid.ravel()[inside], 0]]
        lab[cids] = np.repeat(lab_v[faces[:, 0]], 4)
    lab[vids] = np.repeat(lab_v, 4)
    return (dom, lab.reshape(size[1], size[0])) + ((fid,) if face_ids else ())


def fit_texels(uv: np.ndarray, values: np.ndarray, size, domain: np.ndarray | None = None,
               labels: np.ndarray | None = None, smooth: float = 1e-3) -> np.ndarray:
    """One-shot TexelFit: texels whose bilinear samples at `uv` reproduce `values`.
    Default domain: the vertices' bilinear footprints."""
    if domain is None:
        domain = footprint_mask(uv, size)
    return TexelFit(uv, size, domain, labels=labels, smooth=smooth).solve(values)
