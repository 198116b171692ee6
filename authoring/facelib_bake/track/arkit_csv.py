"""ARKit blend-shape CSV, as iPhone face-capture apps record it (Live Link Face layout).

Header: `Timecode,BlendShapeCount,EyeBlinkLeft,…,TongueOut[,HeadYaw,HeadPitch,HeadRoll,
LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll]`, one row per
captured frame (60 Hz). Shape names match ARKit's case-insensitively (`EyeBlinkLeft` =
`eyeBlinkLeft`). Timecode is `HH:MM:SS:FF.fff` (frame and sub-frame at `fps`), or
`HH:MM:SS.fff`, or plain seconds; times start at the first row. Head and eye rotations are
read as radians (the apps' convention; `head_units` says otherwise) and become degrees in
the track's head channel; the two eyes' yaw/pitch are averaged into its gaze channel.
"""
from __future__ import annotations

import math

from .arkit import ARKIT_SHAPES, BY_LOWER
from .model import TrackFormatError, channel, finite, new_track

HEAD = ("HeadYaw", "HeadPitch", "HeadRoll")
EYES = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
IGNORED = ("BlendShapeCount",)
UNIT_TO_DEG = {"radians": 180.0 / math.pi, "degrees": 1.0}


def _time(path, line, text, fps):
    parts = text.strip().split(":")
    if len(parts) == 1:
        return finite(path, line, parts[0], "Timecode")
    if len(parts) not in (3, 4):
        raise TrackFormatError(path, line, f"Timecode '{text}' is not HH:MM:SS:FF.fff, HH:MM:SS.fff or seconds")
    h, m = finite(path, line, parts[0], "Timecode hours"), finite(path, line, parts[1], "Timecode minutes")
    s = finite(path, line, parts[2], "Timecode seconds")
    frames = finite(path, line, parts[3], "Timecode frame") / fps if len(parts) == 4 else 0.0
    return h * 3600 + m * 60 + s + frames


def load(path, text: str, fps: float = 60.0, head_units: str = "radians") -> dict:
    lines = text.splitlines()
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
    if not rows:
        raise TrackFormatError(path, None, "empty file: expected a header row (Timecode,BlendShapeCount,EyeBlinkLeft,…)")
    hline, header = rows[0]
    cols = [c.strip() for c in header.split(",")]
    if not cols or cols[0].lower() not in ("timecode", "time"):
        raise TrackFormatError(path, hline, f"the first column must be Timecode (found '{cols[0] if cols else ''}')")
    kinds = []
    for c in cols[1:]:
        if c in IGNORED:
            kinds.append(("skip", c))
        elif c.lower() in BY_LOWER:
            kinds.append(("shape", BY_LOWER[c.lower()]))
        elif c in HEAD or c in EYES:
            kinds.append(("rot", c))
        else:
            raise TrackFormatError(path, hline, f"unknown column '{c}': not one of ARKit's 52 blend shapes "
                                                f"(e.g. EyeBlinkLeft, JawOpen), {', '.join(HEAD + EYES)} or BlendShapeCount")
    shapes = [n for k, n in kinds if k == "shape"]
    if len(set(shapes)) != len(shapes):
        raise TrackFormatError(path, hline, "a blend shape column appears twice")
    if not shapes:
        raise TrackFormatError(path, hline, "no blend shape columns (EyeBlinkLeft, JawOpen, …)")
    has_head = all(h in cols for h in HEAD)
    has_eyes = all(e in cols for e in EYES)
    if any(h in cols for h in HEAD) and not has_head:
        raise TrackFormatError(path, hline, f"head rotation needs all of {', '.join(HEAD)}")
    if any(e in cols for e in EYES) and not has_eyes:
        raise TrackFormatError(path, hline, f"eye rotation needs all of {', '.join(EYES)}")
    if len(rows) < 2:
        raise TrackFormatError(path, hline, "no data rows after the header")
    deg = UNIT_TO_DEG[head_units]
    caps, head, gaze = [], [], []
    t0, prev = None, -math.inf
    for line, ln in rows[1:]:
        vals = ln.split(",")
        if len(vals) != len(cols):
            raise TrackFormatError(path, line, f"{len(vals)} values, the header has {len(cols)} columns")
        t = _time(path, line, vals[0], fps)
        if t0 is None:
            t0 = t
        t -= t0
        if not t > prev:
            raise TrackFormatError(path, line, f"time {vals[0].strip()} does not come after the previous row's "
                                               "(times must increase)")
        prev = t
        w, rot = {}, {}
        for (kind, name), v in zip(kinds, vals[1:]):
            if kind == "skip":
                continue
            x = finite(path, line, v, name)
            if kind == "shape":
                if not -4 <= x <= 4:
                    raise TrackFormatError(path, line, f"{name}: {x} outside -4..4")
                w[name] = round(x, 6)
            else:
                rot[name] = x * deg
        tk = round(t, 6)
        caps.append({"t": tk, "weights": w})
        for name, a in rot.items():
            if not -90 <= a <= 90:
                raise TrackFormatError(path, line, f"{name}: {a:.1f} degrees outside -90..90 "
                                                   f"(is the file in {head_units}?)")
        if has_head:
            head.append({"t": tk, "pose": [round(rot[h], 4) for h in HEAD]})
        if has_eyes:
            gaze.append({"t": tk, "gaze": [round(0.5 * (rot["LeftEyeYaw"] + rot["RightEyeYaw"]), 4),
                                           round(0.5 * (rot["LeftEyePitch"] + rot["RightEyePitch"]), 4)]})
    chans = [channel("capture", "other", caps, "linear")]
    if head:
        chans.append(channel("head", "head", head, "linear"))
    if gaze:
        chans.append(channel("gaze", "gaze", gaze, "linear"))
    return new_track(prev + 1.0 / fps, chans, {"format": "arkit-csv", "file": str(path), "fps": fps})


def _timecode(t: float, fps: float) -> str:
    h, rem = divmod(t, 3600.0)
    m, rem = divmod(rem, 60.0)
    s = math.floor(rem + 1e-9)
    return f"{int(h):02d}:{int(m):02d}:{s:02d}:{(rem - s) * fps:06.3f}"


def export(doc: dict, fps: float = 60.0, head_units: str = "radians") -> str:
    """The track's capture/head/gaze channels back as CSV (one row per capture key)."""
    by = {c["name"]: c for c in doc["channels"]}
    cap = by.get("capture") or next(c for c in doc["channels"] if any("weights" in k for k in c["keys"]))
    names = [n for n in ARKIT_SHAPES if any(n in k.get("weights", {}) for k in cap["keys"])]
    head, gaze = by.get("head"), by.get("gaze")
    cols = ["Timecode", "BlendShapeCount"] + [n[0].upper() + n[1:] for n in names]
    cols += list(HEAD) if head else []
    cols += list(EYES) if gaze else []
    inv = 1.0 / UNIT_TO_DEG[head_units]
    out = [",".join(cols)]
    for i, k in enumerate(cap["keys"]):
        row = [_timecode(k["t"], fps), str(len(names))] + [f"{k['weights'].get(n, 0.0):.6g}" for n in names]
        if head:
            row += [f"{a * inv:.6g}" for a in head["keys"][i]["pose"]]
        if gaze:
            gy, gp = (a * inv for a in gaze["keys"][i]["gaze"])
            row += [f"{gy:.6g}", f"{gp:.6g}", "0", f"{gy:.6g}", f"{gp:.6g}", "0"]
        out.append(",".join(row))
    return "\n".join(out) + "\n"
