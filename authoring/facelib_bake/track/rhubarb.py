"""Rhubarb Lip Sync output: TSV (`TIME<TAB>SHAPE` per line, the last line the end, usually
X) and JSON (`{"metadata": {"duration": …}, "mouthCues": [{"start", "end", "value"}]}`).
Mouth shapes A–F (basic) and G, H, X (extended) become the viseme expressions of
speech/visemes.py (A→PP, B→kk, C→E, D→aa, E→oh, F→ou, G→FF, H→nn, X→sil). A shape is held
over its cue and blends into the next over the last BLEND seconds (two keys per cue)."""
from __future__ import annotations

import json
import math

from ..speech.visemes import RHUBARB_VISEME, VISEME_RHUBARB
from .model import TrackFormatError, channel, finite, new_track

BLEND = 0.04


def _track(path, cues: list[tuple[float, str]], end: float, fmt: str) -> dict:
    keys = []
    for i, (t, shape) in enumerate(cues):
        nxt = cues[i + 1][0] if i + 1 < len(cues) else end
        e = [{"name": f"viseme_{RHUBARB_VISEME[shape]}", "amount": 1.0}]
        keys.append({"t": round(t, 6), "expressions": e})
        hold = nxt - min(BLEND, (nxt - t) / 3)
        if hold > t and i + 1 < len(cues):
            keys.append({"t": round(hold, 6), "expressions": e})
    return new_track(end, [channel("speech", "speech", keys, "hermite")], {"format": fmt, "file": str(path)})


def _shape(path, line, s):
    s = s.strip()
    if s not in RHUBARB_VISEME:
        raise TrackFormatError(path, line, f"unknown mouth shape '{s}' (Rhubarb's are A B C D E F G H X)")
    return s


def load_tsv(path, text: str) -> dict:
    rows = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not rows:
        raise TrackFormatError(path, None, "empty file: expected lines 'TIME<TAB>SHAPE'")
    cues, prev = [], -math.inf
    for line, ln in rows:
        parts = ln.split("\t")
        if len(parts) != 2:
            raise TrackFormatError(path, line, f"expected 'TIME<TAB>SHAPE', found {len(parts)} field(s)")
        t = finite(path, line, parts[0], "time")
        if t < 0 or not t > prev:
            raise TrackFormatError(path, line, f"time {parts[0]} does not come after the previous line's")
        prev = t
        cues.append((t, _shape(path, line, parts[1])))
    end = cues[-1][0]
    if len(cues) > 1:
        cues = cues[:-1]   # the last line marks the end
    return _track(path, cues, end, "rhubarb-tsv")


def _line_of(text: str, needle_index: int) -> int:
    return text.count("\n", 0, needle_index) + 1


def load_json(path, text: str) -> dict:
    if not text.strip():
        raise TrackFormatError(path, None, "empty file: expected Rhubarb JSON with mouthCues")
    try:
        doc = json.loads(text, parse_constant=lambda c: math.nan)
    except json.JSONDecodeError as e:
        raise TrackFormatError(path, e.lineno, f"not JSON ({e.msg})") from None
    cues_j = doc.get("mouthCues") if isinstance(doc, dict) else None
    if not isinstance(cues_j, list) or not cues_j:
        raise TrackFormatError(path, 1, "no mouthCues list (Rhubarb JSON has {\"mouthCues\": [{start, end, value}]})")
    # line numbers: the n-th '"start"' in the text is the n-th cue
    starts, at = [], 0
    for _ in cues_j:
        at = text.find('"start"', at + 1)
        starts.append(_line_of(text, at) if at >= 0 else None)
    cues, prev, end = [], -math.inf, 0.0
    for i, c in enumerate(cues_j):
        line = starts[i]
        if not isinstance(c, dict) or not {"start", "end", "value"} <= set(c):
            raise TrackFormatError(path, line, f"mouthCues[{i}] needs start, end and value")
        s = finite(path, line, str(c["start"]), "start")
        e = finite(path, line, str(c["end"]), "end")
        if s < 0 or not s > prev or e < s:
            raise TrackFormatError(path, line, f"mouthCues[{i}]: start {s} / end {e} go backwards")
        prev, end = s, e
        cues.append((s, _shape(path, line, str(c["value"]))))
    meta = doc.get("metadata") if isinstance(doc.get("metadata"), dict) else {}
    dur = meta.get("duration", end)
    if not isinstance(dur, (int, float)) or not math.isfinite(dur) or dur < end:
        dur = end
    return _track(path, cues, float(dur), "rhubarb-json")


def _cues(doc: dict) -> list[tuple[float, str]]:
    ch = next(c for c in doc["channels"] if c["kind"] == "speech")
    out = []
    for k in ch["keys"]:
        shape = VISEME_RHUBARB[k["expressions"][0]["name"].removeprefix("viseme_")]
        if not out or out[-1][1] != shape:
            out.append((k["t"], shape))
    return out


def export_tsv(doc: dict) -> str:
    cues = _cues(doc)
    lines = [f"{t:.2f}\t{s}" for t, s in cues] + [f"{doc['duration']:.2f}\tX"]
    return "\n".join(lines) + "\n"


def export_json(doc: dict) -> str:
    cues = _cues(doc)
    ends = [t for t, _ in cues[1:]] + [doc["duration"]]
    out = {"metadata": {"duration": round(doc["duration"], 2)},
           "mouthCues": [{"start": round(t, 2), "end": round(e, 2), "value": s} for (t, s), e in zip(cues, ends)]}
    return json.dumps(out, indent=2) + "\n"
