"""Openings of the skin (eye and mouth holes) and the lid margins they give.

A lid's margin is the edge of the skin's eye opening on that lid's side, between the two eye
corners; the landmarks (corner, two lid points, corner) are only a coarse polyline through it,
too coarse for a blink that must land the upper margin on the lower one within a fraction of
a millimetre. Where the skin has no opening at the eye (a closed-lid scan), the landmark
polylines stand in.
"""
from __future__ import annotations

import numpy as np

RING_R = [36, 37, 38, 39, 40, 41]   # landmark order round each eye
RING_L = [42, 43, 44, 45, 46, 47]


def boundary_loops(F: np.ndarray) -> list[np.ndarray]:
    import igl
    if not len(F):
        return []
    return [np.asarray(l, dtype=np.int64) for l in igl.boundary_loop_all(np.ascontiguousarray(F, dtype=np.int64))]


def _landmark_margins(margin_ids, lm):
    ring = RING_R if margin_ids[0] in RING_R else RING_L
    i0 = ring.index(margin_ids[0])
    step = 1 if ring[(i0 + 1) % 6] == margin_ids[1] else -1
    other = [ring[(i0 - step * k) % 6] for k in range(len(ring) - len(margin_ids) + 2)]
    return np.array([lm[i] for i in margin_ids]), np.array([lm[i] for i in other])


def lid_margins(skin, margin_ids: list[int], lm: dict, frame) -> tuple[np.ndarray, np.ndarray, str]:
    """(this lid's margin, the opposite lid's margin, where from), each a polyline from the corner
    margin_ids[0] to the corner margin_ids[-1], model units."""
    c0, c1 = lm[margin_ids[0]], lm[margin_ids[-1]]
    ring = RING_R if margin_ids[0] in RING_R else RING_L
    centre = np.mean([lm[i] for i in ring], axis=0)
    width = np.linalg.norm(c1 - c0)
    best = None
    for loop in boundary_loops(skin.F):
        V = skin.P[loop]
        ext = np.linalg.norm(V.max(0) - V.min(0))
        off = np.linalg.norm(V.mean(0) - centre)
        if off < 0.5 * width and 0.6 * width < ext < 1.6 * width and (best is None or off < best[0]):
            best = (off, loop)
    if best is not None:
        loop = best[1]
        V = skin.P[loop]
        # the corners: the opening's extremes along the corner line (the landmark corners may
        # sit a little inside them, and the margins must span the opening to close it)
        along = V @ (c1 - c0)
        i0, i1 = int(np.argmin(along)), int(np.argmax(along))
        n = len(loop)
        fwd = [V[(i0 + k) % n] for k in range((i1 - i0) % n + 1)]
        back = [V[(i0 - k) % n] for k in range((i0 - i1) % n + 1)]
        if len(fwd) >= 3 and len(back) >= 3:
            fwd, back = np.array(fwd), np.array(back)
            y = frame.axes[1]
            mine_up = np.mean([lm[i] for i in margin_ids[1:-1]], axis=0) @ y > centre @ y
            up, down = (fwd, back) if fwd.mean(0) @ y > back.mean(0) @ y else (back, fwd)
            return (up, down, "opening") if mine_up else (down, up, "opening")
    m, o = _landmark_margins(margin_ids, lm)
    return m, o, "landmarks"
