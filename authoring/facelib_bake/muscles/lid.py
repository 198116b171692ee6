"""Eyelid muscles (levator palpebrae, orbicularis oculi palpebral part): the lid rotates about
the eyeball centre around an axis parallel to the frame's x (docs/FACS-MUSCLES.md §3, "Lid").

The placed lid carries its own margin (corner, the opening's edge on this lid's side, corner:
the skin's eye-opening loop where the mesh has one, else the landmarks) and the opposite lid's
margin. With t the position along the corner line (0 and 1 at the corners) and d the distance
to the margin, the weight is w = cos(π/2 · d/R) (R the lid's radius). Only vertices on the
lid's side of the opening's mid-line at their t, and in front of the pivot, move, whatever way
they face (the margin and the lid's inside face the eyeball).

- A lid with `close` (the blink) moves each vertex by w · close · (o(t) − m(t)), the chord from
  the margin (m) to the opposite margin (o) at the same t: at close = 1 the margin lands on the
  opposite margin on any face, whatever its eye shape.
- Otherwise it turns by a fixed angle_deg · w · sqrt(sin(π·t)) (the canthi stay put); angle > 0
  turns the lid's front downward (closing the upper lid, opening the lower).
"""
from __future__ import annotations

import numpy as np

from .rotate import rotate


def _polyline_distance(P, pts):
    best = np.full(len(P), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(ab @ ab, 1e-30), 0, 1)
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * ab), axis=1))
    return best


def _along(P, c0, c1):
    span = c1 - c0
    return ((P - c0) @ span) / (span @ span)


def _profile(curve, c0, c1, values):
    """values (per curve point) as a function of t, for np.interp."""
    t = _along(curve, c0, c1)
    o = np.argsort(t)
    return t[o], values[o]


def _polar(P, pivot, frame):
    r = P - pivot
    u, v = r @ frame.axes[1], r @ frame.axes[2]
    return np.arctan2(u, v), np.hypot(u, v)


def lid_weight(P, N, g, frame):
    y, z = frame.axes[1], frame.axes[2]
    margin = np.asarray(g["margin"])
    c0, c1 = margin[0], margin[-1]
    d = _polyline_distance(P, margin)
    w = np.where(d < g["radius"], np.cos(np.pi / 2 * d / g["radius"]), 0.0)
    t = _along(P, c0, c1)
    inside = (t > 0) & (t < 1)
    if "opposite" in g:
        # the opening's mid-line at each t, halfway between the two margins
        opp = np.asarray(g["opposite"])
        tm, ym = _profile(margin, c0, c1, margin @ y)
        to, yo = _profile(opp, c0, c1, opp @ y)
        mid_y = 0.5 * (np.interp(t, tm, ym) + np.interp(t, to, yo))
    else:
        mid_y = g["opening_mid"] @ y
    above = (P @ y) > mid_y
    w *= inside & (above if g["upper"] else ~above)
    # no test on the normal: the lid's margin and its inside (facing the eyeball) move with it
    w *= ((P - g["pivot"]) @ z) > 0
    return w, t


def field(P, N, g, frame, strength):
    w, t = lid_weight(P, N, g, frame)
    pivot = np.asarray(g["pivot"])
    if "close" in g:
        # the margin's chord to the opposite margin at each t, fading with the distance from the
        # margin: at close = 1 the margin lands exactly on the opposite one. (A map is linear in
        # its weight, so only this full-weight field matters: a rotation about the eyeball gives
        # the same margin motion but folds the skin between the margin and the brow.)
        margin, opp = np.asarray(g["margin"]), np.asarray(g["opposite"])
        c0, c1 = margin[0], margin[-1]
        tt = np.clip(t, 0, 1)
        chord = np.stack([np.interp(tt, *_profile(opp, c0, c1, opp[:, k]))
                          - np.interp(tt, *_profile(margin, c0, c1, margin[:, k])) for k in range(3)], axis=1)
        return (w * g["close"])[:, None] * chord
    w *= np.sqrt(np.sin(np.pi * np.clip(t, 0, 1)))
    moved = rotate(P, pivot, frame.axes[0], np.radians(g["angle_deg"]) * w)
    return (moved - P) * (w > 0)[:, None]     # exactly 0 outside the lid (no rounding noise)
