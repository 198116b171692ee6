"""A track document: build, check (schema + increasing key times), write atomically."""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ..errors import FaceLibError
from ..package.schema import schema_errors


class TrackFormatError(FaceLibError):
    """A malformed input file; the message starts with FILE:LINE (exit 2)."""

    def __init__(self, path, line: int | None, message: str, code: str = "track.malformed"):
        where = f"{path}:{line}" if line else f"{path}"
        super().__init__(f"{where}: {message}", code)
        self.line = line


def new_track(duration: float, channels: list[dict], source: dict | None = None, audio: str | None = None) -> dict:
    doc = {"format": "facelib-track", "version": 1, "duration": round(float(duration), 6), "channels": channels}
    if audio:
        doc["audio"] = str(audio)
    if source:
        doc["source"] = source
    return doc


def channel(name: str, kind: str, keys: list[dict], interpolation: str = "hermite") -> dict:
    return {"name": name, "kind": kind, "interpolation": interpolation, "keys": keys}


def _non_finite(node, ptr=""):
    """The pointer of the first NaN/Infinity (Python's json reads them; JSON and cJSON do not)."""
    if isinstance(node, float) and not math.isfinite(node):
        return ptr or "/"
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        bad = _non_finite(v, f"{ptr}/{k}")
        if bad:
            return bad
    return None


def check_track(doc, where: str = "track") -> None:
    """FaceLibError naming the JSON pointer of the first problem."""
    bad = _non_finite(doc)
    if bad:
        raise FaceLibError(f"{where}: {bad}: NaN or Infinity is not a JSON number", "track.schema")
    errs = schema_errors(doc, "track")
    if errs:
        raise FaceLibError(f"{where}: {errs[0]}", "track.schema")
    for ci, ch in enumerate(doc["channels"]):
        prev = -math.inf
        for ki, k in enumerate(ch["keys"]):
            if not k["t"] > prev:
                raise FaceLibError(f"{where}: /channels/{ci}/keys/{ki}/t: key times must increase within a channel "
                                   f"({k['t']} after {prev})", "track.schema")
            prev = k["t"]


def write_track(doc: dict, out) -> Path:
    """Check, then write beside the destination and rename: never a half-written file."""
    check_track(doc, str(out))
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        os.replace(tmp, out)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise FaceLibError(f"{out}: cannot write ({e.strerror or e})", "output.unwritable") from e
    return out


def read_track(path) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FaceLibError(f"{path}: cannot read the track ({e})", "input.unreadable") from e
    check_track(doc, str(path))
    return doc


def finite(path, line: int, text: str, what: str) -> float:
    """A number from a text field, or TrackFormatError (NaN and infinities too)."""
    try:
        v = float(text)
    except ValueError:
        raise TrackFormatError(path, line, f"{what}: '{text}' is not a number") from None
    if not math.isfinite(v):
        raise TrackFormatError(path, line, f"{what}: {text} is not a finite number")
    return v
