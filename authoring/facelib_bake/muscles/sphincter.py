"""Sphincter muscle (orbicularis oris / oculi): elliptical contraction toward a centre.

In the face plane (frame x, y) around the centre c with semi-axes (lx, ly), a vertex has the
elliptical radius ρ = sqrt((qx/lx)² + (qy/ly)²). Its weight rises from the centre to the ring
at ρ = inner and falls to 0 at the ellipse (the Waters radial profile, π/2-scaled; with
inner = 0 it falls from the centre):

    f = sin(π/2 · ρ/inner) for ρ < inner, cos(π/2 · (ρ - inner)/(1 - inner)) for inner <= ρ <= 1
    Δp = k · f · (gx·(r̂·x)x + gy·(r̂·y)y + gz·z)

with r̂ the in-plane unit vector toward the centre. Gains pick the action: (1, 1, 0) tightens,
(0, 1, 0) presses the lips together, gz > 0 pushes forward (pucker, funnel). Only vertices
facing forward and less than `depth` behind the centre take part.
"""
from __future__ import annotations

import numpy as np


def profile(rho: np.ndarray, inner: float) -> np.ndarray:
    rho = np.asarray(rho, dtype=np.float64)
    if inner > 0:
        f = np.where(rho < inner, np.sin(np.pi / 2 * rho / inner), np.cos(np.pi / 2 * (rho - inner) / (1 - inner)))
    else:
        f = np.cos(np.pi / 2 * rho)
    return np.where(rho <= 1.0, f, 0.0)


def field(P, N, g, frame, strength):
    x, y, z = frame.axes
    q = P - np.asarray(g["centre"])
    qx, qy = q @ x, q @ y
    lx, ly = g["semi_axes"]
    rho = np.sqrt((qx / lx) ** 2 + (qy / ly) ** 2)
    amp = profile(rho, g["inner"]) * ((q @ z) > -g["depth"]) * ((N @ z) > 0.0)
    rl = np.hypot(qx, qy)
    rx = np.divide(-qx, rl, out=np.zeros_like(qx), where=rl > 0)
    ry = np.divide(-qy, rl, out=np.zeros_like(qy), where=rl > 0)
    gx, gy, gz = g["gain"]
    d = (gx * rx)[:, None] * x + (gy * ry)[:, None] * y + gz * z
    return (strength * amp)[:, None] * d
