"""The jaw: the lower face rotates about a hinge axis through the jaw joints (parallel to the
frame's x), with smooth falloff into the cheeks and neck, carrying the lower teeth rigidly
(docs/FACS-MUSCLES.md §4).

Skin weight = (below the lip line: a smooth step over `lip_blend`, made sharp between the mouth
corners where the lips' normals tell the lower lip (facing up) from the upper) × (inside the jaw region:
an ellipse in the face plane around the chin, 1 inside `inner`, cosine falloff to 0 at its
edge) × (in front of the hinge). Rigid pieces of the teeth/gum/tongue parts (connected components) move whole when their
centroid lies below the occlusal plane (through `teeth_plane.point`, tilted up toward the back);
a large piece that straddles the plane (gums and tongue modelled as one mesh) is cut at it.
Angle > 0 opens the mouth; `slide` moves the jaw forward by that much at full activation.
"""
from __future__ import annotations

import numpy as np

from .rotate import rotate


LARGE_PIECE = 500   # vertices: above this a rigid part's piece is gums/tongue, not a tooth


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0, 1)
    return t * t * (3 - 2 * t)


def skin_weight(P, g, frame, N=None):
    x, y, z = frame.axes
    line = np.asarray(g["lip_line"])
    lx, ly = line @ x, line @ y
    order = np.argsort(lx)
    px, py = P @ x, P @ y
    # beyond the mouth corners the line rises toward the jaw joints (the cheek stays put)
    ylin = np.interp(px, lx[order], ly[order])
    left, right = lx[order][0], lx[order][-1]
    ylin = ylin + g["corner_rise"] * (np.maximum(left - px, 0) + np.maximum(px - right, 0))
    w = smoothstep(0.0, g["lip_blend"], ylin - py)
    if N is not None:
        # where the lips touch the step is sharp: the lower lip's contact surface faces up, the
        # upper lip's down, so within the blend band (between the corners) such a vertex's normal
        # says which jaw it is on; forward-facing rims of an open mouth keep the smooth step
        band = (np.abs(ylin - py) < g["lip_blend"]) & (px > left) & (px < right)
        ny = N @ y
        w = np.where(band & (ny > 0.5), 1.0, np.where(band & (ny < -0.5), 0.0, w))
    # round the opening: near the corners the lower lip follows the jaw only some way below the
    # line (the corners themselves stay closed), fading in over 4 blend widths
    t = np.clip(np.minimum(px - left, right - px) / (right - left), 0.0, 0.5)
    taper = smoothstep(0.0, 0.3, t)
    w *= taper + (1.0 - taper) * smoothstep(0.0, 4 * g["lip_blend"], ylin - py)
    cx, cy = g["region"]["centre"] @ x, g["region"]["centre"] @ y
    ax, ay = g["region"]["semi_axes"]
    rho = np.sqrt(((px - cx) / ax) ** 2 + ((py - cy) / ay) ** 2)
    inner = g["region"]["inner"]
    w *= np.where(rho < inner, 1.0, np.where(rho < 1, np.cos(np.pi / 2 * (rho - inner) / (1 - inner)), 0.0))
    # nothing behind the hinge moves (the back of the neck)
    w *= smoothstep(0.0, g["lip_blend"] * 4, (P - g["hinge"]) @ z)
    return w


def rigid_weight(P, comp, is_rigid, g, frame):
    n = np.asarray(g["teeth_plane"]["normal"])
    pt = np.asarray(g["teeth_plane"]["point"])
    below = (P - pt) @ n < 0
    w = np.zeros(len(P))
    for c in np.unique(comp[is_rigid]):
        s = (comp == c) & is_rigid
        # a small piece (a tooth) moves whole, by the side its centroid is on; a large piece
        # (gums and tongue modelled as one mesh) is cut at the plane
        if s.sum() > LARGE_PIECE:
            w[s] = below[s]
        else:
            w[s] = float((P[s].mean(0) - pt) @ n < 0)
    return w


def field(P, N, g, frame, strength, comp=None, is_skin=None, is_rigid=None):
    w = skin_weight(P, g, frame, N)
    if is_skin is not None:
        rigid = ~is_skin if is_rigid is None else is_rigid
        w = np.where(is_skin, w, np.where(rigid, rigid_weight(P, comp, rigid, g, frame), 0.0))
    moved = rotate(P, g["hinge"], frame.axes[0], np.radians(g["angle_deg"]) * w)
    return moved - P + (w * g["slide"])[:, None] * frame.axes[2]
