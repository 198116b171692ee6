"""Waters' linear muscle, paper eq. 4-5 as docs/DESIGN.md §3.2 reads them.

For a vertex p with v = p - v1 (v1 the bony attachment, v2 the skin insertion), D = |v| and
alpha the angle between v and v2 - v1, inside the zone (alpha < Omega, D < Rf):

    p' = p + A(alpha) · r(D) · k · (-v̂)            (eq. 4, displacement toward the attachment)
    r = cos((1 - D/Rs) · π/2)        for D < Rs       (eq. 5, rises 0 -> 1 from v1 to Rs)
    r = cos((D - Rs)/(Rf - Rs) · π/2) for Rs <= D <= Rf (falls 1 -> 0 at Rf)
    A = cos(alpha/Omega · π/2)                        (eq. 4's cos(alpha), faded to 0 at the zone edge)

so the field is continuous everywhere and vanishes at v1, at Rf and at the zone's edge.
"""
from __future__ import annotations

import numpy as np


def radial_factor(D: np.ndarray, rs: float, rf: float) -> np.ndarray:
    """Eq. 5 with π/2 scaling; 0 outside [0, Rf]."""
    D = np.asarray(D, dtype=np.float64)
    r = np.where(D < rs, np.cos((1.0 - D / rs) * np.pi / 2), np.cos((D - rs) / (rf - rs) * np.pi / 2))
    return np.where((D >= 0) & (D <= rf), r, 0.0)


def angular_factor(alpha: np.ndarray, zone: float) -> np.ndarray:
    """cos(alpha) of eq. 4, scaled so it reaches 0 at the zone half-angle `zone` (radians)."""
    alpha = np.asarray(alpha, dtype=np.float64)
    return np.where(alpha < zone, np.cos(alpha / zone * np.pi / 2), 0.0)


def waters_linear(P: np.ndarray, v1, v2, rs: float, rf: float, zone: float, k: float) -> np.ndarray:
    """Displacement (n, 3) of points P for contraction k (model units at the peak)."""
    v1 = np.asarray(v1, dtype=np.float64)
    axis = np.asarray(v2, dtype=np.float64) - v1
    axis /= np.linalg.norm(axis)
    v = np.asarray(P, dtype=np.float64) - v1
    D = np.linalg.norm(v, axis=1)
    vhat = np.divide(v, D[:, None], out=np.zeros_like(v), where=D[:, None] > 0)
    alpha = np.arccos(np.clip(vhat @ axis, -1.0, 1.0))
    w = angular_factor(alpha, zone) * radial_factor(D, rs, rf)
    w[D == 0] = 0.0
    return -(k * w)[:, None] * vhat


def field(P, N, g, frame, strength):
    return waters_linear(P, g["attachment"], g["insertion"], g["rs"], g["rf"], np.radians(g["zone_deg"]), strength)
