"""The JSON Schemas (the contract, shared with the C runtime) and validation against them.

They ship inside this package (facelib_bake/schemas/, read through importlib.resources) so an
installed CLI has them; the repository's top-level schemas/ is a link to the same folder."""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

import jsonschema

from ..errors import FaceLibError

SCHEMA_DIR = resources.files("facelib_bake") / "schemas"


class SchemaMissing(FaceLibError):
    """A schema the package should ship is not there (a broken install): callers that gate
    turn this into an error finding (code pkg.schema_missing), never a silent pass."""


@lru_cache(maxsize=None)
def load_schema(name: str) -> dict:
    """schemas/NAME.schema.json, checked as a 2020-12 schema."""
    res = SCHEMA_DIR / f"{name}.schema.json"
    try:
        schema = json.loads(res.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise SchemaMissing(f"schema {name}.schema.json cannot be read from the installed "
                            f"facelib_bake package ({e}); reinstall facelib-bake", "pkg.schema_missing") from e
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def schema_errors(doc, name: str) -> list[str]:
    """Every violation of schemas/NAME.schema.json in `doc`, as 'json/pointer: message'."""
    v = jsonschema.Draft202012Validator(load_schema(name))
    out = []
    for e in sorted(v.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path))):
        ptr = "/" + "/".join(str(p) for p in e.absolute_path)
        out.append(f"{ptr}: {e.message}")
    return out


def read_json(path, what: str, code: str):
    """A user-supplied JSON file (`what` says what it should be), or FaceLibError(code)
    naming the file and the problem."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FaceLibError(f"{path}: cannot read the {what} ({e})", code) from e
