"""The 15 visemes (OpenXR / Oculus order), the phonemes each stands for, and the viseme
library a package speaks with.

The library (templates/visemes.json, or `--visemes FILE.json` in the same format) gives each
viseme in ARKit terms, split into the jaw's part and the lips' part (JALI). `library_for`
turns it into map weights of one package with the shared name rule (names.py; a sideless
term that lands on one side's muscle also drives its mirror); a name no map resolves falls
back to its FACS action units (every map listing the unit, on the same side).
The bake writes the result into expressions.json as `viseme_XX` (whole), `viseme_XX.jaw` and
`viseme_XX.lips`, so any package with ARKit shapes or FACS muscles can speak.
"""
from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from ..errors import FaceLibError
from ..names import canonical, resolve_map

VISEMES = ("sil", "PP", "FF", "TH", "DD", "kk", "CH", "SS", "nn", "RR", "aa", "E", "ih", "oh", "ou")

# espeak-ng's English phoneme mnemonics -> viseme (diphthongs by their first, longer part).
PHONEME_VISEME = {
    "_": "sil", "_:": "sil", "_!": "sil", ";": "sil", "||": "sil", "|": "sil",
    "p": "PP", "b": "PP", "m": "PP",
    "f": "FF", "v": "FF",
    "T": "TH", "D": "TH",
    "t": "DD", "d": "DD", "t#": "DD", "d#": "DD", "*": "DD", "?": "DD",
    "k": "kk", "g": "kk", "N": "kk", "h": "kk", "x": "kk", "j": "ih",
    "tS": "CH", "dZ": "CH", "S": "CH", "Z": "CH",
    "s": "SS", "z": "SS",
    "n": "nn", "l": "nn", "n-": "nn", "l/": "nn", "L": "nn",
    "r": "RR", "r-": "RR", "3:": "RR", "3": "RR", "@r": "RR", "w": "ou", "W": "ou",
    "a": "aa", "A:": "aa", "A": "aa", "aI": "aa", "aU": "aa", "a#": "aa", "V": "aa", "A@": "aa", "aI@": "aa", "aU@": "aa",
    "E": "E", "e": "E", "eI": "E", "e@": "E", "@": "E", "@2": "E", "@5": "E", "&": "E",
    "i:": "ih", "I": "ih", "i": "ih", "I2": "ih", "I#": "ih", "i@": "ih", "i@3": "ih",
    "O:": "oh", "O": "oh", "oU": "oh", "OI": "oh", "0": "aa", "O@": "oh", "o@": "oh", "o": "oh",
    "u:": "ou", "U": "ou", "u": "ou", "U@": "ou", "u:@": "ou",
}

# Rhubarb Lip Sync's mouth shapes (A-F basic, G H X extended) -> viseme.
RHUBARB_VISEME = {"A": "PP", "B": "kk", "C": "E", "D": "aa", "E": "oh", "F": "ou", "G": "FF", "H": "nn", "X": "sil"}
VISEME_RHUBARB = {v: k for k, v in RHUBARB_VISEME.items()}


def phoneme_viseme(symbol: str) -> str:
    """The viseme of an espeak mnemonic; unknown symbols by their first letter, else 'sil'."""
    if symbol in PHONEME_VISEME:
        return PHONEME_VISEME[symbol]
    for n in (2, 1):
        if symbol[:n] in PHONEME_VISEME:
            return PHONEME_VISEME[symbol[:n]]
    return "sil"


def load_library(path=None) -> dict:
    """The viseme library (default: templates/visemes.json), checked."""
    try:
        if path is None:
            doc = json.loads((resources.files("facelib_bake") / "templates" / "visemes.json").read_text())
        else:
            doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise FaceLibError(f"{path or 'templates/visemes.json'}: cannot read the viseme library ({e})",
                           "visemes.unreadable") from e
    where = path or "templates/visemes.json"
    vis = doc.get("visemes") if isinstance(doc, dict) else None
    if not isinstance(vis, dict):
        raise FaceLibError(f"{where}: a viseme library is {{\"visemes\": {{NAME: {{\"jaw\": {{}}, \"lips\": {{}}}}}}}}",
                           "visemes.schema")
    missing = [v for v in VISEMES if v not in vis]
    unknown = [v for v in vis if v not in VISEMES]
    if missing or unknown:
        raise FaceLibError(f"{where}: visemes missing {missing}, unknown {unknown}; the 15 are {list(VISEMES)}",
                           "visemes.schema")
    for v, parts in vis.items():
        for part in ("jaw", "lips"):
            terms = parts.get(part) if isinstance(parts, dict) else None
            if not isinstance(terms, dict) or not all(isinstance(w, (int, float)) and -4 <= w <= 4
                                                      for w in terms.values()):
                raise FaceLibError(f"{where}: visemes/{v}/{part} must be {{name: weight in -4..4}}", "visemes.schema")
    return doc


def _side(name: str) -> str:
    c = canonical(name)
    return c[-2:] if c[-2:] in ("<l", "<r") else ""


def _mirror(maps: list[dict], m: dict, name: str) -> list[dict]:
    """A sideless ARKit term (mouthPucker) that resolved to one side's muscle (mentalis_R)
    also drives its mirror (mentalis_L) when that lists the same term: visemes stay symmetric."""
    if m.get("source") != "muscle" or _side(name) or not _side(m["name"]):
        return []
    base, side = m["name"][:-2], m["name"][-1]
    other = base + ("_L" if side in "Rr" else "_R")
    want = canonical(name)
    return [o for o in maps if o["name"] == other
            and any(canonical(a) == want for a in (o.get("arkit") or "").split("+") if a)]


def resolve_terms(terms: dict, maps: list[dict], facs_of: dict) -> tuple[dict, list[str]]:
    """{map name: weight} for ARKit/map-name terms; FACS fallback; names nothing resolves."""
    out: dict[str, float] = {}
    lost = []
    for name, w in terms.items():
        i = resolve_map(maps, name)
        if i >= 0:
            for m in [maps[i]] + _mirror(maps, maps[i], name):
                out[m["name"]] = out.get(m["name"], 0.0) + w
            continue
        side = _side(name)
        hits = [m for au in facs_of.get(name, []) for m in maps if au in (m.get("facs") or [])]
        hits = [m for m in hits if _side(m["name"]) in (side, "")] if side else hits
        if not hits:
            lost.append(name)
        for m in {m["name"]: m for m in hits}.values():
            share = 0.5 if side and not _side(m["name"]) else 1.0   # a sideless map gets half from each side
            out[m["name"]] = out.get(m["name"], 0.0) + w * share
    return {k: round(max(-4.0, min(4.0, v)), 6) for k, v in out.items() if v != 0.0}, lost


def library_for(maps: list[dict], library: dict | None = None) -> tuple[list[dict], list[str]]:
    """expressions.json entries (kind viseme) of the library on these maps, and lost names."""
    lib = library or load_library()
    facs_of = lib.get("facs_of_arkit", {})
    exprs, lost = [], set()
    for v in VISEMES:
        parts = {}
        for part in ("jaw", "lips"):
            parts[part], miss = resolve_terms(lib["visemes"][v][part], maps, facs_of)
            lost.update(miss)
        whole = dict(parts["jaw"])
        for k, w in parts["lips"].items():
            whole[k] = round(whole.get(k, 0.0) + w, 6)
        exprs.append({"name": f"viseme_{v}", "kind": "viseme", "weights": whole})
        exprs.append({"name": f"viseme_{v}.jaw", "kind": "viseme", "weights": parts["jaw"]})
        exprs.append({"name": f"viseme_{v}.lips", "kind": "viseme", "weights": parts["lips"]})
    return exprs, sorted(lost)
