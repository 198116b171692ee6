"""Weight-name resolution: which map a name in a track, a viseme or `--weights` drives.

One rule, shared with the C runtime (fl_package_find_map in runtime/src/fl_package.c; both
are tested on the same mixed package, tests/authoring/test_names.py):

  1. a map whose name is exactly NAME;
  2. a blend shape (any map that is not a muscle) whose name matches NAME canonically;
  3. any map whose name matches canonically;
  4. a blend shape whose `arkit` field lists NAME (canonically), then
  5. a muscle whose `arkit` field lists NAME ('+'-separated) — first in manifest order.

Canonically: case-insensitive, and a side suffix `_L` / `Left` (`_R` / `Right`) is the same
side, so `eyeBlinkLeft`, `EyeBlinkLeft` and `eyeBlink_L` are one name. A name no map
resolves may still be an expression of expressions.json (callers try that next).
"""
from __future__ import annotations


def canonical(name: str) -> str:
    """Lower case, with a trailing side marker as '<l' / '<r' (as canon_name in C)."""
    low = name.lower()
    side = ""
    if low.endswith(("_l", "_r")):
        side, low = "<" + low[-1], low[:-2]
    elif low.endswith("left"):
        side, low = "<l", low[:-4]
    elif low.endswith("right"):
        side, low = "<r", low[:-5]
    return low + side


def resolve_map(maps: list[dict], name: str) -> int:
    """Index into `maps` (manifest map entries: name, source, arkit) for NAME, or -1."""
    want = canonical(name)
    for i, m in enumerate(maps):
        if m["name"] == name:
            return i
    for muscles_too in (False, True):
        for i, m in enumerate(maps):
            if (muscles_too or m.get("source") != "muscle") and canonical(m["name"]) == want:
                return i
    for muscles_too in (False, True):
        for i, m in enumerate(maps):
            if (m.get("source") == "muscle") != muscles_too:
                continue
            if any(canonical(a) == want for a in (m.get("arkit") or "").split("+") if a):
                return i
    return -1
