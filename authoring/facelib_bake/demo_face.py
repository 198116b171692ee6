"""The built-in default face: a procedural human head with eye and mouth holes and blend shapes.

Everything is generated in a fraction of a second from a few numbers, no download.

How it is built
- The head is an implicit surface (a smooth union of a cranium ellipsoid, a boxier face
  block, a neck cylinder, plus Gaussian relief for nose, brow ridge, cheeks, lips and chin)
  seen from a centre inside the head: each direction (lon, lat) hits the surface once, so
  the surface is a function P(lon, lat). lon = 0 looks along +Z (the face), lon > 0 towards
  +X (the subject's left); lat is elevation.
- The parameter domain is laid out so that it is nearly isometric: t = arc length along the
  head's profile, s = lon x (circumference / 2 pi) at that height. That domain *is* the UV
  chart (scaled), so one chart covers the whole face and neck; its only seams are the back
  of the head (lon = +-pi, the two chart edges share their vertices) and a small crown cap
  (its own chart) on top of the head.
- Points: a hexagonal lattice, fine over the face and coarse elsewhere, plus the chart
  outline and the eye/mouth hole rings sampled densely enough that every ring edge is
  Delaunay; Delaunay in the domain then triangles outside the chart or inside a hole are
  dropped. Triangulating in the UV domain guarantees no flipped or overlapping UVs.
- Blend shapes are analytic displacement fields on the welded positions (jaw rotation
  about a hinge near the ears, smile, inner brow raise, lid closing over each eye hole).

Units cm, Y up, +Z forward; head about 23 cm tall, eyes 6.3 cm apart.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import Delaunay, cKDTree

# --- landmarks of the face (cm) -----------------------------------------------------------
EYE_X, EYE_Y = 3.15, 0.0          # eye centres at (+-EYE_X, EYE_Y): inter-ocular 6.3 cm
EYE_A, EYE_B = 1.35, 0.52         # eye opening half-width, half-height
MOUTH_Y = -7.55                   # mouth slit centre
MOUTH_A, MOUTH_B = 2.45, 0.30     # mouth opening half-width, half-height
CENTER = np.array([0.0, 1.0, -1.6])   # ray origin inside the head
HINGE = np.array([0.0, -2.2, -3.4])   # jaw hinge (temporomandibular joints, axis along X)

H_FINE, H_COARSE = 0.30, 0.75     # vertex spacing over the face / elsewhere (cm)
H_RING = 0.24                     # spacing along eye and mouth rings
LAT_MIN, LAT_MAX = np.radians(-73.0), np.radians(60.0)   # neck cut / crown cap seam

SHAPES = ("jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp", "eyeBlink_L", "eyeBlink_R")


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _gauss(x, y, cx, cy, sx, sy):
    return np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))


def _smin(a, b, k):
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _shape_field(p):
    """Implicit head (negative inside), p (..., 3)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    cranium = np.sqrt((x / 7.5) ** 2 + ((y - 1.0) / 10.9) ** 2 + ((z + 1.4) / 9.9) ** 2) - 1.0
    # the face block: boxier (exponent 3) so the profile stays upright down to the chin
    jaw_w = 6.1 - 1.3 * _smoothstep(-3.0, -10.0, y)
    face = (np.abs(x / jaw_w) ** 3 + np.abs((y + 3.6) / 7.4) ** 3 + np.abs((z - 0.2) / 7.7) ** 3) ** (1 / 3) - 1.0
    neck = np.sqrt((x / 5.4) ** 2 + ((z + 1.8) / 5.6) ** 2) - 1.0
    neck = np.maximum(neck, (y + 4.0) / 8.0)        # neck only below the jaw
    return _smin(_smin(cranium, face, 0.12), neck, 0.15)


def _relief(x, y, z):
    """Forward (+Z) relief of the facial features, cm, at base-surface points."""
    front = _smoothstep(0.5, 4.5, z)
    ax = np.abs(x)
    # nose: a ridge from the bridge to the tip, wings at the base
    prof = np.interp(y, [-6.2, -5.3, -4.5, -3.0, 0.5, 1.8], [0.0, 1.3, 2.35, 1.85, 0.55, 0.0])
    width = 0.55 + 0.35 * _smoothstep(-1.0, -4.5, y)
    nose = prof * np.exp(-0.5 * (x / width) ** 2)
    nose += 0.75 * _gauss(ax, y, 1.25, -4.9, 0.55, 0.5)
    brow = 0.65 * np.exp(-0.5 * ((y - 2.1) / 0.75) ** 2) * _smoothstep(5.3, 3.0, ax)
    socket = -1.0 * _gauss(ax, y, EYE_X, EYE_Y + 0.15, 1.55, 1.1)
    lids = 0.35 * _gauss(ax, y, EYE_X, EYE_Y, 1.35, 0.75)
    cheek = 0.55 * _gauss(ax, y, 3.9, -2.8, 1.4, 1.3)
    muzzle = 0.75 * _gauss(x, y, 0.0, -7.6, 2.6, 1.9)
    lips = 0.45 * _gauss(x, y, 0.0, -6.95, 1.9, 0.42) + 0.45 * _gauss(x, y, 0.0, -8.2, 1.7, 0.5)
    philtrum = -0.12 * _gauss(x, y, 0.0, -6.2, 0.35, 0.4)
    sulcus = -0.3 * _gauss(x, y, 0.0, -9.2, 1.6, 0.45)
    chin = 0.7 * _gauss(x, y, 0.0, -10.4, 1.7, 1.0)
    return front * (nose + brow + socket + lids + cheek + muzzle + lips + philtrum + sulcus + chin)


EAR_Y, EAR_Z = -1.2, -2.6        # ear centre on each side of the head


def _ears(y, z, ax):
    """Sideways (+-X) relief of the ears: a shell with a raised rim (helix) around a hollow
    (concha), on the sides of the head only (smooth relief, no holes: it is a mannequin's ear)."""
    side = _smoothstep(4.5, 6.5, ax)
    u, v = (z - EAR_Z) / 1.7, (y - EAR_Y) / 2.9           # ear-local, the ear is taller than wide
    r = np.sqrt(u * u + v * v)
    shell = 1.0 - _smoothstep(0.75, 1.05, r)
    rim = np.exp(-0.5 * ((r - 0.82) / 0.12) ** 2)
    hollow = np.exp(-0.5 * (((u + 0.1) / 0.45) ** 2 + ((v + 0.05) / 0.5) ** 2))
    lobe = np.exp(-0.5 * ((u / 0.5) ** 2 + ((v + 0.95) / 0.3) ** 2))
    back = _smoothstep(-1.2, 0.6, -u)                     # the ear stands out more at its back
    return side * (0.9 * shell * (0.5 + 0.5 * back) + 0.35 * rim - 0.45 * hollow * shell + 0.25 * lobe)


def head_point(lon, lat):
    """Surface point (..., 3) for direction (lon, lat) from CENTER, features included."""
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    lon, lat = np.broadcast_arrays(lon, lat)
    d = np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], axis=-1)
    # first crossing from inside to outside along the ray: march, then bisect
    steps = np.linspace(4.0, 26.0, 45)           # every ray leaves the head between 5 and 22 cm
    vals = _shape_field(CENTER + d[..., None, :] * steps[:, None])
    first = np.argmax(vals > 0, axis=-1)
    lo = steps[np.maximum(first - 1, 0)]
    hi = steps[first]
    for _ in range(22):
        mid = 0.5 * (lo + hi)
        out = _shape_field(CENTER + d * mid[..., None]) > 0
        hi = np.where(out, mid, hi)
        lo = np.where(out, lo, mid)
    p = CENTER + d * (0.5 * (lo + hi))[..., None]
    p[..., 2] += _relief(p[..., 0], p[..., 1], p[..., 2])
    p[..., 0] += np.sign(p[..., 0]) * _ears(p[..., 1], p[..., 2], np.abs(p[..., 0]))
    return p


@dataclass
class _Domain:
    """Arc-length domain (s, t) of the head chart and its maps to (lon, lat)."""
    lat: np.ndarray       # samples of lat
    t: np.ndarray         # arc length at those samples
    rho: np.ndarray       # circumference / 2 pi at those samples
    r0: float             # s = lon * r0: one scale for every height, so lattice columns stay
                          # meridians (a height-dependent scale shears triangles where the
                          # head narrows into the neck)

    def lat_of(self, t):
        return np.interp(t, self.t, self.lat)

    def rho_of(self, t):
        return np.interp(t, self.t, self.rho)

    def t_of(self, lat):
        return np.interp(lat, self.lat, self.t)

    def to_angles(self, s, t):
        return s / self.r0, self.lat_of(t)

    def point(self, s, t):
        lon, lat = self.to_angles(s, t)
        return head_point(lon, lat)


def _make_domain() -> _Domain:
    lat = np.linspace(LAT_MIN, np.radians(89.0), 200)
    lon = np.linspace(-np.pi, np.pi, 97)
    P = head_point(lon[None, :], lat[:, None])                  # (200, 97, 3)
    dlat = np.linalg.norm(np.diff(P, axis=0), axis=-1).mean(axis=1)
    t = np.concatenate([[0.0], np.cumsum(dlat)])
    rho = np.linalg.norm(np.diff(P, axis=1), axis=-1).sum(axis=1) / (2 * np.pi)
    r0 = float(np.interp(0.0, lat, rho))          # the face's own scale at eye level
    return _Domain(lat=lat, t=t, rho=rho, r0=r0)


def _hex_lattice(x0, x1, y0, y1, h, phase=0.0):
    ys = np.arange(y0, y1 + h, h * np.sqrt(3) / 2)
    pts = []
    for i, y in enumerate(ys):
        xs = np.arange(x0 + (0.5 * h if i % 2 else 0.0) + phase, x1, h)
        pts.append(np.stack([xs, np.full_like(xs, y)], axis=1))
    return np.concatenate(pts)


def _solve_domain(dom: _Domain, target_xy, s0, t0, iters=12):
    """(s, t) whose surface point has (x, y) = target_xy (front of the face), Newton."""
    s = np.array(s0, dtype=np.float64)
    t = np.array(t0, dtype=np.float64)
    e = 1e-3
    for _ in range(iters):
        p = dom.point(s, t)[..., :2]
        ps = (dom.point(s + e, t)[..., :2] - p) / e
        pt = (dom.point(s, t + e)[..., :2] - p) / e
        r = target_xy - p
        det = ps[..., 0] * pt[..., 1] - ps[..., 1] * pt[..., 0]
        ds = (r[..., 0] * pt[..., 1] - r[..., 1] * pt[..., 0]) / det
        dt = (ps[..., 0] * r[..., 1] - ps[..., 1] * r[..., 0]) / det
        s, t = s + ds, t + dt
    return s, t


def _hole_ring(dom: _Domain, cx, cy, a, b, corner_sharp=0.0):
    """A hole outline (ellipse in the face's x-y plane, optionally almond-shaped), in the domain."""
    n = int(np.ceil(2 * np.pi * np.sqrt((a * a + b * b) / 2) / H_RING * 2))
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    # almond: squeeze the y extent near the corners
    yy = np.sin(th) * (1.0 - corner_sharp * np.cos(th) ** 2)
    xy = np.stack([cx + a * np.cos(th), cy + b * yy], axis=1)
    s0 = np.full(len(th), cx * dom.r0 / 8.0)
    t0 = np.full(len(th), dom.t_of(np.arctan2(cy - CENTER[1], 8.0)))
    s, t = _solve_domain(dom, xy, s0, t0)
    # resample by 3D arc length of the ring
    st = np.stack([s, t], axis=1)
    p = dom.point(s, t)
    seg = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    m = max(12, int(np.ceil(cum[-1] / H_RING)))
    want = np.linspace(0.0, cum[-1], m, endpoint=False)
    closed = np.vstack([st, st[:1]])
    return np.stack([np.interp(want, cum, closed[:, 0]), np.interp(want, cum, closed[:, 1])], axis=1)


def _inside(poly, pts):
    """Even-odd point-in-polygon, poly (M, 2), pts (K, 2)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    x0, y0 = poly[:, 0][None, :], poly[:, 1][None, :]
    x1, y1 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    cross = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / np.where(y1 == y0, 1e-30, y1 - y0) + x0)
    return (np.count_nonzero(cross, axis=1) % 2) == 1


@dataclass
class DemoFace:
    positions: np.ndarray          # (P, 3) welded positions (OBJ `v`)
    uv: np.ndarray                 # (U, 2) OBJ `vt`, v up
    faces_v: np.ndarray            # (F, 3) indices into positions
    faces_uv: np.ndarray           # (F, 3) indices into uv
    face_chart: np.ndarray         # (F,) 0 = head chart, 1 = crown cap
    targets: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (P, 3)
    landmarks: dict[str, list[float]] = field(default_factory=dict)


def build_face() -> DemoFace:
    dom = _make_domain()
    t_min, t_max = 0.0, float(dom.t_of(LAT_MAX))
    rho_top = float(dom.rho_of(t_max))

    # --- chart outline: both seam edges share their t samples, so they weld ------------
    n_side = int(np.ceil((t_max - t_min) / H_COARSE))
    ts = np.linspace(t_min, t_max, n_side + 1)
    left = np.stack([np.full_like(ts, -np.pi * dom.r0), ts], axis=1)
    right = np.stack([np.full_like(ts, np.pi * dom.r0), ts], axis=1)

    def row(t, spacing_fn):
        half = np.pi * dom.r0
        xs = np.linspace(-half, half, 2000)
        p = dom.point(xs, np.full_like(xs, t))
        h = spacing_fn(p)
        # step by local spacing along the row
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1) / h[1:])])
        n = max(8, int(np.ceil(cum[-1])))
        return np.interp(np.linspace(0, cum[-1], n + 1), cum, xs)

    def spacing(p):
        return np.where(_fine_region(p), H_FINE, H_COARSE)

    bottom_s = row(t_min, spacing)
    top_s = row(t_max, lambda p: np.full(len(p), H_COARSE))
    bottom = np.stack([bottom_s[1:-1], np.full(len(bottom_s) - 2, t_min)], axis=1)
    top = np.stack([top_s[1:-1], np.full(len(top_s) - 2, t_max)], axis=1)

    rings = [
        _hole_ring(dom, -EYE_X, EYE_Y, EYE_A, EYE_B, 0.25),   # right eye (-X)
        _hole_ring(dom, +EYE_X, EYE_Y, EYE_A, EYE_B, 0.25),   # left eye (+X)
        _hole_ring(dom, 0.0, MOUTH_Y, MOUTH_A, MOUTH_B, 0.15),
    ]
    fixed = np.vstack([left, right, bottom, top] + rings)

    # --- interior lattice, fine over the face ------------------------------------------
    smax = np.pi * dom.r0
    coarse = _hex_lattice(-smax, smax, t_min, t_max, H_COARSE)
    fine = _hex_lattice(-smax, smax, t_min, t_max, H_FINE)
    coarse = coarse[_in_chart(dom, coarse, t_min, t_max)]
    fine = fine[_in_chart(dom, fine, t_min, t_max)]
    # which lattice is where, decided on the coarse points (surface evaluations are the cost)
    coarse_fine = _fine_region(dom.point(coarse[:, 0], coarse[:, 1]))
    fine = fine[coarse_fine[cKDTree(coarse).query(fine)[1]]]
    coarse = coarse[~coarse_fine]
    if len(fine):
        coarse = coarse[cKDTree(fine).query(coarse)[0] > 0.65 * H_COARSE]
    interior = np.vstack([fine, coarse])
    h_loc = np.concatenate([np.full(len(fine), H_FINE), np.full(len(coarse), H_COARSE)])
    for ring in rings:
        keep = ~_inside(ring, interior)
        interior, h_loc = interior[keep], h_loc[keep]
    dist = cKDTree(fixed).query(interior)[0]
    keep = dist > 0.62 * h_loc
    interior = interior[keep]
    pts = np.vstack([fixed, interior])

    tri = Delaunay(pts).simplices
    cen = pts[tri].mean(axis=1)
    ok = _in_chart(dom, cen, t_min, t_max, strict=True)
    for ring in rings:
        ok &= ~_inside(ring, cen)
    tri = tri[ok]

    # --- welded positions: right seam = left seam ------------------------------------
    n_fixed_left = len(left)
    pos_index = np.arange(len(pts))
    pos_index[n_fixed_left:2 * n_fixed_left] = np.arange(n_fixed_left)
    # compact
    uniq, pos_index = np.unique(pos_index, return_inverse=True)
    positions = dom.point(pts[uniq, 0], pts[uniq, 1])
    positions[pos_index[:n_fixed_left]] = head_point(np.full(n_fixed_left, -np.pi), dom.lat_of(left[:, 1]))

    # --- crown cap: its own chart, sharing the top row (and the seam corner) ------------
    top_start = 2 * n_fixed_left + len(bottom)
    top_ids = np.concatenate([[n_side], np.arange(top_start, top_start + len(top))])
    # the top-left corner (left[n_side]) then the top row in order of s
    ring_s = np.concatenate([[left[n_side, 0]], top[:, 0]])
    ring_lon = ring_s / dom.r0
    k_cap = rho_top / (np.pi / 2 - LAT_MAX)
    r_cap = k_cap * (np.pi / 2 - LAT_MAX)

    def cap_xy(lon, lat):
        r = k_cap * (np.pi / 2 - lat)
        return np.stack([r * np.sin(lon), -r * np.cos(lon)], axis=-1)

    ring_xy = cap_xy(ring_lon, np.full(len(ring_lon), LAT_MAX))
    inner = _hex_lattice(-r_cap, r_cap, -r_cap, r_cap, H_COARSE)
    inner = inner[np.linalg.norm(inner, axis=1) < r_cap - 0.62 * H_COARSE]
    cap_pts = np.vstack([ring_xy, inner])
    cap_tri = Delaunay(cap_pts).simplices
    cap_lon = np.arctan2(inner[:, 0], -inner[:, 1])
    cap_lat = np.pi / 2 - np.linalg.norm(inner, axis=1) / k_cap
    cap_pos = head_point(cap_lon, cap_lat)
    cap_vidx = np.concatenate([pos_index[top_ids], len(positions) + np.arange(len(inner))])
    positions = np.vstack([positions, cap_pos])

    # --- UVs: the face gets about twice the texels per cm of the back of the head ------
    # u = W(s), W' = 1 + a exp(-(s/sigma)^2) > 0: monotone, so no UV triangle flips
    from scipy.special import erf

    a_w, sig = 1.2, 8.0

    def warp(sv):
        return sv + a_w * sig * np.sqrt(np.pi) / 2 * erf(sv / sig)

    su = 0.985 / (2 * warp(smax))
    gap = 0.02
    sv_ = (0.985 - gap) / ((t_max - t_min) + 2 * r_cap)
    uv_head = np.stack([(warp(pts[:, 0]) + warp(smax)) * su + 0.0075, (pts[:, 1] - t_min) * sv_ + 0.0075], axis=1)
    cap_off = np.array([0.5, (t_max - t_min) * sv_ + 0.0075 + gap + r_cap * sv_])
    # the cap's u scale matches the head chart's v scale (su * 1.6 ~ sv_), so its texels are square
    uv_cap = cap_pts * np.array([su * 1.6, sv_]) + cap_off
    uv = np.vstack([uv_head, uv_cap])
    if uv[:, 1].max() > 0.995 or uv[:, 0].max() > 0.995:
        raise RuntimeError("demo face UV layout does not fit")

    faces_v = np.vstack([pos_index[tri], cap_vidx[cap_tri]])
    faces_uv = np.vstack([tri, len(pts) + cap_tri])
    chart = np.concatenate([np.zeros(len(tri), np.int32), np.ones(len(cap_tri), np.int32)])

    # consistent winding: counter-clockwise in UV; the cap chart is laid out so that this
    # is also outward in 3D (checked below)
    a = _signed_area(uv[faces_uv])
    flip = a < 0
    faces_v[flip] = faces_v[flip][:, ::-1]
    faces_uv[flip] = faces_uv[flip][:, ::-1]
    n3 = np.cross(positions[faces_v[:, 1]] - positions[faces_v[:, 0]], positions[faces_v[:, 2]] - positions[faces_v[:, 0]])
    outward = np.einsum("ij,ij->i", n3, positions[faces_v].mean(axis=1) - CENTER)
    if (outward < 0).mean() > 0.01:
        raise RuntimeError("demo face winding inconsistent")

    face = DemoFace(positions=positions, uv=uv, faces_v=faces_v, faces_uv=faces_uv, face_chart=chart)
    face.landmarks = {
        "eye_L": [EYE_X, EYE_Y], "eye_R": [-EYE_X, EYE_Y], "mouth": [0.0, MOUTH_Y],
        "hinge": HINGE.tolist(),
    }
    face.targets = {name: positions + fn(positions) for name, fn in _SHAPE_FNS.items()}
    return face


def _signed_area(t):
    return 0.5 * ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))


def _fine_region(p):
    face = (p[..., 2] > 1.0) & (p[..., 1] > -13.0) & (p[..., 1] < 5.5) & (np.abs(p[..., 0]) < 6.8)
    ears = (np.abs(p[..., 1] - EAR_Y) < 3.5) & (np.abs(p[..., 2] - EAR_Z) < 2.2) & (np.abs(p[..., 0]) > 5.0)
    return face | ears


def _in_chart(dom, st, t_min, t_max, strict=False):
    m = 1e-9 if strict else 0.3 * H_COARSE
    return (st[:, 1] > t_min + m) & (st[:, 1] < t_max - m) & (np.abs(st[:, 0]) < np.pi * dom.r0 - m)


# --- blend shapes: displacement fields on welded positions -----------------------------

def _jaw_open(p, angle=np.radians(12.0)):
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    ax = np.abs(x)
    # the mandible: below a line running from the mouth slit out and up to the hinge; the
    # blend is sharp at the lips (the slit separates them) and soft over the cheeks
    side = _smoothstep(MOUTH_A - 0.2, 6.8, ax)
    y_line = MOUTH_Y + (HINGE[1] - 0.5 - MOUTH_Y) * side
    # the band widens around the corners: a narrow one folds the cheek into a crease
    # from each corner when the jaw closes past rest (viseme PP on a face parted at rest)
    soft = 0.25 + 1.2 * _smoothstep(MOUTH_A - 0.6, MOUTH_A + 1.2, ax)
    w = _smoothstep(y_line + soft, y_line - soft, y)
    w *= _smoothstep(HINGE[2] - 1.0, HINGE[2] + 2.0, z)           # nothing behind the hinge
    w *= _smoothstep(-18.0, -11.0, y)                             # the throat stretches, the neck stays
    q = p - HINGE
    c, s = np.cos(angle), np.sin(angle)
    # rotation about +X opening the mouth: the chin moves down and back
    yr = q[:, 1] * c - q[:, 2] * s
    zr = q[:, 1] * s + q[:, 2] * c
    d = np.zeros_like(p)
    d[:, 1] = (yr - q[:, 1]) * w
    d[:, 2] = (zr - q[:, 2]) * w
    return d


def _smile(side):
    def fn(p):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        front = _smoothstep(1.0, 4.0, z) * _smoothstep(0.0, 1.2, side * x)   # one side only
        cx = side * MOUTH_A
        g = _gauss(x, y, cx, MOUTH_Y, 1.3, 1.0) * front
        cheek = _gauss(x, y, side * 3.4, -4.2, 1.5, 1.3) * front
        d = np.zeros_like(p)
        d[:, 0] = side * 0.45 * g
        d[:, 1] = 0.75 * g + 0.35 * cheek
        d[:, 2] = -0.45 * g + 0.2 * cheek
        return d
    return fn


def _brow_inner_up(p):
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    front = _smoothstep(1.0, 4.0, z)
    g = (_gauss(x, y, 1.6, 2.4, 1.3, 1.1) + _gauss(x, y, -1.6, 2.4, 1.3, 1.1)) * front
    forehead = _gauss(x, y, 0.0, 5.0, 3.0, 2.0) * front
    d = np.zeros_like(p)
    d[:, 1] = 0.75 * g + 0.25 * forehead
    d[:, 2] = 0.05 * g
    return d


def _lid_profile(ex):
    """Height of the eye opening's upper edge above its centre line, per column ex."""
    return EYE_B * np.sqrt(np.clip(1 - ex ** 2, 0, 1)) * (1 - 0.25 * np.clip(ex, -1, 1) ** 2)


_LID_EX = np.linspace(-2.0, 2.0, 801)
_LID_BLUR = np.convolve(_lid_profile(_LID_EX), (lambda k: k / k.sum())(np.exp(-0.5 * (np.linspace(-1, 1, 201) / 0.22) ** 2)), "same")


def _blink(side):
    def fn(p):
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        cx = side * EYE_X
        ex = (x - cx) / EYE_A
        front = _smoothstep(1.0, 4.0, z)
        # upper edge of the (almond) opening above the centre, per column
        edge = _lid_profile(ex)
        above = y - (EYE_Y + edge)                # distance above the upper lid margin
        w = 1.0 - _smoothstep(0.0, 2.2, np.maximum(above, 0.0))
        w *= (y > EYE_Y - 0.05) * front
        w *= 1.0 - _smoothstep(1.05, 1.6, np.abs(ex))
        # the lid margin (the hole's upper edge) comes down to just above the lower lid; the
        # skin above it follows the margin's profile blurred sideways (it fades past the eye
        # corners instead of ending in the margin's square-root), so the lid does not shear
        smooth = np.interp(ex, _LID_EX, _LID_BLUR)
        beta = _smoothstep(0.0, 0.45, np.maximum(above, 0.0))
        amp = edge * (1 - beta) + smooth * beta
        d = np.zeros_like(p)
        d[:, 1] = -1.96 * amp * w
        d[:, 2] = 0.35 * amp / EYE_B * w * np.clip(1 - np.maximum(above, 0) / 2.2, 0, 1)   # over the eyeball
        return d
    return fn


_SHAPE_FNS = {
    "jawOpen": _jaw_open,
    "mouthSmile_L": _smile(+1),
    "mouthSmile_R": _smile(-1),
    "browInnerUp": _brow_inner_up,
    "eyeBlink_L": _blink(+1),
    "eyeBlink_R": _blink(-1),
}


# --- colour map ----------------------------------------------------------------------

def color_map(face: DemoFace, size: int = 512) -> np.ndarray:
    """Procedural skin colour, (size, size, 3) uint8, row 0 = top (v = 1)."""
    # texel centres -> surface points through the UV triangles
    half = max(16, size // 2)          # the colour features are smooth: locate texels at half size
    from scipy.ndimage import zoom
    Ph = _texel_positions(face, half).reshape(half, half, 3)
    P = np.stack([zoom(Ph[..., k], size / half, order=1, mode="nearest", grid_mode=True) for k in range(3)], axis=-1)
    P = P[:size, :size].reshape(-1, 3)
    base = np.array([222, 178, 152], dtype=np.float64)
    col = np.tile(base, (size * size, 1))
    x, y, z = np.nan_to_num(P[:, 0]), np.nan_to_num(P[:, 1]), np.nan_to_num(P[:, 2])
    front = _smoothstep(1.0, 5.0, z)
    lips = np.maximum(_gauss(x, y, 0, -6.95, 1.9, 0.35), _gauss(x, y, 0, -8.15, 1.75, 0.42)) * front
    lips = np.clip(lips * 1.6 - 0.35, 0, 1)
    blush = 0.5 * (_gauss(np.abs(x), y, 3.8, -3.2, 1.4, 1.2)) * front + 0.35 * _gauss(x, y, 0, -4.2, 0.9, 1.0) * front
    brows = _gauss(np.abs(x), y, 3.1, 2.15, 1.5, 0.28) * front * _smoothstep(5.2, 3.8, np.abs(x)) * _smoothstep(0.6, 1.2, np.abs(x))
    hair = _smoothstep(7.0, 8.6, y) + _smoothstep(-1.0, -4.0, z) * _smoothstep(-2.5, 1.5, y)
    hair = np.clip(hair, 0, 1)
    rng = np.random.default_rng(7)
    noise = rng.normal(0, 1, (size, size))
    from scipy.ndimage import gaussian_filter
    noise = (gaussian_filter(noise, 1.2) * 3.0 + gaussian_filter(noise, 6.0) * 10.0).reshape(-1)
    col = col * (1 - blush[:, None] * 0.18) + np.array([200, 110, 105]) * blush[:, None] * 0.18
    col = col * (1 - lips[:, None]) + np.array([170, 80, 82]) * lips[:, None]
    col = col * (1 - brows[:, None] * 0.75) + np.array([70, 48, 36]) * brows[:, None] * 0.75
    col = col * (1 - hair[:, None] * 0.9) + np.array([60, 42, 30]) * hair[:, None] * 0.9
    col += noise[:, None] * np.array([1.0, 0.8, 0.7])
    return np.clip(col, 0, 255).astype(np.uint8).reshape(size, size, 3)


def _texel_positions(face: DemoFace, size):
    """3D point of each texel centre, (size*size, 3), row 0 = top: the UV triangles scan-
    converted (all at once, vectorised over triangle x bounding-box texel), then texels
    outside every chart take their nearest covered neighbour's point."""
    from scipy.ndimage import distance_transform_edt

    t = face.uv[face.faces_uv] * size                      # (F, 3, 2), v up
    p = face.positions[face.faces_v]                       # (F, 3, 3)
    lo = np.floor(t.min(axis=1) - 0.5).astype(np.int64)
    k = int((np.ceil(t.max(axis=1) + 0.5).astype(np.int64) - lo).max()) + 1
    ox, oy = np.meshgrid(np.arange(k), np.arange(k))
    cx = lo[:, None, 0] + ox.ravel()[None, :]              # (F, k*k) texel columns
    cy = lo[:, None, 1] + oy.ravel()[None, :]              # texel rows counted from the bottom
    px, py = cx + 0.5, cy + 0.5
    x0, y0 = t[:, 0, 0:1], t[:, 0, 1:2]
    x1, y1 = t[:, 1, 0:1], t[:, 1, 1:2]
    x2, y2 = t[:, 2, 0:1], t[:, 2, 1:2]
    den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
    den = np.where(np.abs(den) < 1e-12, np.inf, den)
    l0 = ((y1 - y2) * (px - x2) + (x2 - x1) * (py - y2)) / den
    l1 = ((y2 - y0) * (px - x2) + (x0 - x2) * (py - y2)) / den
    l2 = 1.0 - l0 - l1
    m = (l0 >= 0) & (l1 >= 0) & (l2 >= 0) & (cx >= 0) & (cx < size) & (cy >= 0) & (cy < size)
    fi, ci = np.nonzero(m)
    pts = l0[fi, ci, None] * p[fi, 0] + l1[fi, ci, None] * p[fi, 1] + l2[fi, ci, None] * p[fi, 2]
    grid = np.zeros((size, size, 3))
    covered = np.zeros((size, size), bool)
    rows = size - 1 - cy[fi, ci]
    grid[rows, cx[fi, ci]] = pts
    covered[rows, cx[fi, ci]] = True
    _, (iy, ix) = distance_transform_edt(~covered, return_indices=True)
    return grid[iy, ix].reshape(-1, 3)


# --- writing -----------------------------------------------------------------------

def _topology_text(face: DemoFace) -> str:
    """The `vt` and `f` lines, the same in the neutral and every target (formatted once)."""
    vt = "\n".join(f"vt {u:.6f} {v:.6f}" for u, v in face.uv)
    idx = np.stack([face.faces_v + 1, face.faces_uv + 1], axis=2).reshape(len(face.faces_v), 6)
    f = "\n".join("f %d/%d %d/%d %d/%d" % tuple(r) for r in idx.tolist())
    return f"{vt}\nusemtl skin\n{f}\n"


def _write_obj(path: Path, positions: np.ndarray, topology: str, mtl: str | None):
    head = ["# FaceLib default face (procedural, generated by facelib-bake demo-face)",
            "# units: cm (centimetres), +Y up, +Z forward; _L = the subject's left = +X"]
    if mtl:
        head.append(f"mtllib {mtl}")
    v = "\n".join("v %.6f %.6f %.6f" % tuple(r) for r in positions.tolist())
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(head) + "\n" + v + "\n" + topology)
    tmp.replace(path)


def write_face(out: str | Path, color_size: int = 512) -> dict:
    """Write neutral.obj, neutral.mtl, color.png and targets/NAME.obj into `out`."""
    from PIL import Image

    out = Path(out)
    (out / "targets").mkdir(parents=True, exist_ok=True)
    face = build_face()
    Image.fromarray(color_map(face, color_size)).save(out / "color.png")
    (out / "neutral.mtl").write_text("newmtl skin\nKd 1.0 1.0 1.0\nmap_Kd color.png\n")
    topology = _topology_text(face)
    _write_obj(out / "neutral.obj", face.positions, topology, "neutral.mtl")
    for name, pos in face.targets.items():
        _write_obj(out / "targets" / f"{name}.obj", pos, topology, None)
    lo, hi = face.positions.min(axis=0), face.positions.max(axis=0)
    return {
        "out": str(out), "vertices": int(len(face.positions)), "uv_vertices": int(len(face.uv)),
        "triangles": int(len(face.faces_v)), "targets": sorted(face.targets),
        "bounds_cm": [*map(float, lo), *map(float, hi)],
    }
