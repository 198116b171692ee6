"""Rotation of points about an axis (Rodrigues), shared by the lid and the jaw."""
from __future__ import annotations

import numpy as np


def rotate(P: np.ndarray, pivot, axis, angle: np.ndarray) -> np.ndarray:
    """Rotate each point P[i] about the line (pivot, unit axis) by angle[i] radians (right hand)."""
    a = np.asarray(axis, dtype=np.float64)
    r = P - np.asarray(pivot, dtype=np.float64)
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return pivot + r * c + np.cross(a, r) * s + a * (r @ a)[:, None] * (1 - c)
