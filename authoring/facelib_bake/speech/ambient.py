"""What a talking face does besides speaking: an ambient expression, brow raises on stressed
syllables, blinks and small head motion. Everything random comes from one seeded generator,
so the same text, voice and seed give the same track."""
from __future__ import annotations

import numpy as np

from ..track.model import channel


def ambient_channel(duration: float, names: dict[str, str], rng: np.random.Generator, level: float = 0.12) -> dict:
    """A faint smile and attentive brows that drift slowly (keys every ~1.5 s)."""
    keys, t = [], 0.0
    while True:
        w = {}
        if "smileL" in names:
            s = level * (1.0 + 0.35 * rng.uniform(-1, 1))
            w[names["smileL"]] = round(s, 4)
            if "smileR" in names:
                w[names["smileR"]] = round(s * (1.0 + 0.1 * rng.uniform(-1, 1)), 4)
        if "browInner" in names:
            w[names["browInner"]] = round(0.06 * (1.0 + 0.5 * rng.uniform(-1, 1)), 4)
        keys.append({"t": round(t, 4), "weights": w})
        if t >= duration:
            break
        t = min(duration, t + rng.uniform(1.2, 1.8))
    return channel("ambient", "emotion", keys, "hermite")


def brow_channel(segs, duration: float, names: dict[str, str], gap: float = 0.6, amount: float = 0.45) -> dict:
    """Raise the brows on primary-stressed vowels (the longer half), at most one per `gap` s."""
    stressed = [s for s in segs if s.stress == 2]
    if stressed:
        med = float(np.median([s.end - s.start for s in stressed]))
        stressed = [s for s in stressed if s.end - s.start >= med]
    keys, last = [{"t": 0.0, "weights": {}}], -1e9
    brow = [n for k, n in names.items() if k in ("browInner", "browOuterL", "browOuterR")]
    for s in stressed:
        c = s.center
        if c - last < gap or c - 0.12 <= keys[-1]["t"] or c + 0.28 > duration:
            continue
        up = {n: round(amount * (1.0 if "Inner" in k else 0.7), 4) for k, n in names.items() if n in brow}
        keys += [{"t": round(c - 0.12, 4), "weights": {}}, {"t": round(c, 4), "weights": up},
                 {"t": round(c + 0.28, 4), "weights": {}}]
        last = c
    if duration > keys[-1]["t"]:
        keys.append({"t": round(duration, 4), "weights": {}})
    return channel("brows", "emotion", keys, "hermite")


def blink_channel(duration: float, names: dict[str, str], rng: np.random.Generator) -> dict:
    """Blinks every 2-6 s (first within the first 1.2 s): close in 70 ms, open in 150 ms."""
    lids = [names[k] for k in ("blinkL", "blinkR") if k in names]
    keys, t = [{"t": 0.0, "weights": {}}], rng.uniform(0.3, 1.2)
    while t + 0.25 < duration:
        shut = {n: 1.0 for n in lids}
        keys += [{"t": round(t, 4), "weights": {}}, {"t": round(t + 0.07, 4), "weights": shut},
                 {"t": round(t + 0.1, 4), "weights": shut}, {"t": round(t + 0.25, 4), "weights": {}}]
        t += min(6.0, 2.0 + rng.exponential(1.5))
    if duration > keys[-1]["t"]:
        keys.append({"t": round(duration, 4), "weights": {}})
    return channel("blinks", "blinks", keys, "linear")


def head_channel(segs, duration: float, rng: np.random.Generator, amplitude: float = 1.0) -> dict:
    """Small head motion: a smoothed random walk (yaw ±3°, pitch ±2°, roll ±1°) every 0.4 s,
    with a slight nod at each primary-stressed vowel."""
    n = max(2, int(np.ceil(duration / 0.4)) + 1)
    times = np.linspace(0.0, duration, n)
    walk = np.cumsum(rng.normal(0.0, 1.0, (n, 3)), axis=0)
    walk -= np.linspace(0, 1, n)[:, None] * walk[-1]          # drift back to the start
    walk /= max(1.0, np.abs(walk).max(axis=0).max())
    pose = walk * np.array([3.0, 2.0, 1.0]) * amplitude
    for s in segs:
        if s.stress == 2:
            pose[np.argmin(np.abs(times - s.center)), 1] += 1.2 * amplitude
    pose = np.clip(pose, -20, 20)
    keys = [{"t": round(float(t), 4), "pose": [round(float(x), 3) for x in p]} for t, p in zip(times, pose)]
    return channel("head", "head", keys, "catmull-rom")
