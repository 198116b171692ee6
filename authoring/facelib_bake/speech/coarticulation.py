"""Coarticulation: phonemes -> jaw and lip keys, with a dominance model (Cohen & Massaro 1993).

Each phoneme i (centre c_i, viseme v_i) has, per articulator a in {jaw, lips}, a dominance
    D_i(t) = alpha_i * exp(-theta_i * |t - c_i|)      (theta_ant before c_i, theta_car after)
and the articulator's value is the dominance-weighted mean of the visemes' targets
    x_a(t) = sum_i D_i(t) * T_{v_i,a} / sum_i D_i(t).
Overlapping, weighted visemes give anticipation (a /p/'s lips start to close during the
vowel before it; rounding spreads over the consonants around a rounded vowel) and carry-over.
Jaw and lips have their own dominance tables and targets (the viseme library's `jaw` and
`lips` parts, JALI's separable JA/LI), scaled by `jaw` and `lips` factors.
Constraints the blend alone cannot promise: bilabials (p b m) are fully closed over their
whole segment and lower lip meets teeth for f/v: their keys at start, centre and end are
the viseme's own target, exactly. Keys sit at every phoneme centre and boundary; the track
interpolates them with Hermite (zero tangents: no overshoot between equal keys).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .visemes import phoneme_viseme

# (alpha, theta_ant 1/s, theta_car 1/s) per viseme and articulator. Vowels lead the jaw;
# labials and rounding lead the lips; rounded vowels spread far (small theta). A bilabial's
# jaw dominance is moderate: its closure is the lips' work (and the hold below); a face whose
# PP raises the jaw past rest (speech/closure.py) would otherwise pull the vowels between two
# closures nearly shut ("Bob": 0.30 of the widest opening at alpha 12, 0.56 at 4).
_VOWELS = {"aa", "E", "ih", "oh", "ou"}
LIPS = {"sil": (0.6, 10, 10), "PP": (25.0, 30, 35), "FF": (12.0, 30, 35), "CH": (2.0, 18, 20), "RR": (1.2, 15, 18),
        "SS": (0.6, 20, 25), "oh": (1.5, 7, 9), "ou": (2.0, 6, 8)}
JAW = {"sil": (0.6, 10, 10), "PP": (4.0, 25, 30), "FF": (6.0, 25, 30)}
LIPS_DEFAULT_VOWEL, LIPS_DEFAULT_CONS = (1.0, 14, 16), (0.4, 20, 24)
JAW_DEFAULT_VOWEL, JAW_DEFAULT_CONS = (1.0, 12, 14), (0.35, 22, 26)
HARD = ("PP", "FF")   # visemes held exactly over their segment


@dataclass
class Segment:
    viseme: str
    start: float
    end: float
    stress: int = 0
    center: float = field(init=False)

    def __post_init__(self):
        self.center = 0.5 * (self.start + self.end)


def segments(phonemes) -> list[Segment]:
    """Phonemes (speech.phonemes.Phoneme) as viseme segments; zero-length ones dropped."""
    return [Segment(phoneme_viseme(p.symbol), p.start, p.start + p.duration, p.stress)
            for p in phonemes if p.duration > 1e-4]


def _table(seg: Segment, table: dict, vowel, cons):
    if seg.viseme in table:
        return table[seg.viseme]
    return vowel if seg.viseme in _VOWELS else cons


def _amount(seg: Segment) -> float:
    """Vowel emphasis: stressed vowels open more, unstressed ones less."""
    if seg.viseme not in _VOWELS:
        return 1.0
    return {2: 1.1, 1: 0.95}.get(seg.stress, 0.75)


def blend(segs: list[Segment], times: np.ndarray, articulator: str) -> np.ndarray:
    """(len(times), len(segs)) weights of each segment's viseme at each time (rows sum to the
    segments' amounts: the normalised dominance, times each vowel's emphasis)."""
    table, vowel, cons = (LIPS, LIPS_DEFAULT_VOWEL, LIPS_DEFAULT_CONS) if articulator == "lips" else \
        (JAW, JAW_DEFAULT_VOWEL, JAW_DEFAULT_CONS)
    params = np.array([_table(s, table, vowel, cons) for s in segs])        # (S, 3)
    centers = np.array([s.center for s in segs])
    dt = times[:, None] - centers[None, :]                                  # (T, S)
    theta = np.where(dt < 0, params[None, :, 1], params[None, :, 2])
    dom = params[None, :, 0] * np.exp(-theta * np.abs(dt))
    w = dom / np.maximum(dom.sum(axis=1, keepdims=True), 1e-12)
    return w * np.array([_amount(s) for s in segs])[None, :]


def key_times(segs: list[Segment], duration: float) -> np.ndarray:
    t = [0.0, duration] + [s.start for s in segs] + [s.end for s in segs] + [s.center for s in segs]
    t = np.unique(np.clip(np.round(np.array(t), 4), 0.0, duration))
    keep = [t[0]]
    for x in t[1:]:                      # keys at least 4 ms apart (espeak has 1 ms phonemes)
        if x - keep[-1] >= 0.004:
            keep.append(x)
    return np.array(keep)


def speech_channels(segs: list[Segment], duration: float, vectors: dict[str, dict[str, dict[str, float]]],
                    jaw: float = 1.0, lips: float = 1.0) -> list[dict]:
    """The `jaw` and `lips` channels. vectors[viseme][part] = {map name: weight}."""
    from ..track.model import channel

    times = key_times(segs, duration)
    out = []
    for part, scale in (("jaw", jaw), ("lips", lips)):
        w = blend(segs, times, part)                                       # (T, S)
        names = sorted({n for v in vectors.values() for n in v[part]})
        idx = {n: i for i, n in enumerate(names)}
        target = np.zeros((len(segs), len(names)))
        for j, s in enumerate(segs):
            for n, x in vectors[s.viseme][part].items():
                target[j, idx[n]] = x
        values = scale * (w @ target)                                     # (T, names)
        # Hard targets: bilabials closed and f/v lip-to-teeth over their whole segment.
        for j, s in enumerate(segs):
            if s.viseme in HARD:
                inside = (times >= s.start - 1e-6) & (times <= s.end + 1e-6)
                values[inside] = scale * target[j]
        keys = []
        for t, row in zip(times, values):
            keys.append({"t": round(float(t), 4),
                         "weights": {n: round(float(x), 4) for n, x in zip(names, row) if abs(x) >= 5e-5}})
        out.append(channel(part, "speech", keys, "hermite"))
    return out
