"""The parts of a package: generated part files, their placement, the model's own materials.

`bake_parts` is the one call the bake makes. It writes `parts/NAME.glb` (the glb subset,
static: no maps) and `parts/MATERIAL.png` for each generated part the model lacks, places
them (parts/place.py), applies a `--parts FILE.json` override, and returns the manifest's
`parts`, `jaw` and `geometry.materials` plus a report section.

Override file: `{"parts": [{"name": "eye_left", "matrix": [16 numbers, column-major]},
{"name": "tongue", "drop": true}, …], "jaw": {...}}`. A name the bake did not place is an
error (code parts.override), so a typo cannot silently do nothing.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from ..package.glb import write_glb
from .geometry import GENERATORS, MATERIAL, texture
from .materials import model_materials, own_kinds
from .place import jaw_from_sources, place_parts

KIND_FILE = {"eye": "eye", "teeth_upper": "teeth_upper", "teeth_lower": "teeth_lower", "gums_upper": "gums_upper",
             "gums_lower": "gums_lower", "tongue": "tongue", "mouth": "mouth_upper",
             "mouth_lower": "mouth_lower"}


def read_override(path) -> dict:
    from ..package.schema import read_json
    doc = read_json(path, "parts file", "parts.override")
    if not isinstance(doc, dict) or not isinstance(doc.get("parts", []), list):
        raise FaceLibError(f"{path}: expected {{\"parts\": [{{\"name\": …, \"matrix\": [16 numbers]}}]}}", "parts.override")
    for i, e in enumerate(doc.get("parts", [])):
        if not isinstance(e, dict) or not isinstance(e.get("name"), str):
            raise FaceLibError(f"{path}: parts[{i}] needs a \"name\"", "parts.override")
        m = e.get("matrix")
        if m is not None and (not isinstance(m, list) or len(m) != 16
                              or not all(isinstance(x, (int, float)) and np.isfinite(x) for x in m)):
            raise FaceLibError(f"{path}: parts[{i}] ({e['name']}): \"matrix\" must be 16 finite numbers, "
                               "column-major", "parts.override")
        if m is None and not e.get("drop"):
            raise FaceLibError(f"{path}: parts[{i}] ({e['name']}): give a \"matrix\" or \"drop\": true", "parts.override")
    jaw = doc.get("jaw")
    if jaw is not None:
        if (not isinstance(jaw, dict) or not all(k in jaw for k in ("map", "pivot", "axis", "angle_deg"))):
            raise FaceLibError(f"{path}: \"jaw\" needs map, pivot [3], axis [3] and angle_deg", "parts.override")
    return doc


def apply_override(parts: list[dict], jaw: dict | None, doc: dict, where: str) -> tuple[list[dict], dict | None]:
    by = {p["name"]: p for p in parts}
    for e in doc.get("parts", []):
        if e["name"] not in by:
            raise FaceLibError(f"{where}: no part named {e['name']!r} to override (the bake placed "
                               f"{', '.join(by) or 'none'})", "parts.override")
        if e.get("drop"):
            del by[e["name"]]
        else:
            by[e["name"]]["matrix"] = [float(x) for x in e["matrix"]]
            by[e["name"]]["overridden"] = True
    if doc.get("jaw") is not None:
        jaw = dict(doc["jaw"])
    return [p for p in parts if p["name"] in by], jaw


def bake_parts(w, mesh, skin_parts, names, D, metas, landmarks, region, mode="auto", override=None,
               override_path="--parts") -> dict:
    """-> {"parts": [...], "jaw": {...} | None, "materials": ([...], per-vertex) | None, "report": {...}}"""
    from PIL import Image

    mats = model_materials(mesh)
    have = own_kinds(mats[0] if mats else None)
    jaw = jaw_from_sources(mesh, names, D, metas)
    report = {"own": sorted(have - {"skin", "hidden", "lashes"}), "notes": []}
    parts = []
    if mode != "off":
        jaw_map = D[names.index(jaw["map"])] if jaw is not None else None
        parts, notes = place_parts(mesh, skin_parts, landmarks or {}, region, have, jaw, jaw_map)
        report["notes"] += notes
    if override is not None:
        parts, jaw = apply_override(parts, jaw, override, override_path)
    written = set()
    out = []
    for p in parts:
        kind = p["kind"]
        file = f"parts/{KIND_FILE[kind]}.glb"
        tex = f"parts/{MATERIAL[kind] if kind != 'eye' else 'eye'}.png"
        if file not in written:
            g = GENERATORS[kind]()
            write_glb(w.path(file), {"POSITION": g.positions, "NORMAL": g.normals, "TANGENT": g.tangents(),
                                     "TEXCOORD_0": g.uv}, g.faces)
            written.add(file)
        if tex not in written:
            Image.fromarray(texture(kind)).save(w.path(tex))
            written.add(tex)
        entry = {"name": p["name"], "kind": kind, "file": file, "matrix": p["matrix"],
                 "material": p["material"], "texture": tex, "follows": p["follows"]}
        out.append(entry)
        rep = {"name": p["name"], "matrix": p["matrix"]}
        if "opening" in p:
            rep["opening"] = p["opening"]
        if p.get("overridden"):
            rep["overridden"] = True
        report.setdefault("placed", []).append(rep)
    if jaw is not None:
        report["jaw"] = dict(jaw)
    return {"parts": out, "jaw": jaw, "materials": mats, "report": report}
