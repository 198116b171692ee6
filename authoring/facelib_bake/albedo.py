"""A plausible default skin albedo for models that bring no colour map (ICT-FaceKit).

Colour is decided per vertex from the face's landmarks, then rasterised into the model's
own UVs (each UDIM tile folded onto [0, 1), as the runtime samples with repeat) and
dilated over the gaps:
- a light-medium skin tone (sRGB 0.80, 0.60, 0.50) with a faint mottling;
- lips inside the outer lip contour (iBUG 48-59), feathered over 8% of the mouth width;
- a flush on the cheeks (Gaussians under the outer eye corners) and on the nose tip;
- brows along 17-21 / 22-26, darker and browner.
Without landmarks only the tone and mottling remain. No file is downloaded.
"""
from __future__ import annotations

import numpy as np

SKIN = np.array([0.80, 0.60, 0.50])
LIPS = np.array([0.70, 0.37, 0.37])
BROW = np.array([0.36, 0.26, 0.21])
FLUSH = np.array([0.035, -0.02, -0.02])


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Even-odd test of points (n, 2) against a closed polygon (m, 2)."""
    x, y = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), bool)
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0)):
        cross = (y0 > y) != (y1 > y)
        xi = x0 + (y - y0) * (x1 - x0) / np.where(y1 != y0, y1 - y0, 1e-12)
        inside ^= cross & (x < xi)
    return inside


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def vertex_colours(P: np.ndarray, N: np.ndarray | None, lm: dict) -> np.ndarray:
    """(n, 3) sRGB colour per vertex. P model space (+Y up, +Z forward)."""
    col = np.tile(SKIN, (len(P), 1))
    if not lm:
        return col
    L = {k: np.asarray(v, float) for k, v in lm.items()}
    front = P[:, 2] > min(v[2] for v in L.values()) - 0.5 * _eye_dist(L)   # the face, not the back of the head
    e = _eye_dist(L)
    xy = P[:, :2]
    if all(k in L for k in range(48, 60)):
        poly = np.array([L[k][:2] for k in range(48, 60)])
        W = float(np.linalg.norm(L[54] - L[48]))
        inside = _inside(poly, xy)
        d = np.min([_seg_dist(xy, poly[i], poly[(i + 1) % 12]) for i in range(12)], axis=0)
        w = np.where(inside, 1.0, np.clip(1 - d / (0.08 * W), 0, 1)) * front
        w = w * np.clip(1 - np.abs(P[:, 2] - L[51][2]) / (0.6 * W), 0, 1)   # near the lips' depth
        col = col * (1 - w[:, None]) + LIPS * w[:, None]
    for side in ((36, 39), (42, 45)):
        if all(k in L for k in side):
            outer = L[side[0]] if L[side[0]][0] * L[side[1]][0] > 0 and abs(L[side[0]][0]) > abs(L[side[1]][0]) else L[side[1]]
            c = outer[:2] + np.array([0.0, -0.55 * e])
            g = np.exp(-np.sum((xy - c) ** 2, axis=1) / (2 * (0.32 * e) ** 2)) * front
            col += FLUSH * g[:, None]
    if 30 in L:
        g = np.exp(-np.sum((P - L[30]) ** 2, axis=1) / (2 * (0.12 * e) ** 2))
        col += 0.7 * FLUSH * g[:, None]
    for brow in (range(17, 22), range(22, 27)):
        if all(k in L for k in brow):
            pts = [L[k] for k in brow]
            d = np.min([_seg_dist(P, a, b) for a, b in zip(pts[:-1], pts[1:])], axis=0)
            w = 0.7 * np.clip(1 - d / (0.13 * e), 0, 1) ** 0.6
            col = col * (1 - w[:, None]) + BROW * w[:, None]
    return np.clip(col, 0, 1)


def _eye_dist(L: dict) -> float:
    if 36 in L and 45 in L:
        return float(np.linalg.norm(L[45] - L[36])) * 0.68   # outer corners are ~1.45 eye distances apart
    return float(np.ptp(np.array(list(L.values()))[:, 0])) * 0.5 or 1.0


RASTER_SCALE = 2     # the vertex colours are rasterised at size / 2 and upsampled (linear)


def default_albedo(mesh, parts: list[str], landmarks: dict, size: int = 1024, seed: int = 5) -> np.ndarray:
    """(size, size, 3) uint8, row 0 = the top (v = 1). The colour varies smoothly (linearly
    between vertices, feathered features), so it is rasterised at half the size and upsampled
    linearly (ICT: 0.6 s, not 2.8 s at full size); the mottling is drawn at full size."""
    from .raster import dilate, rasterize, upsample

    col = vertex_colours(mesh.positions, None, landmarks)
    k = RASTER_SCALE if size % RASTER_SCALE == 0 and size >= 64 * RASTER_SCALE else 1
    img = np.tile(SKIN, (size // k, size // k, 1)).astype(np.float64)
    if mesh.uv is not None:
        f = mesh.part_faces(parts)
        F = mesh.faces[f]
        # fold each triangle's tile onto [0, 1): its lowest corner decides the tile
        uv = mesh.uv[F].copy()                                   # (T, 3, 2)
        uv -= np.floor(uv.min(axis=1, keepdims=True))
        flat_uv, flat_f = uv.reshape(-1, 2), np.arange(3 * len(F)).reshape(-1, 3)
        ras, mask, _ = rasterize(flat_uv, flat_f, col[F].reshape(-1, 3), (size // k, size // k))
        if mask.any():
            ras, mask2 = dilate(ras, mask, iterations=4 // k)
            img = np.where(mask2[:, :, None], ras, img)
    img = upsample(img, k)
    from .parts.geometry import _noise
    img *= (0.96 + 0.08 * _noise(size, size, size / 96, seed))[:, :, None]
    img *= (0.985 + 0.03 * _noise(size, size, size / 512, seed + 1))[:, :, None]
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)
