"""A 15-viseme weight stream in the OpenXR / Oculus order (as Oculus LipSync and
XR_FB_face_tracking style tools emit it), as CSV: `time,sil,PP,FF,TH,DD,kk,CH,SS,nn,RR,aa,E,
ih,oh,ou` with a header (or 16 numbers per row without one); time in seconds, weights 0..1.
Each viseme becomes its expression `viseme_XX` in the track (linear between rows)."""
from __future__ import annotations

import math

from ..speech.visemes import VISEMES
from .model import TrackFormatError, channel, finite, new_track

HEADER = ("time",) + VISEMES


def load(path, text: str) -> dict:
    rows = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not rows:
        raise TrackFormatError(path, None, f"empty file: expected a header {','.join(HEADER)} and rows")
    first_line, first = rows[0]
    cells = [c.strip() for c in first.split(",")]
    try:
        float(cells[0])
        header = False
    except ValueError:
        header = True
    if header:
        unknown = [c for c in cells[1:] if c not in VISEMES]
        if cells[0].lower() != "time":
            raise TrackFormatError(path, first_line, f"the first column must be time (found '{cells[0]}')")
        if unknown:
            raise TrackFormatError(path, first_line, f"unknown viseme column(s) {', '.join(unknown)} "
                                                     f"(the 15 are {' '.join(VISEMES)})")
        if tuple(cells) != HEADER:
            raise TrackFormatError(path, first_line, f"columns must be {','.join(HEADER)} in that order")
        rows = rows[1:]
        if not rows:
            raise TrackFormatError(path, first_line, "no data rows after the header")
    keys, prev = [], -math.inf
    for line, ln in rows:
        vals = ln.split(",")
        if len(vals) != len(HEADER):
            raise TrackFormatError(path, line, f"{len(vals)} values, expected {len(HEADER)} (time and 15 visemes)")
        t = finite(path, line, vals[0], "time")
        if t < 0 or not t > prev:
            raise TrackFormatError(path, line, f"time {vals[0].strip()} does not come after the previous row's")
        prev = t
        w = {}
        for v, x in zip(VISEMES, vals[1:]):
            val = finite(path, line, x, v)
            if not -4 <= val <= 4:
                raise TrackFormatError(path, line, f"{v}: {val} outside -4..4")
            w[f"viseme_{v}"] = round(val, 6)
        keys.append({"t": round(t, 6), "weights": w})
    step = keys[1]["t"] - keys[0]["t"] if len(keys) > 1 else 0.0
    return new_track(prev + step, [channel("visemes", "speech", keys, "linear")], {"format": "visemes", "file": str(path)})


def export(doc: dict) -> str:
    ch = next(c for c in doc["channels"] if c["kind"] == "speech")
    out = [",".join(HEADER)]
    for k in ch["keys"]:
        out.append(",".join([f"{k['t']:.6g}"] + [f"{k['weights'].get(f'viseme_{v}', 0.0):.6g}" for v in VISEMES]))
    return "\n".join(out) + "\n"
