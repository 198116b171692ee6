"""Bilabial closure fitted to the face: the lips of viseme PP (p, b, m) meet.

The library's PP (jaw at rest, mouthPress/mouthRoll on the lips) assumes a face whose lips
touch at rest. A face whose mouth rests parted (the default face: a slit 5–6 mm tall) kept a
gap at every p/b/m through which the teeth showed: its lip-press muscles close the middle of
the slit, not its sides. At bake the source displacements at the inner lips (the mouth
opening's loop: each upper vertex over the lower one nearest in x, the inner 90% of the
width, then moved to where the two lips come closest in front of the loop; without a loop
iBUG 61–63 over 67–65) make each pair's vertical gap linear in two
unknowns, a jaw raise j
on the package's jaw map (j ≤ 0: closing beyond rest, as a real jaw does from its parted rest
for a /p/) and a scale s on PP's lip weights:

    gap_k(j, s) = a_k + j·c_k + s·b_k

(a: rest, c: the jaw map, b: the library's lip weights). When the library's own weights
(j = 0, s = 1) leave a pair open, (j, s) is the bounded least-squares solution of
gap_k = −PRESS·max(a) (the lips just pressed: an exact 0 leaves pin-holes between the
rasterised edges; scipy's lsq_linear, j ∈ [−J_MAX, 0], s ∈ [S_MIN, S_MAX]), then j lowers
until no pair is above that, or reaches −J_MAX (a note says how far the lips stay apart). A face whose lips already
close keeps the library's weights."""
from __future__ import annotations

import numpy as np

PAIRS = ((61, 67), (62, 66), (63, 65))   # upper inner lip over lower inner lip, left to right
J_MAX = 0.35                              # at most a third of the jaw map's opening, the other way
S_MIN, S_MAX = 0.5, 2.5
PRESS = 0.05                              # target overlap: 5% of the rest gap (0.3 mm on the default face)
UP = 1                                    # packages are +Y up
INNER = 0.9                               # the loop's pairs: the middle 90% between the corners
STRIP = 0.04                              # a pair's lips: within 4% of the half-width of its x
OVERLAP = 0.25                            # front lips crossed by more than 25% of the rim's gap: not lips


def _loop_pairs(positions: np.ndarray, loop, faces=None) -> list[tuple[int, int]] | None:
    """Upper/lower vertex pairs across the mouth opening's loop."""
    if loop is None or len(loop) < 8:
        return None
    loop = np.asarray(loop)
    x, y = positions[loop, 0], positions[loop, UP]
    i0, i1 = int(np.argmin(x)), int(np.argmax(x))
    c0, c1 = positions[loop[i0]], positions[loop[i1]]
    mid, half = 0.5 * (c0[0] + c1[0]), 0.5 * (c1[0] - c0[0])
    line = c0[UP] + (x - c0[0]) / max(c1[0] - c0[0], 1e-12) * (c1[UP] - c0[UP])   # corner to corner
    inner = np.abs(x - mid) <= INNER * half
    upper, lower = loop[inner & (y > line)], loop[inner & (y < line)]
    if len(upper) < 2 or len(lower) < 2:
        return None
    lx = positions[lower, 0]
    pairs = [(int(u), int(lower[np.argmin(np.abs(lx - positions[u, 0]))])) for u in upper]
    return _front_pairs(positions, faces, upper, lower, pairs, half) if faces is not None else pairs


def _front_pairs(positions, faces, upper, lower, pairs, half):
    """Each pair moved to where its lips come closest: the upper lip's lowest and the lower
    lip's highest vertex in a strip around the pair's x. A mouth hole's rim can lie deep
    behind the lips (ICT-FaceKit: the rim 1.1 cm tall, the lips 0.8 mm apart in front of it):
    closing the rim crushed the lips. Which lip a vertex belongs to is the rim side it is
    nearer along the surface (the lips meet only at the corners)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra
    F = np.asarray(faces)
    E = np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]
    n = len(positions)
    G = sp.coo_matrix((np.linalg.norm(positions[E[:, 0]] - positions[E[:, 1]], axis=1), (E[:, 0], E[:, 1])),
                      shape=(n, n)).tocsr()
    du = dijkstra(G, directed=False, indices=np.asarray(upper), min_only=True, limit=half)
    dl = dijkstra(G, directed=False, indices=np.asarray(lower), min_only=True, limit=half)
    up, lo = np.flatnonzero(np.isfinite(du) & (du < dl)), np.flatnonzero(np.isfinite(dl) & (dl < du))
    up, lo = np.r_[up, upper], np.r_[lo, lower]
    h = STRIP * half
    out = []
    for u, l in pairs:
        x = positions[u, 0]
        su, sl = up[np.abs(positions[up, 0] - x) < h], lo[np.abs(positions[lo, 0] - x) < h]
        fu, fl = int(su[np.argmin(positions[su, UP])]), int(sl[np.argmax(positions[sl, UP])])
        # lips crossed by far more than a press near a corner: the strip took the other lip
        if positions[fu, UP] - positions[fl, UP] >= -OVERLAP * (positions[u, UP] - positions[l, UP]):
            out.append((fu, fl))
    return out or pairs


def _lip_vertices(positions: np.ndarray, landmarks: dict, loop=None, faces=None) -> list[tuple[int, int]] | None:
    pairs = _loop_pairs(positions, loop, faces)
    if pairs:
        return pairs
    if not landmarks or not all(k in landmarks for pair in PAIRS for k in pair):
        return None
    near = lambda k: int(np.argmin(np.linalg.norm(positions - np.asarray(landmarks[k], float), axis=1)))
    return [(near(u), near(l)) for u, l in PAIRS]


def closure_fit(jaw: dict, lips: dict, jaw_map: str | None, names: list[str], D: np.ndarray,
                positions: np.ndarray, landmarks: dict, loop=None, faces=None) -> tuple[float, float, dict]:
    """(j, s, facts): the jaw raise and lip scale that close the inner lips; the gaps (model units).
    faces: the skin's triangles (the lips' surfaces in front of the mouth loop)."""
    verts = _lip_vertices(positions, landmarks, loop, faces)
    index = {n: i for i, n in enumerate(names)}
    if verts is None or not (any(n in index for n in lips) or jaw_map in index):
        return 0.0, 1.0, {}

    def gaps(weights):
        d = np.zeros_like(positions)
        for n, w in weights.items():
            if n in index:
                d = d + w * D[index[n]]
        return np.array([d[u, UP] - d[l, UP] for u, l in verts])

    a = np.array([positions[u, UP] - positions[l, UP] for u, l in verts]) + gaps(jaw)
    b = gaps(lips)
    c = gaps({jaw_map: 1.0}) if jaw_map in index else np.zeros_like(a)
    facts = {"pairs": len(verts), "rest_gap": float(a.max()), "gap_before": float((a + b).max())}
    j, s = 0.0, 1.0
    if (a + b).max() > 0:
        from scipy.optimize import lsq_linear

        target = -PRESS * float(a.max())
        fit = lsq_linear(np.c_[c, b], target - a, bounds=([-J_MAX, S_MIN], [0.0, S_MAX]))
        j, s = (float(x) for x in fit.x)
        g = a + j * c + s * b - target
        if g.max() > 0 and (c > 0).all():   # the jaw closes every pair: raise it until none is above target
            j = max(-J_MAX, j - float((g / c).max()))
    facts["gap_after"] = float((a + j * c + s * b).max())
    facts["overlap_after"] = float((a + j * c + s * b).min())
    return j, s, facts


def close_bilabials(exprs: list[dict], names: list[str], D: np.ndarray, positions: np.ndarray,
                    landmarks: dict, loop=None, faces=None) -> tuple[list[dict], str | None]:
    """The library's expressions with viseme_PP (.jaw, .lips) fitted to close the lips, and a note."""
    by = {e["name"]: e for e in exprs}
    if not all(k in by for k in ("viseme_PP", "viseme_PP.jaw", "viseme_PP.lips")):
        return exprs, None
    jaw, lips = dict(by["viseme_PP.jaw"]["weights"]), by["viseme_PP.lips"]["weights"]
    open_jaw = by.get("viseme_aa.jaw", {}).get("weights", {})
    jaw_map = max(open_jaw, key=open_jaw.get) if open_jaw else None   # the map the open vowel drops the jaw with
    j, s, facts = closure_fit(jaw, lips, jaw_map, names, D, positions, landmarks, loop, faces)
    if not facts:
        return exprs, "viseme PP: no inner-lip landmarks, or no lip or jaw map; the lips' closure is not fitted"
    if j == 0.0 and s == 1.0:
        return exprs, (f"viseme PP: the library's weights close the inner lips (vertical gap {facts['rest_gap']:.4f} "
                       f"at rest, {facts['gap_before']:.4f} at PP, model units; {facts['pairs']} lip pairs)")
    if j != 0.0:
        jaw[jaw_map] = round(jaw.get(jaw_map, 0.0) + j, 6)
    scaled = {k: round(w * s, 6) for k, w in lips.items()}
    whole = dict(jaw)
    for k, w in scaled.items():
        whole[k] = round(whole.get(k, 0.0) + w, 6)
    by["viseme_PP.jaw"]["weights"], by["viseme_PP.lips"]["weights"], by["viseme_PP"]["weights"] = jaw, scaled, whole
    return exprs, (f"viseme PP fitted so the inner lips meet: {jaw_map} {j:+.3f}, lips ×{s:.3f} (vertical gap "
                   f"{facts['rest_gap']:.4f} at rest, {facts['gap_before']:.4f} with the library's weights, "
                   f"{facts['gap_after']:.4f} fitted, model units; {facts['pairs']} lip pairs)")
