"""The glb subset of docs/CONTRACTS.md, written and read.

One buffer (the BIN chunk), one mesh with one triangle primitive, uint32 indices, float
attributes tightly packed, one bufferView each, 4-byte aligned, no sparse, no extensions,
no images. TEXCOORD_n cross this module's boundary in FaceLib's convention (v up) and are
stored per the glTF spec (v_gltf = 1 − v): write_glb flips, read_glb flips back.
"""
from __future__ import annotations

import json
import os
import struct

import numpy as np

from ..errors import FaceLibError

MAGIC = 0x46546C67        # 'glTF'
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT, UINT32 = 5126, 5125
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}
WIDTH = {v: k for k, v in TYPES.items()}
# attribute -> components; anything else must start with '_' (glTF's rule for custom ones)
KNOWN = {"POSITION": 3, "NORMAL": 3, "TANGENT": 4, "TEXCOORD_0": 2, "TEXCOORD_1": 2}
ORDER = ["POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "TEXCOORD_1"]


def _pad(b: bytes, fill: bytes) -> bytes:
    return b + fill * ((4 - len(b) % 4) % 4)


def write_glb(path: str | os.PathLike, attributes: dict, indices: np.ndarray, generator: str = "facelib-bake") -> None:
    """attributes: name -> (N, k) array (TEXCOORD_n with v up); indices (F, 3) or flat."""
    if "POSITION" not in attributes:
        raise ValueError("write_glb: POSITION is required")
    n = len(attributes["POSITION"])
    idx = np.ascontiguousarray(np.asarray(indices).reshape(-1), dtype=np.uint32)
    if len(idx) % 3 or (len(idx) and int(idx.max()) >= n):
        raise ValueError("write_glb: indices must be triangles referring to existing vertices")
    names = [a for a in ORDER if a in attributes] + sorted(a for a in attributes if a not in KNOWN)
    blobs, views, accessors, attr_ids = [], [], [], {}
    offset = 0

    def add(data: bytes, target: int) -> int:
        nonlocal offset
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data), "target": target})
        blobs.append(_pad(data, b"\0"))
        offset += len(blobs[-1])
        return len(views) - 1

    for name in names:
        a = np.asarray(attributes[name], dtype=np.float64)
        if a.ndim == 1:
            a = a[:, None]
        if name not in KNOWN and not name.startswith("_"):
            raise ValueError(f"write_glb: custom attribute {name!r} must start with '_'")
        if name in KNOWN and a.shape[1] != KNOWN[name]:
            raise ValueError(f"write_glb: {name} needs {KNOWN[name]} components, got {a.shape[1]}")
        if len(a) != n:
            raise ValueError(f"write_glb: {name} has {len(a)} rows, POSITION has {n}")
        if not np.isfinite(a).all():
            raise FaceLibError(f"write_glb: {name} holds NaN or Inf", "glb.nonfinite")
        if name.startswith("TEXCOORD_"):
            a = a.copy()
            a[:, 1] = 1.0 - a[:, 1]
        f32 = np.ascontiguousarray(a, dtype="<f4")
        acc = {"bufferView": add(f32.tobytes(), 34962), "componentType": FLOAT, "count": n,
               "type": TYPES[a.shape[1]]}
        if name == "POSITION":
            acc["min"] = [float(x) for x in f32.min(0)] if n else [0.0] * 3
            acc["max"] = [float(x) for x in f32.max(0)] if n else [0.0] * 3
        accessors.append(acc)
        attr_ids[name] = len(accessors) - 1
    accessors.append({"bufferView": add(idx.astype("<u4").tobytes(), 34963), "componentType": UINT32,
                      "count": int(len(idx)), "type": "SCALAR"})
    doc = {
        "asset": {"version": "2.0", "generator": generator},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "face"}],
        "meshes": [{"name": "face", "primitives": [{"attributes": attr_ids, "indices": len(accessors) - 1, "mode": 4}]}],
        "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": offset}],
    }
    js = _pad(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    binc = b"".join(blobs)
    total = 12 + 8 + len(js) + 8 + len(binc)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<III", MAGIC, 2, total))
        fh.write(struct.pack("<II", len(js), CHUNK_JSON) + js)
        fh.write(struct.pack("<II", len(binc), CHUNK_BIN) + binc)


def _bad(path, why):
    return FaceLibError(f"{path}: not a FaceLib glb ({why})", "glb.invalid")


def read_glb(path: str | os.PathLike):
    """-> (attributes: name -> float64 array (N, k) (TEXCOORD_n with v up), indices (F, 3) int64, json dict).
    Raises FaceLibError (code glb.invalid) for anything outside the subset."""
    try:
        data = open(path, "rb").read()
    except OSError as e:
        raise FaceLibError(f"{path}: cannot read ({e})", "input.unreadable") from e
    if len(data) < 20:
        raise _bad(path, "too short")
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != MAGIC or version != 2:
        raise _bad(path, "bad magic or version")
    if total != len(data):
        raise _bad(path, f"header length {total} != file size {len(data)}")
    jlen, jtype = struct.unpack_from("<II", data, 12)
    if jtype != CHUNK_JSON or 20 + jlen > len(data):
        raise _bad(path, "first chunk is not JSON")
    try:
        doc = json.loads(data[20:20 + jlen])
    except ValueError as e:
        raise _bad(path, f"JSON chunk: {e}") from e
    pos = 20 + jlen
    binc = b""
    if pos + 8 <= len(data):
        blen, btype = struct.unpack_from("<II", data, pos)
        if btype != CHUNK_BIN or pos + 8 + blen > len(data):
            raise _bad(path, "second chunk is not BIN")
        binc = data[pos + 8:pos + 8 + blen]
    try:
        prims = doc["meshes"][0]["primitives"]
        if len(doc["meshes"]) != 1 or len(prims) != 1:
            raise _bad(path, "needs exactly one mesh with one primitive")
        prim = prims[0]
        if prim.get("mode", 4) != 4:
            raise _bad(path, "primitive mode is not triangles")
        if doc.get("extensionsUsed") or len(doc.get("buffers", [])) != 1:
            raise _bad(path, "extensions or several buffers")

        def accessor(i, want_type):
            acc = doc["accessors"][i]
            if "sparse" in acc:
                raise _bad(path, "sparse accessor")
            if acc["componentType"] != want_type:
                raise _bad(path, f"accessor {i} componentType {acc['componentType']}")
            view = doc["bufferViews"][acc["bufferView"]]
            if "byteStride" in view:
                raise _bad(path, "byteStride")
            k = WIDTH[acc["type"]]
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            if start % 4:
                raise _bad(path, "misaligned bufferView")
            nbytes = acc["count"] * k * 4
            if start + nbytes > len(binc) or nbytes > view["byteLength"]:
                raise _bad(path, f"accessor {i} runs past its buffer")
            dt = "<f4" if want_type == FLOAT else "<u4"
            return np.frombuffer(binc, dtype=dt, count=acc["count"] * k, offset=start).reshape(-1, k)

        attrs = {}
        for name, i in prim["attributes"].items():
            a = accessor(i, FLOAT).astype(np.float64)
            if name.startswith("TEXCOORD_"):
                a = a.copy()
                a[:, 1] = 1.0 - a[:, 1]
            attrs[name] = a[:, 0] if a.shape[1] == 1 and name.startswith("_") else a
        idx = accessor(prim["indices"], UINT32).reshape(-1).astype(np.int64)
    except FaceLibError:
        raise
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise _bad(path, f"{type(e).__name__}: {e}") from e
    if "POSITION" not in attrs:
        raise _bad(path, "no POSITION")
    n = len(attrs["POSITION"])
    if any(len(a) != n for a in attrs.values()):
        raise _bad(path, "attribute counts differ")
    if len(idx) % 3 or (len(idx) and idx.max() >= n):
        raise _bad(path, "indices out of range")
    return attrs, idx.reshape(-1, 3), doc


def displacement_frame(attrs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, B, N) the maps' displacement is read in at each vertex of a level (read_glb's
    attributes): _DTANGENT and _DNORMAL where the package has them (rigid parts displaced in
    the model axes, docs/CONTRACTS.md), else TANGENT and NORMAL. B = w·(N × T)."""
    tan, nrm = (attrs["_DTANGENT"], attrs["_DNORMAL"]) if "_DNORMAL" in attrs else (attrs["TANGENT"], attrs["NORMAL"])
    T = tan[:, :3]
    return T, tan[:, 3:4] * np.cross(nrm, T), nrm
