"""The library's own parts (paper §4.1), generated: eyeball, teeth, gums, tongue, mouth cavity.

Each generator returns a `PartMesh` in the part's own frame (+Y up, +Z forward, like the
package), sized in *part units* that placement scales to the face:
- eye: unit eyeball (radius 1) centred at the origin, looking along +Z, with the cornea as
  a bulge (a sphere of radius 0.65 over the front ~31°, as in a human eye: eyeball 12 mm,
  cornea 7.8 mm) so the key light leaves a moving highlight on it. UVs are an azimuthal
  projection round the front pole: (u, v) − 0.5 = ½·√(θ/π)·(cos φ, sin φ), so the iris and
  pupil are discs in the texture, with the front given most of its texels.
- teeth_upper / teeth_lower: a dental arch of 16 teeth (8 a side) on a parabola, unit =
  the arch's width at the molars; incisal edges at y = 0, front of the incisors at z = 0,
  the arch running back to z = −0.9. Crowns grow away from the occlusal plane (up for the
  upper teeth is negative y: they hang down to y = 0 from the gums above).
- gums_upper / gums_lower: a band along the same arch holding the crowns' roots.
- tongue: a flattened, grooved ellipsoid lying on the floor of the lower arch.
- mouth / mouth_lower: the dark cavity behind the lips, an ellipsoidal bowl open to the
  front, in two halves: the roof stays with the skull, the floor turns with the jaw.
Textures are generated too (`texture(kind)`): numpy RGB images, no file is downloaded.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

IRIS_ANGLE = np.radians(31.0)      # iris / cornea edge seen from the eyeball centre
PUPIL_ANGLE = np.radians(8.5)
CORNEA_RADIUS = 0.65               # x eyeball radius
ARCH_DEPTH = 0.9                   # incisors to the last molars, x arch width


@dataclass
class PartMesh:
    positions: np.ndarray   # (N, 3) float64
    normals: np.ndarray     # (N, 3) unit
    uv: np.ndarray          # (N, 2) v up
    faces: np.ndarray       # (F, 3) int64, counter-clockwise seen from outside

    def tangents(self) -> np.ndarray:
        """(N, 4) unit tangents ⟂ N with w = +1 (a deterministic frame: parts carry no maps)."""
        n = self.normals
        ref = np.where(np.abs(n[:, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        t = ref - n * np.sum(ref * n, axis=1, keepdims=True)
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        return np.c_[t, np.ones(len(t))]


def _grid_faces(rows: int, cols: int, wrap: bool) -> np.ndarray:
    """Quads of a (rows+1) x (cols+1 or cols when wrapping) vertex grid, as triangles."""
    stride = cols if wrap else cols + 1
    f = []
    for r in range(rows):
        for c in range(cols):
            a = r * stride + c
            b = r * stride + (c + 1) % stride if wrap else a + 1
            f += [(a, a + stride, b), (b, a + stride, b + stride)]
    return np.asarray(f, dtype=np.int64)


def _normals(P: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.zeros_like(P)
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    for k in range(3):
        np.add.at(n, F[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n[ln[:, 0] == 0] = [0, 0, 1]
    ln[ln == 0] = 1
    return n / ln


def _merge(parts: list[PartMesh]) -> PartMesh:
    off, P, N, U, F = 0, [], [], [], []
    for p in parts:
        P.append(p.positions), N.append(p.normals), U.append(p.uv), F.append(p.faces + off)
        off += len(p.positions)
    return PartMesh(np.concatenate(P), np.concatenate(N), np.concatenate(U), np.concatenate(F))


def _ellipsoid(centre, radii, rows=10, cols=16, squash=None) -> PartMesh:
    """A closed ellipsoid; `squash(x, y, z)` may reshape the unit sphere before scaling."""
    th = np.linspace(0, np.pi, rows + 1)
    ph = np.linspace(0, 2 * np.pi, cols, endpoint=False)
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    x, y, z = np.sin(T) * np.cos(Ph), np.cos(T), np.sin(T) * np.sin(Ph)
    if squash is not None:
        x, y, z = squash(x, y, z)
    P = np.c_[x.ravel(), y.ravel(), z.ravel()] * np.asarray(radii) + np.asarray(centre)
    F = _grid_faces(rows, cols, wrap=True)[:, [0, 2, 1]]
    uv = np.c_[(Ph / (2 * np.pi)).ravel(), 1 - (T / np.pi).ravel()]
    return PartMesh(P, _normals(P, F), uv, F)


def eye(rows: int = 48, cols: int = 64) -> PartMesh:
    """Unit eyeball, front pole +Z, cornea bulge over the iris."""
    th = np.linspace(0, np.pi, rows + 1)          # angle from +Z
    ph = np.linspace(0, 2 * np.pi, cols, endpoint=False)
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    r = np.ones_like(T)
    # cornea: the sphere of radius CORNEA_RADIUS through the limbus circle, in front of it
    rc = CORNEA_RADIUS
    lim_z, lim_r = np.cos(IRIS_ANGLE), np.sin(IRIS_ANGLE)
    cz = lim_z - np.sqrt(rc ** 2 - lim_r ** 2)     # cornea centre on the axis
    inside = T < IRIS_ANGLE
    # ray from the eyeball centre at angle T meets the cornea sphere at distance s
    ct = np.cos(T[inside])
    s = cz * ct + np.sqrt(rc ** 2 - cz ** 2 * (1 - ct ** 2))
    r[inside] = np.maximum(1.0, s)
    x, y, z = r * np.sin(T) * np.cos(Ph), r * np.sin(T) * np.sin(Ph), r * np.cos(T)
    P = np.c_[x.ravel(), y.ravel(), z.ravel()]
    # the front pole row collapses to one point: keep the grid, degenerate triangles dropped
    F = _grid_faces(rows, cols, wrap=True)
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    F = F[np.linalg.norm(np.cross(b - a, c - a), axis=1) > 1e-12]
    # outward = counter-clockwise: flip if the first triangle points inward
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    if np.mean(np.sum(fn * P[F[:, 0]], axis=1)) < 0:
        F = F[:, [0, 2, 1]]
    rho = 0.5 * np.sqrt(T / np.pi).ravel()
    uv = np.c_[0.5 + rho * np.cos(Ph).ravel(), 0.5 + rho * np.sin(Ph).ravel()]
    return PartMesh(P, _normals(P, F), uv, F)


# tooth types front to back: (half-width along the arch, crown height, thickness front-back)
TEETH = [(0.055, 0.20, 0.05), (0.045, 0.18, 0.05), (0.045, 0.20, 0.07), (0.045, 0.15, 0.09),
         (0.045, 0.14, 0.09), (0.065, 0.13, 0.11), (0.062, 0.12, 0.11), (0.055, 0.11, 0.10)]


def _arch(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points of the arch: x = ±0.5·|t|^0.7-shaped parabola; t in [-1, 1] along it."""
    x = 0.5 * np.sign(t) * np.abs(t) ** 0.8
    z = -ARCH_DEPTH * (np.abs(t) ** 1.6)
    return x, z


def _arch_param(n_teeth: int = 8) -> list[float]:
    """Arch parameter of each tooth's centre, by arc length of the tooth widths."""
    ts = np.linspace(0, 1, 2001)
    x, z = _arch(ts)
    s = np.r_[0, np.cumsum(np.hypot(np.diff(x), np.diff(z)))]
    widths = [2 * t[0] for t in TEETH[:n_teeth]]
    total = sum(widths)
    out, acc = [], 0.0
    for wdt in widths:
        out.append(float(np.interp((acc + wdt / 2) / total * s[-1], s, ts)))
        acc += wdt
    return out


def _rounded_box(u, v, w, k=0.55):
    """Push the unit sphere towards a cube (a superellipsoid): a crown's shape."""
    return np.sign(u) * np.abs(u) ** k, np.sign(v) * np.abs(v) ** k, np.sign(w) * np.abs(w) ** k


def teeth(lower: bool = False) -> PartMesh:
    """Crowns of 16 teeth along the arch; lower = mirrored down, a little narrower."""
    parts = []
    up = -1.0 if lower else 1.0         # the crowns grow from the occlusal plane towards their gums
    shrink = 0.93 if lower else 1.0
    for side in (-1, 1):
        for (hw, hh, th), t in zip(TEETH, _arch_param()):
            x, z = _arch(np.array([side * t]))
            dx, dz = _arch(np.array([side * (t + 1e-3)]))
            ang = np.arctan2(float(dz[0] - z[0]), float(dx[0] - x[0]))
            c, s = np.cos(ang), np.sin(ang)

            e = _ellipsoid((0, 0, 0), (hw * 1.02 * shrink, hh / 2, th / 2 * shrink), rows=6, cols=10, squash=_rounded_box)
            P = e.positions.copy()
            # rotate about Y so the crown follows the arch, then place; incisal edge at y = 0
            R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
            P = P @ R.T
            P += [float(x[0]) * shrink, up * hh / 2, float(z[0]) * shrink - th / 2 * 0.6]
            parts.append(PartMesh(P, _normals(P, e.faces), e.uv, e.faces))
    m = _merge(parts)
    # uv.v = 1 at the incisal edge, 0 at the gum line: the texture yellows towards the gums
    h = np.abs(m.positions[:, 1]) / max(t[1] for t in TEETH)
    m.uv = np.c_[np.clip(m.uv[:, 0], 0, 1), np.clip(1 - h, 0, 1)]
    return m


def gums(lower: bool = False, rows: int = 6, cols: int = 48) -> PartMesh:
    """A band along the arch, covering the crowns' roots, from the arch's inside to its outside."""
    up = -1.0 if lower else 1.0
    shrink = 0.93 if lower else 1.0
    t = np.linspace(-1.0, 1.0, cols + 1)
    x, z = _arch(t)
    dx, dz = np.gradient(x), np.gradient(z)
    ln = np.hypot(dx, dz)
    ox, oz = dz / ln, -dx / ln                   # outward normal of the arch in the xz-plane
    a = np.linspace(-np.pi / 2, np.pi / 2 + 0.6, rows + 1)   # around the band's cross-section
    base = 0.17                                   # gum line above the incisal edge
    P = []
    for ai in a:
        radial, vert = 0.085 * np.cos(ai), 0.09 * np.sin(ai)
        P.append(np.c_[(x + ox * radial) * shrink, np.full_like(x, up * (base + vert)), (z + oz * radial) * shrink - 0.03])
    P = np.concatenate(P)
    F = _grid_faces(rows, cols, wrap=False)
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    if np.mean(np.sum(fn * (P[F[:, 0]] - [0, P[:, 1].mean(), -0.45]), axis=1)) < 0:   # outward
        F = F[:, [0, 2, 1]]
    uv = np.c_[np.tile(np.linspace(0, 1, cols + 1), rows + 1), np.repeat(np.linspace(0, 1, rows + 1), cols + 1)]
    return PartMesh(P, _normals(P, F), uv, F)


def tongue() -> PartMesh:
    """Flattened ellipsoid with a median groove, tip at z ≈ −0.08, on the lower arch floor."""
    def groove(u, v, w):
        v = np.where(v > 0, v * (1 - 0.35 * np.exp(-(u / 0.25) ** 2)), v * 0.6)
        return u, v, w
    m = _ellipsoid((0, 0.02, -0.5), (0.36, 0.09, 0.45), rows=16, cols=28, squash=groove)
    return m


def mouth(lower: bool = False, rows: int = 12, cols: int = 32, overlap: float = 0.6) -> PartMesh:
    """Half of the cavity: the back half of an ellipsoid (open towards +Z, rim at z = 0), its
    inside facing the front. The upper half (roof, back wall) stays with the skull, the lower
    (floor) turns with the jaw; each reaches `overlap` radians past the occlusal plane so the
    back wall stays closed while the jaw opens."""
    t0, t1 = (0.5 * np.pi - overlap, np.pi) if lower else (0.0, 0.5 * np.pi + overlap)
    th = np.linspace(t0, t1, rows + 1)              # from the top (0) to the bottom (pi)
    ph = np.linspace(np.pi, 2 * np.pi, cols + 1)    # back half: sin(ph) <= 0
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    x, y, z = np.sin(T) * np.cos(Ph), np.cos(T), np.sin(T) * np.sin(Ph)
    P = np.c_[x.ravel() * 0.6, y.ravel() * 0.42, z.ravel() * 0.95]
    # the rim follows the face: it recedes towards the corners and under the nose / chin
    P[:, 2] -= 0.35 * (P[:, 0] / 0.6) ** 2 + 0.25 * (P[:, 1] / 0.42) ** 2
    F = _grid_faces(rows, cols, wrap=False)
    fn = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    if np.mean(np.sum(fn * P[F[:, 0]], axis=1)) > 0:     # normals point inward (seen from the front)
        F = F[:, [0, 2, 1]]
    uv = np.c_[(Ph - np.pi).ravel() / np.pi, 1 - T.ravel() / np.pi]
    return PartMesh(P, _normals(P, F), uv, F)


GENERATORS = {"eye": eye, "teeth_upper": lambda: teeth(False), "teeth_lower": lambda: teeth(True),
              "gums_upper": lambda: gums(False), "gums_lower": lambda: gums(True), "tongue": tongue,
              "mouth": lambda: mouth(False), "mouth_lower": lambda: mouth(True)}


# ---- textures ------------------------------------------------------------------------------
def _noise(h: int, w: int, scale: float, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] (bilinear upsampling of a coarse random grid)."""
    rng = np.random.default_rng(seed)
    gh, gw = max(2, int(h / scale) + 2), max(2, int(w / scale) + 2)
    g = rng.random((gh, gw))
    yy, xx = np.mgrid[0:h, 0:w] / scale
    y0, x0 = yy.astype(int), xx.astype(int)
    fy, fx = yy - y0, xx - x0
    fy, fx = fy * fy * (3 - 2 * fy), fx * fx * (3 - 2 * fx)
    a = g[y0, x0] * (1 - fx) + g[y0, x0 + 1] * fx
    b = g[y0 + 1, x0] * (1 - fx) + g[y0 + 1, x0 + 1] * fx
    return a * (1 - fy) + b * fy


def eye_texture(size: int = 512, iris=(0.30, 0.20, 0.11), seed: int = 7) -> np.ndarray:
    """(size, size, 3) uint8: sclera with faint vessels towards the back, iris with radial
    fibres and a dark limbal ring, black pupil; row 0 = the top (v = 1)."""
    yy, xx = np.mgrid[0:size, 0:size]
    u, v = (xx + 0.5) / size - 0.5, 0.5 - (yy + 0.5) / size
    theta = np.pi * (2 * np.hypot(u, v)) ** 2        # angle from the front pole (see eye())
    phi = np.arctan2(v, u)
    sclera = np.array([0.92, 0.90, 0.86])
    vessels = np.clip(_noise(size, size, 24, seed) - 0.55, 0, 1) * np.clip((theta - 1.0) / 1.0, 0, 1)
    img = sclera[None, None, :] + np.array([0.0, -0.25, -0.25]) * vessels[..., None]
    rad = theta / IRIS_ANGLE                          # 0 centre .. 1 limbus
    fib = 0.5 + 0.5 * np.sin(phi * 60 + 8 * _noise(size, size, 4, seed + 1))
    fib = 0.75 + 0.25 * fib * _noise(size, size, 3, seed + 2)
    ic = np.asarray(iris)[None, None, :] * fib[..., None] * (0.7 + 0.6 * np.clip(1 - rad, 0, 1))[..., None]
    collar = np.exp(-((rad - 0.45) / 0.08) ** 2)[..., None]
    ic = ic * (1 + 0.5 * collar)
    limbal = np.clip((rad - 0.82) / 0.18, 0, 1)[..., None]
    ic = ic * (1 - 0.75 * limbal)
    in_iris = (rad < 1.0)[..., None]
    img = np.where(in_iris, ic, img)
    blend = np.clip((rad - 0.98) / 0.06, 0, 1)[..., None]      # soft limbus into the sclera
    img = np.where((rad >= 0.98)[..., None] & (rad < 1.04)[..., None], ic * (1 - blend) + img * blend, img)
    pupil = theta < PUPIL_ANGLE
    img[pupil] = [0.02, 0.02, 0.025]
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


FLAT = {"teeth": (0.93, 0.90, 0.80), "gums": (0.80, 0.42, 0.44), "tongue": (0.78, 0.38, 0.40),
        "mouth": (0.16, 0.05, 0.05)}


def flat_texture(material: str, size: int = 64, seed: int = 3) -> np.ndarray:
    """Small colour texture of a material: teeth yellow towards the gums (v = 0), the rest
    carry a faint mottling."""
    base = np.asarray(FLAT[material])
    n = _noise(size, size, 8, seed)[..., None]
    img = base[None, None, :] * (0.9 + 0.2 * n)
    if material == "teeth":
        v = 1 - (np.arange(size)[:, None, None] + 0.5) / size      # row 0 = v 1 = incisal edge
        img = img * (1 - 0.12 * (1 - v)) + np.array([0.0, -0.02, -0.08]) * (1 - v)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def texture(kind: str) -> np.ndarray:
    return eye_texture() if kind == "eye" else flat_texture(MATERIAL[kind])


MATERIAL = {"eye": "eye", "teeth_upper": "teeth", "teeth_lower": "teeth", "gums_upper": "gums",
            "gums_lower": "gums", "tongue": "tongue", "mouth": "mouth", "mouth_lower": "mouth"}
FOLLOWS = {"eye": "gaze", "teeth_upper": "skull", "gums_upper": "skull", "mouth": "skull",
           "teeth_lower": "jaw", "gums_lower": "jaw", "tongue": "jaw", "mouth_lower": "jaw"}
