"""Loading a muscle template: schema check plus the rules a schema cannot say (unique names,
every L muscle the mirror of an R one, linear rf > rs, weights matching landmarks)."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..errors import FaceLibError
from ..package.schema import read_json, schema_errors

DEFAULT_TEMPLATE = resources.files("facelib_bake") / "templates" / "facs.json"

# The 68-landmark mirror map (docs/FACS-MUSCLES.md): subject right <-> left.
MIRROR = {}
for _a, _b in [(0, 16), (1, 15), (2, 14), (3, 13), (4, 12), (5, 11), (6, 10), (7, 9), (17, 26), (18, 25), (19, 24),
               (20, 23), (21, 22), (31, 35), (32, 34), (36, 45), (37, 44), (38, 43), (39, 42), (40, 47), (41, 46),
               (48, 54), (49, 53), (50, 52), (55, 59), (56, 58), (60, 64), (61, 63), (65, 67)]:
    MIRROR[_a], MIRROR[_b] = _b, _a


def mirror_ids(ids):
    return [MIRROR.get(i, i) for i in ids]


def points_of(geometry: dict):
    """(key path, point) for every template point in a muscle's geometry."""
    for k, v in geometry.items():
        if isinstance(v, dict) and "at" in v:
            yield k, v
        elif isinstance(v, dict):
            for k2, v2 in v.items():
                if isinstance(v2, dict) and "at" in v2:
                    yield f"{k}.{k2}", v2


def landmarks_used(muscle: dict) -> set[int]:
    g = muscle["geometry"]
    used = set()
    for _, p in points_of(g):
        used.update(p["at"])
    used.update(g.get("margin", []))
    for grp in g.get("lip_line", []):
        used.update(grp)
    return used


def load_template(path=None) -> dict:
    path = Path(path) if path else DEFAULT_TEMPLATE
    doc = read_json(path, "muscle template", "template.unreadable")
    errs = schema_errors(doc, "muscle-template")
    if errs:
        raise FaceLibError(f"{path}: fails schemas/muscle-template.schema.json: " + "; ".join(errs[:5])
                           + (f" (and {len(errs) - 5} more)" if len(errs) > 5 else ""), "template.schema")
    check_rules(doc, path)
    return doc


def check_rules(doc: dict, path) -> None:
    def bad(msg):
        raise FaceLibError(f"{path}: {msg}", "template.invalid")
    by_name = {}
    for m in doc["muscles"]:
        if m["name"] in by_name:
            bad(f"muscle name {m['name']!r} appears twice")
        by_name[m["name"]] = m
        g = m["geometry"]
        if m["type"] == "linear" and not g["rf"] > g["rs"]:
            bad(f"{m['name']}: rf must exceed rs")
        for key, p in points_of(g):
            if "weights" in p and len(p["weights"]) != len(p["at"]):
                bad(f"{m['name']}.{key}: {len(p['weights'])} weights for {len(p['at'])} landmarks")
            if p["surface"] == "bone" and "depth" not in p:
                bad(f"{m['name']}.{key}: a bone point needs a depth")
    for m in doc["muscles"]:
        if m["side"] != "L":
            continue
        r = by_name.get(m.get("mirror_of", ""))
        if r is None or r["side"] != "R":
            bad(f"{m['name']}: an L muscle names the R muscle it mirrors (mirror_of)")
        if (r["type"], r["facs"], r.get("strength")) != (m["type"], m["facs"], m.get("strength")):
            bad(f"{m['name']}: type, facs and strength must equal those of {r['name']}")
        if _mirrored(r["geometry"]) != m["geometry"]:
            bad(f"{m['name']}: geometry is not the mirror of {r['name']}'s (landmarks through the mirror map, same offsets)")


def _mirrored(g):
    out = {}
    for k, v in g.items():
        if isinstance(v, dict) and "at" in v:
            out[k] = dict(v, at=mirror_ids(v["at"]))
        elif k == "margin":
            out[k] = mirror_ids(v)
        elif isinstance(v, dict):
            out[k] = _mirrored(v)
        else:
            out[k] = v
    return out
