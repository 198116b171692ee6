"""Anatomical sanity against an artist's rig: per AU, the cosine similarity between the muscle
field(s) for that AU and the blend shape for it, over the positions the blend shape moves.

Both fields are taken per welded position of the muscles' domain (skin plus the rigid parts
the jaw carries). "Moves" = |d| >= 1% of the blend shape's largest displacement. The muscle
contractions k are fitted to the blend shape by non-negative least squares first (one k per
muscle, so for one muscle the cosine does not depend on k at all).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import nnls

MOVE_FRACTION = 0.01

# (AU, muscles (with {s} = R/L side), ICT blend shape (with {s})), sides: "RL" or "M"
ICT_PAIRS = [
    ("AU1", ["frontalis_medial_{s}"], "browInnerUp_{s}", "RL"),
    ("AU2", ["frontalis_lateral_{s}"], "browOuterUp_{s}", "RL"),
    ("AU4", ["corrugator_{s}", "procerus"], "browDown_{s}", "RL"),
    ("AU5", ["levator_palpebrae_{s}"], "eyeWide_{s}", "RL"),
    ("AU6", ["orbicularis_oculi_orbital_{s}"], "cheekSquint_{s}", "RL"),
    ("AU7", ["orbicularis_oculi_palpebral_lower_{s}"], "eyeSquint_{s}", "RL"),
    ("AU9", ["levator_labii_superioris_alaeque_nasi_{s}"], "noseSneer_{s}", "RL"),
    ("AU10", ["levator_labii_superioris_{s}"], "mouthUpperUp_{s}", "RL"),
    ("AU10", ["levator_labii_superioris_R", "levator_labii_superioris_L"], "mouthShrugUpper", "M"),
    ("AU12", ["zygomaticus_major_{s}"], "mouthSmile_{s}", "RL"),
    ("AU14", ["buccinator_{s}"], "mouthDimple_{s}", "RL"),
    ("AU15", ["depressor_anguli_oris_{s}"], "mouthFrown_{s}", "RL"),
    ("AU16", ["depressor_labii_inferioris_{s}"], "mouthLowerDown_{s}", "RL"),
    ("AU17", ["mentalis_R", "mentalis_L"], "mouthShrugLower", "M"),
    ("AU18", ["orbicularis_oris_pucker", "incisivus_superior_R", "incisivus_superior_L", "incisivus_inferior_R",
              "incisivus_inferior_L"], "mouthPucker", "M"),
    ("AU20", ["risorius_{s}"], "mouthStretch_{s}", "RL"),
    ("AU22", ["orbicularis_oris_funnel"], "mouthFunnel", "M"),
    ("AU24", ["orbicularis_oris_press"], "mouthPress_{s}", "RL"),
    ("AU26", ["jaw_drop"], "jawOpen", "M"),
    ("AU27", ["jaw_stretch"], "jawOpen", "M"),
    ("AU45", ["orbicularis_oculi_palpebral_upper_{s}"], "eyeBlink_{s}", "RL"),
]
REQUIRED = {"AU1", "AU2", "AU4", "AU12", "AU15", "AU26"}   # the issue's >= 0.7 rows


def expand(pairs=ICT_PAIRS):
    for au, muscles, shape, sides in pairs:
        for s in (sides if sides == "RL" else [""]):
            yield (au + s, [m.format(s=s) for m in muscles], shape.format(s=s))


def similarity(fields: list[np.ndarray], target: np.ndarray, move_fraction: float = MOVE_FRACTION,
               ) -> tuple[float, list[float], int]:
    """(cosine, fitted k per field, number of positions compared)."""
    mag = np.linalg.norm(target, axis=1)
    moved = mag >= move_fraction * mag.max()
    b = target[moved].ravel()
    A = np.stack([f[moved].ravel() for f in fields], axis=1)
    k, _ = nnls(A, b)
    fit = A @ k
    denom = np.linalg.norm(fit) * np.linalg.norm(b)
    return (float(fit @ b / denom) if denom > 0 else 0.0), k.tolist(), int(moved.sum())


def mirror_error(rig: dict) -> dict[str, float]:
    """For each R muscle: the largest distance between its placed points and its L twin's
    mirrored through the frame's midplane (x -> -x), in IOD."""
    from .frame import FaceFrame
    fr = FaceFrame.from_json(rig["frame"])
    by = {m["name"]: m for m in rig["muscles"]}
    out = {}
    for m in rig["muscles"]:
        if m["side"] != "R":
            continue
        l = by.get(m["name"][:-2] + "_L")
        a, b = _points(m["geometry"]), _points(l["geometry"])
        qa, qb = fr.to_frame(a), fr.to_frame(b)
        qb[:, 0] *= -1
        out[m["name"]] = float(np.abs(qa - qb).max()) if len(a) else 0.0
    return out


def _points(g):
    pts = []
    for k, v in g.items():
        if isinstance(v, list) and len(v) == 3 and all(isinstance(x, float) for x in v) and k not in ("direction", "gain"):
            pts.append(v)
        elif isinstance(v, list) and v and isinstance(v[0], list) and len(v[0]) == 3:
            pts.extend(v)
    return np.asarray(pts, dtype=np.float64).reshape(-1, 3)


def field_mirror_error(skin, rig: dict, fields: dict) -> dict[str, float]:
    """For each R muscle: RMS over its zone of |d_R(p) - M·d_L(M·p)| / max|d_R|, where M mirrors
    x in the face frame and M·p is snapped to the nearest skin position (a symmetric mesh
    like ICT-FaceKit has an exact mirror vertex for each)."""
    from scipy.spatial import cKDTree
    from .frame import FaceFrame
    fr = FaceFrame.from_json(rig["frame"])
    q = fr.to_frame(skin.P)
    qm = q * np.array([-1.0, 1.0, 1.0])
    _, j = cKDTree(q).query(qm)
    out = {}
    for m in rig["muscles"]:
        if m["side"] != "R":
            continue
        dr, dl = fields[m["name"]], fields[m["name"][:-2] + "_L"]
        fl = (dl[j] @ fr.axes.T) * np.array([-1.0, 1.0, 1.0]) @ fr.axes    # L field, mirrored
        zone = np.linalg.norm(dr, axis=1) > 0
        peak = np.linalg.norm(dr, axis=1).max()
        out[m["name"]] = float(np.sqrt((np.linalg.norm(dr[zone] - fl[zone], axis=1) ** 2).mean()) / peak)
    return out


MOVED_FRACTION = 0.10   # issue 10: compare where the shape really moves (> 10% of its largest displacement)


def render_similarity(rows, fields: dict, truth: dict, move_fraction: float = MOVED_FRACTION) -> list[dict]:
    """Per (AU, muscles, shape) row: cosine over the render vertices (every part) that the
    shape moves more than move_fraction of its largest displacement. fields: muscle name ->
    (N, 3) per render vertex; truth: shape -> (N, 3)."""
    out = []
    for au, muscles, shape in rows:
        if shape not in truth:
            continue
        cos, k, n = similarity([fields[m] for m in muscles], truth[shape], move_fraction)
        out.append({"au": au, "muscles": muscles, "shape": shape, "cosine": round(cos, 3), "positions": n})
    return out


def lid_gap(upper: np.ndarray, lower: np.ndarray, d: np.ndarray, positions: np.ndarray) -> float:
    """The largest distance (model units) from the upper lid margin (a polyline, corner to
    corner), displaced at full weight, to the lower margin displaced likewise: 0 = a closed
    blink. Margin points are snapped to the nearest of `positions` (render vertices), whose
    displacement is d (N, 3)."""
    from scipy.spatial import cKDTree
    from .lid import _polyline_distance
    tree = cKDTree(positions)
    ui, li = tree.query(upper[1:-1])[1], tree.query(lower)[1]
    return float(_polyline_distance(positions[ui] + d[ui], positions[li] + d[li]).max())
