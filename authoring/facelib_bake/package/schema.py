"""The JSON Schemas of schemas/ (the contract, shared with the C runtime) and validation against them."""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import jsonschema

from ..errors import FaceLibError

SCHEMA_DIR = Path(__file__).resolve().parents[3] / "schemas"


@lru_cache(maxsize=None)
def load_schema(name: str) -> dict:
    """schemas/NAME.schema.json, checked as a 2020-12 schema."""
    schema = json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())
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
