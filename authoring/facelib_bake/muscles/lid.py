"""Eyelid muscles (levator palpebrae, orbicularis oculi palpebral part): the lid rotates about
the eyeball centre around an axis parallel to the frame's x (docs/FACS-MUSCLES.md §3, "Lid").

Weight w = cos(π/2 · d/R) with d the distance to the lid-margin polyline (corner, two margin
points, corner) and R the lid's radius, times sin(π·t) along the margin (t = 0 and 1 at the
two corners) so the canthi stay put. Only vertices on the lid's side of the eye opening (above
the opening's mid-line for the upper lid, below it for the lower) and in front of the pivot
move. Angle > 0 turns the lid's front downward (closing the upper lid, opening the lower).
"""
from __future__ import annotations

import numpy as np

from .rotate import rotate


def _polyline_distance(P, pts):
    best = np.full(len(P), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((P - a) @ ab) / (ab @ ab), 0, 1)
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * ab), axis=1))
    return best


def lid_weight(P, N, g, frame):
    x, y, z = frame.axes
    margin = np.asarray(g["margin"])
    c0, c1 = margin[0], margin[-1]
    d = _polyline_distance(P, margin)
    w = np.where(d < g["radius"], np.cos(np.pi / 2 * d / g["radius"]), 0.0)
    span = c1 - c0
    t = ((P - c0) @ span) / (span @ span)
    w *= np.where((t > 0) & (t < 1), np.sqrt(np.sin(np.pi * np.clip(t, 0, 1))), 0.0)
    mid_y = g["opening_mid"] @ y     # height of the eye opening's centre
    above = (P @ y) > mid_y
    w *= above if g["upper"] else ~above
    w *= ((P - g["pivot"]) @ z) > 0
    w *= (N @ z) > -0.2
    return w


def field(P, N, g, frame, strength):
    w = lid_weight(P, N, g, frame)
    moved = rotate(P, g["pivot"], frame.axes[0], np.radians(g["angle_deg"]) * w)
    return moved - P
