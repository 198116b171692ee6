"""Sheet muscle (frontalis): a band pulling its skin along one direction (docs/FACS-MUSCLES.md §3).

The band runs from its fixed edge A (toward the hairline) to its insertion edge B (the brow),
B + length·û = A. With s = 1 - ((p - B)·û)/length (0 at A, 1 at B, > 1 below the brow) and w
the distance across the band from its mid-line (half-width W):

    Δp = k · f(s) · g(w) · û
    f = sin(π/2 · s) for 0 <= s <= 1, cos(π/2 · (s - 1)/taper) for 1 < s <= 1 + taper
    g = cos(π/2 · min(1, |w|/W))

û may lean forward (the brow rides up over the brow ridge). Only vertices facing forward and within `depth` behind B take part.
"""
from __future__ import annotations

import numpy as np


def profile_along(s: np.ndarray, taper: float) -> np.ndarray:
    s = np.asarray(s, dtype=np.float64)
    f = np.where(s <= 1.0, np.sin(np.pi / 2 * np.clip(s, 0, 1)), np.cos(np.pi / 2 * np.clip((s - 1.0) / taper, 0, 1)))
    return np.where((s >= 0) & (s <= 1 + taper), f, 0.0)


def field(P, N, g, frame, strength):
    B = np.asarray(g["insertion"]); u = np.asarray(g["direction"]); z = frame.axes[2]
    across = np.cross(u, z); across /= np.linalg.norm(across)
    q = P - B
    s = 1.0 - (q @ u) / g["length"]
    w = q @ across
    amp = profile_along(s, g["taper"]) * np.cos(np.pi / 2 * np.minimum(1.0, np.abs(w) / g["half_width"]))
    amp *= ((q @ z) > -g["depth"]) & ((N @ z) > 0.0)
    return (strength * amp)[:, None] * u
