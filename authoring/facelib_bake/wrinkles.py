"""Wrinkle maps synthesised from a model's own deformation maps (`bake --wrinkles auto`).

The runtime blends a *compressed* normal map where the final map squeezes the skin (s > 0)
and a *stretched* one where it stretches it (s < 0; fl_wrinkle.c, docs/DESIGN.md §4.10). A model
that comes without them gets them from its maps: per map, the strain of its displacement
field in the deformation chart (∂D_T/∂u, ∂D_B/∂v, the shear terms, per unit surface length)
gives, per texel, how much and in which direction the skin is squeezed. Each connected
region a map compresses gets straight wrinkle grooves perpendicular to its main compression
direction (the compression-weighted mean of the direction tensor), spaced and as deep as
facial wrinkles are (WRINKLE_SPACING_MM, WRINKLE_DEPTH_MM, in the model's units); the
stretched map gets faint lines along each stretched region's stretch direction. Both are
tangent-space normal maps (OpenGL +Y) in the deformation UV and its TANGENT frame.
"""
from __future__ import annotations

import functools

import numpy as np

WRINKLE_SPACING_MM = 7.0     # forehead furrows / crow's feet: ~5-10 mm apart
WRINKLE_DEPTH_MM = 0.35      # a few tenths of a millimetre deep at full contraction
STRETCH_DEPTH = 0.25         # the stretched map's lines, × the wrinkle depth
MIN_STRAIN = 0.02            # 2% compression: where a region starts
MIN_TEXELS = 12              # smaller regions get no wrinkles (noise)
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
HEAD_EXTENT_MM = 250.0       # 'unit' models: the bounding box's largest side taken as a head and neck


def mm_per_unit(units: str, bounds_extent: float) -> tuple[float, str | None]:
    """Millimetres per model unit, and a note when it had to be guessed."""
    if units in MM_PER_UNIT:
        return MM_PER_UNIT[units], None
    mpu = HEAD_EXTENT_MM / max(bounds_extent, 1e-12)
    return mpu, (f"units are '{units}': wrinkle spacing assumes the model's largest extent "
                 f"({bounds_extent:.3g}) is {HEAD_EXTENT_MM:.0f} mm")


def texel_spacing(positions: np.ndarray, faces: np.ndarray, uv: np.ndarray, size) -> float:
    """Median model length of one texel: |edge| / |edge in texels| over the mesh's edges."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    d3 = np.linalg.norm(positions[e[:, 0]] - positions[e[:, 1]], axis=1)
    duv = (uv[e[:, 0]] - uv[e[:, 1]]) * np.asarray(size, float)
    dt = np.linalg.norm(duv, axis=1)
    ok = (dt > 1e-6) & (d3 > 0)
    return float(np.median(d3[ok] / dt[ok])) if ok.any() else 1.0


def _diff(a: np.ndarray, mask: np.ndarray, axis: int) -> np.ndarray:
    """Central difference along axis (texels) inside mask; one-sided at its border; 0 alone.
    (Neighbours read from a copy padded by one empty texel: no wrap-around to mask off.)"""
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 1)
    ap, mpad = np.pad(a, pad), np.pad(mask, pad)
    n = a.shape[axis]

    def shifted(x, k):           # x[i + k] along axis, for i in 0..n-1
        sl = [slice(None), slice(None)]
        sl[axis] = slice(1 + k, 1 + k + n)
        return x[tuple(sl)]

    p, m, mp, mm = shifted(ap, 1), shifted(ap, -1), shifted(mpad, 1), shifted(mpad, -1)
    out = np.where(mp & mm, (p - m) * 0.5, np.where(mp, p - a, np.where(mm, a - m, 0.0)))
    return np.where(mask, out, 0.0)


def strain(rgba: np.ndarray, spacing: float) -> np.ndarray:
    """(H, W, 2, 2) symmetric strain of a map's tangential displacement in (u, v), per unit
    length; the wrinkle factor of the runtime is s = −trace/2."""
    e = np.empty(rgba.shape[:2] + (2, 2))
    e[..., 0, 0], e[..., 0, 1], e[..., 1, 1] = _strain_terms(rgba, spacing)
    e[..., 1, 0] = e[..., 0, 1]
    return e


def _strain_terms(rgba: np.ndarray, spacing: float):
    """strain's (e_uu, e_uv, e_vv), each (H, W)."""
    alpha = rgba[:, :, 3]
    mask = alpha > 0
    dT, dB = rgba[:, :, 0] * alpha, rgba[:, :, 1] * alpha    # the tangential displacement (A·RGB)
    dTdu = _diff(dT, mask, 1) / spacing
    dBdu = _diff(dB, mask, 1) / spacing
    dTdv = -_diff(dT, mask, 0) / spacing     # v grows upwards, rows downwards
    dBdv = -_diff(dB, mask, 0) / spacing
    return dTdu, 0.5 * (dTdv + dBdu), dBdv


def _neighbours(mask: np.ndarray, idx: np.ndarray, step: int, has_p: np.ndarray, has_m: np.ndarray):
    """(next, previous flat texel of each of `idx`, `step` apart; whether each is in the mask),
    `has_p` / `has_m`: where the next / previous texel lies inside the map."""
    n = len(mask)
    ip, im = np.minimum(idx + step, n - 1), np.maximum(idx - step, 0)
    return ip, im, has_p & mask[ip], has_m & mask[im]


def _diff_at(a: np.ndarray, idx: np.ndarray, nb) -> np.ndarray:
    """_diff at the flat texels `idx` of the mask (a flat, nb = _neighbours): the same sums."""
    ip, im, mp, mm = nb
    p, m, x = a[ip], a[im], a[idx]
    return np.where(mp & mm, (p - m) * 0.5, np.where(mp, p - x, np.where(mm, x - m, 0.0)))


def _strain_at(rgba: np.ndarray, spacing: float, skip: np.ndarray | None = None):
    """_strain_terms' (e_uu, e_uv, e_vv) at the texels with A > 0 only, and their flat indices.
    `skip` (H, W) bool: texels taken as A = 0. Any float dtype: the products are formed in
    float64 (a float16 map's values are exact there), only R, G and A are read."""
    H, W = rgba.shape[:2]
    flat = rgba.reshape(H * W, 4)
    alpha = flat[:, 3].astype(np.float64)
    if skip is not None:
        alpha[np.asarray(skip).ravel()] = 0.0
    mask = alpha > 0
    idx = np.flatnonzero(mask)
    dT, dB = flat[:, 0] * alpha, flat[:, 1] * alpha
    row, col = idx // W, idx % W
    along_u = _neighbours(mask, idx, 1, col < W - 1, col > 0)
    along_v = _neighbours(mask, idx, W, row < H - 1, row > 0)
    dTdu = _diff_at(dT, idx, along_u) / spacing
    dBdu = _diff_at(dB, idx, along_u) / spacing
    dTdv = -_diff_at(dT, idx, along_v) / spacing     # v grows upwards, rows downwards
    dBdv = -_diff_at(dB, idx, along_v) / spacing
    return dTdu, 0.5 * (dTdv + dBdu), dBdv, idx


def _regions(weight: np.ndarray, direction: np.ndarray):
    """Connected regions where weight > 0: (bounding box (slice, slice), the region's mask in
    it, unit main direction in (u, v), mean weight). Each region is worked on its own box:
    a full-map mask per region cost O(regions × texels) time and memory (ICT: ~2,700 regions)."""
    at = np.flatnonzero(weight.ravel() > 0)
    return _regions_at(weight.shape, at, weight.ravel()[at], *direction.reshape(-1, 2)[at].T)


def _regions_at(shape, at: np.ndarray, w: np.ndarray, du: np.ndarray, dv: np.ndarray):
    """_regions of the map `shape` whose weight is w > 0 at the ascending flat texels `at` (0
    elsewhere), direction (du, dv) there: the same regions, sums in the same order, without
    full-map weight and direction arrays."""
    from scipy import ndimage

    inside = np.zeros(shape[0] * shape[1], bool)
    inside[at] = True
    lab, n = ndimage.label(inside.reshape(shape))
    flat = lab.ravel()
    r = flat[at]                                           # every texel of `at` is labelled
    sizes = np.bincount(r, minlength=n + 1)                # small regions skipped before any work
    keep = np.flatnonzero(sizes >= MIN_TEXELS)
    keep = keep[keep > 0]
    if not len(keep):
        return []
    # each region's weight sum and direction tensor Σ w·d·dᵀ (sign-free mean of the directions)
    # summed per label over the map at once, not gathered region by region
    wu = w * du
    t = np.empty((len(keep), 2, 2))
    t[:, 0, 0] = np.bincount(r, wu * du, minlength=n + 1)[keep]
    t[:, 0, 1] = t[:, 1, 0] = np.bincount(r, wu * dv, minlength=n + 1)[keep]
    t[:, 1, 1] = np.bincount(r, w * dv * dv, minlength=n + 1)[keep]
    means = np.bincount(r, w, minlength=n + 1)[keep] / sizes[keep]
    boxes = ndimage.find_objects(lab)
    found = [(boxes[k - 1], lab[boxes[k - 1]] == k, float(mw)) for k, mw in zip(keep, means)]
    vecs = np.linalg.eigh(t)[1]                              # one call: each matrix's own answer
    return [(box, m, v[:, -1], mean) for (box, m, mean), v in zip(found, vecs)]


@functools.lru_cache(maxsize=1024)
def _soft_kernel(n: int, scale: int, blur: float) -> np.ndarray:
    """(n·scale, n): a length-n column blurred by `blur` (ndimage.gaussian_filter1d, its
    'reflect' edges) and then linearly interpolated to n·scale texel centres (edges held),
    as one matrix: K @ column."""
    from scipy import ndimage

    from .raster import upsample

    return upsample(ndimage.gaussian_filter1d(np.eye(n), blur, axis=0), scale, axes=(0,))


def _soft_mask(m: np.ndarray, rows, cols, scale: int, blur: float) -> np.ndarray:
    """A soft copy of the mask `m` placed at (rows[0], cols[0]) in an empty (rows[1], cols[1])
    box at map resolution: blurred there by `blur` map texels, upsampled `scale` times and
    made 1 at its peak. Blur and upsampling are linear and separable: two small matrix
    products over the mask's own rows and columns (blurring the upsampled mask by blur·scale,
    as until session 6, gives the same field within a hundredth of its peak at ~4x the cost)."""
    y, h = rows
    x, w = cols
    ky = _soft_kernel(h, scale, blur)[:, y:y + m.shape[0]]
    kx = _soft_kernel(w, scale, blur)[:, x:x + m.shape[1]]
    soft = (ky @ m.astype(np.float64)) @ kx.T
    return soft / max(float(soft.max()), 1e-12)


def _grooves(shape, regions, scale: int, spacing_tex: float, depth: float, sharp: float, blur_tex: float) -> np.ndarray:
    """Height field (shape = map × scale): per region (its mask in its bounding box at map
    resolution), grooves whose height varies along its direction (so the lines run across
    it), faded in over a soft copy of the region's mask (`blur_tex` texels of the height
    field), worked on the box grown by the blur. cos(2π t) with t linear in x and y is
    cos(ax)·cos(by) + sin(ax)·sin(by): a row and a column of cosines per region, not one per
    texel."""
    height = np.zeros(shape)
    total = np.zeros(shape)
    pad = int(np.ceil(3 * blur_tex / scale)) + 1
    H, W = shape[0] // scale, shape[1] // scale
    for (by, bx), m, d, strength in regions:
        y0, y1 = max(by.start - pad, 0), min(by.stop + pad, H)
        x0, x1 = max(bx.start - pad, 0), min(bx.stop + pad, W)
        soft = _soft_mask(m, (by.start - y0, y1 - y0), (bx.start - x0, x1 - x0), scale, blur_tex / scale)
        ax = (2 * np.pi * d[0] / spacing_tex) * np.arange(x0 * scale, x1 * scale, dtype=np.float64)
        ay = (2 * np.pi * d[1] / spacing_tex) * np.arange(y0 * scale, y1 * scale, dtype=np.float64)
        # t = (x·d0 − y·d1) / spacing (texel coordinates with v up): cos(2πt) = cos(ax − ay)
        c = np.cos(ay)[:, None] * np.cos(ax)[None, :]
        c += np.sin(ay)[:, None] * np.sin(ax)[None, :]
        np.maximum(c, 0.0, out=c)
        groove = c * c * c if sharp == 3.0 else c ** sharp    # narrow furrows, flat between
        sl = (slice(y0 * scale, y1 * scale), slice(x0 * scale, x1 * scale))
        height[sl] -= soft * groove
        total[sl] += soft
    return depth * height / np.maximum(total, 1.0)


def _normal_map(height: np.ndarray, texel_model: float) -> np.ndarray:
    """RGB8 tangent-space normal map (T = +u, B = +v, OpenGL +Y) of a height field in model
    units sampled every `texel_model` model units."""
    dhdu = np.gradient(height, axis=1) / texel_model
    dhdv = -np.gradient(height, axis=0) / texel_model
    n = np.stack([-dhdu, -dhdv, np.ones_like(height)], axis=2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return np.clip(np.round((n * 0.5 + 0.5) * 255.0), 0, 255).astype(np.uint8)


class WrinkleSynth:
    """Collects each stored map's compressed and stretched regions (add), then draws the two
    wrinkle normal maps (finish) at a resolution where a wrinkle spans at least 8 texels."""

    def __init__(self, spacing: float, mm_unit: float, skip: np.ndarray | None = None):
        self.spacing, self.mm_unit = spacing, mm_unit
        self.skip = skip                 # (H, W) bool: texels that never wrinkle (teeth, gums: parts.materials.RIGID_KINDS)
        self.comp, self.stre, self.shape = [], [], None

    def regions(self, rgba: np.ndarray) -> tuple[tuple, list, list]:
        """One map's (shape, compressed regions, stretched regions); `add_regions` collects
        them (a bake worker computes them, the parent collects them in map order). The strain
        is worked out at the texels with A > 0 only (elsewhere it is 0 and no region can be:
        the same numbers as _strain_terms over the whole map, a third of the work), its
        eigenvalues in closed form (np.linalg.eigh's answers, ~10× faster) and its direction
        only where a region can be (the strain passes MIN_STRAIN)."""
        shape = rgba.shape[:2]
        a, b, c, idx = _strain_at(rgba, self.spacing, self.skip)
        mean, r = 0.5 * (a + c), np.hypot(0.5 * (a - c), b)
        lo, hi = mean - r, mean + r                      # ascending
        comp_m = np.where(-lo > MIN_STRAIN, -lo, 0.0)
        stre_m = np.where(hi > MIN_STRAIN, hi, 0.0)
        at = np.flatnonzero((comp_m > 0) | (stre_m > 0))
        th = 0.5 * np.arctan2(2.0 * b[at], a[at] - c[at])          # the larger value's direction
        cs, sn = np.cos(th), np.sin(th)
        # the regions from the texels that pass MIN_STRAIN (their flat ids ascending, as idx)
        cm, sm = comp_m[at] > 0, stre_m[at] > 0
        return (shape,
                _regions_at(shape, idx[at[cm]], comp_m[at[cm]], -sn[cm], cs[cm]),   # the smaller value's direction (a vector's sign is free)
                _regions_at(shape, idx[at[sm]], stre_m[at[sm]], cs[sm], sn[sm]))    # the larger value's

    def add_regions(self, regions) -> None:
        self.shape = regions[0]
        self.comp += regions[1]
        self.stre += regions[2]

    def add(self, rgba: np.ndarray) -> None:
        self.add_regions(self.regions(rgba))

    def _layout(self):
        """(scale, wrinkle-map texel in model units, groove spacing in its texels, depth)."""
        spacing_model = WRINKLE_SPACING_MM / self.mm_unit
        scale = int(np.clip(np.ceil(8.0 * self.spacing / spacing_model), 1, 4))   # wrinkle-map texels per map texel
        texel_model = self.spacing / scale
        return scale, texel_model, spacing_model / texel_model, WRINKLE_DEPTH_MM / self.mm_unit

    def draw(self, kind: str) -> np.ndarray:
        """The 'compressed' or the 'stretched' RGB8 normal map (each on its own: the bake
        draws them in two processes)."""
        h, w = self.shape
        scale, texel_model, sp_tex, depth = self._layout()
        if kind == "compressed":
            hgt = _grooves((h * scale, w * scale), self.comp, scale, sp_tex, depth, 3.0, 1.5 * scale)
        else:
            hgt = _grooves((h * scale, w * scale), self.stre, scale, sp_tex / 3.0, depth * STRETCH_DEPTH, 1.0,
                           1.5 * scale)
        return _normal_map(hgt, texel_model)

    def summary(self) -> dict:
        h, w = self.shape
        scale = self._layout()[0]
        return {"compressed_regions": len(self.comp), "stretched_regions": len(self.stre),
                "spacing_mm": WRINKLE_SPACING_MM, "depth_mm": WRINKLE_DEPTH_MM,
                "resolution": [w * scale, h * scale], "texel_spacing": self.spacing}

    def finish(self):
        """-> (compressed RGB8, stretched RGB8, summary for the report)."""
        return self.draw("compressed"), self.draw("stretched"), self.summary()
