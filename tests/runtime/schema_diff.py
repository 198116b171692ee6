"""Differential test: the C rules against the JSON Schemas.

    schema_diff.py manifest    MANIFEST_CHECK    BASE_PACKAGE_JSON...    OUT_DIR
    schema_diff.py expressions EXPRESSIONS_CHECK PACKAGE BASE_EXPRESSIONS_JSON... OUT_DIR

Mutates each base document field by field (delete, wrong JSON type, edge values, bad
paths, unknown and badly named keys at every object level), asks python-jsonschema and the
C checker (tests/runtime/manifest_check.c / expressions_check.c), and fails when:
  - the schema rejects a document the C checker accepts (the C side must be at least as strict);
  - the C checker rejects a schema-valid document for a reason other than the few checks it
    makes beyond the schema (manifest: region inside the map, unique map names; expressions:
    every weight names a map of the package, once).
Prints the number of cases and agreements.
"""
from __future__ import annotations

import copy
import shutil
import json
import subprocess
import sys
from pathlib import Path

import jsonschema

REPO = Path(__file__).resolve().parents[2]
BEYOND_SCHEMA = {"FL_E_MAP_VALUE", "FL_E_MANIFEST_VALUE", "FL_E_IO"}  # manifest: by code
BEYOND_SCHEMA_EXPRESSIONS = ("which is not a map of the package", "names map")  # by message

EDGE_VALUES = [None, True, 0, -1, 1, 3, 4, 1.5, 16.0, 8192, 8193, 1e300, "", "x", "a" * 300, "../x.exr",
               "maps/../../x.exr", "/abs.exr", "C:x.exr", "maps\\x.exr", "ok/file.exr", "é", [], [1], [0, 0, 1, 1],
               ["x"], {}, {"a": 1}]


def walk(doc, path=()):
    """Yields the path of every value in doc."""
    yield path
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from walk(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):  # the first few items of long arrays are enough
            yield from walk(v, path + (i,))


def at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def mutations(base):
    for path in walk(base):
        if not path:
            continue
        key = path[-1]
        d = copy.deepcopy(base)
        del at(d, path[:-1])[key]
        yield f"del {path}", d
        for v in EDGE_VALUES:
            d = copy.deepcopy(base)
            at(d, path[:-1])[key] = v
            yield f"set {path}={v!r:.40}", d
    for path in walk(base):
        if isinstance(at(base, path), dict):
            for key in ("unexpected_key", "bad key!"):
                d = copy.deepcopy(base)
                at(d, path)[key] = 1
                yield f"add {path}.{key}", d


def main(mode, binary, *args):
    if mode == "manifest":
        *bases, out = args
        prefix = [binary]
        schema_file = "package.schema.json"
    elif mode == "expressions":
        package, *bases, out = args
        prefix = [binary, package]
        schema_file = "expressions.schema.json"
    else:
        raise SystemExit(f"unknown mode {mode}")
    out = Path(out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    validator = jsonschema.Draft202012Validator(json.loads((REPO / "authoring" / "facelib_bake" / "schemas" / schema_file).read_text()))
    cases = []
    for b, base_path in enumerate(bases):
        base = json.loads(Path(base_path).read_text())
        base.pop("parts", None)  # parts name files the in-memory check cannot see
        for n, (label, doc) in enumerate(mutations(base)):
            f = out / f"m{b}_{n}.json"
            f.write_text(json.dumps(doc))
            cases.append((f, label, validator.is_valid(doc)))
    verdict = {}
    for i in range(0, len(cases), 500):
        res = subprocess.run(prefix + [str(c[0]) for c in cases[i:i + 500]], capture_output=True, text=True,
                             check=True)
        for line in res.stdout.splitlines():
            f, st, *msg = line.split(" ", 2)
            verdict[f] = (st, msg[0] if msg else "")
    bad = agree = 0
    for f, label, valid in cases:
        st, msg = verdict[str(f)]
        beyond = st in BEYOND_SCHEMA if mode == "manifest" else any(m in msg for m in BEYOND_SCHEMA_EXPRESSIONS)
        if not valid and st == "FL_OK":
            bad += 1
            print(f"C accepts a schema-invalid document: {label} ({f})")
        elif valid and st != "FL_OK" and not beyond:
            bad += 1
            print(f"C rejects a schema-valid document with {st}: {label} ({f}) {msg}")
        else:
            agree += valid == (st == "FL_OK")
    print(f"schema_diff {mode}: {len(cases)} mutated documents, {agree} same verdict, "
          f"{len(cases) - agree - bad} stricter in C (beyond-schema checks), {bad} wrong")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
