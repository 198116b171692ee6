"""Writes small synthetic packages for the C loader tests, straight from docs/CONTRACTS.md
(independent of the baker, so the loader can be tested on its own).

    make_test_package.py OUT_DIR

OUT_DIR/synthetic.facepkg       float maps, 16x16, 2 maps, TEXCOORD_1 atlas, expressions
OUT_DIR/synthetic-half.facepkg  the same with half maps and TEXCOORD_0 only
OUT_DIR/extras/                 odd EXRs the corrupt tests copy in: 32x32 map, UINT channels,
                                RGB only, mixed half/float, a NaN texel
Map values follow a formula the C test recomputes: texel (x, y), y = 0 top row, of map k:
R = k + x/16, G = y/16, B = -0.25·k, A = 1 inside the region, 0 outside.
"""
from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

import numpy as np
import OpenEXR
from PIL import Image

N = 6            # grid of N x N vertices
RES = 16         # map resolution


def map_values(k: int, w: int, h: int, region) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.zeros((h, w, 4), np.float32)
    img[..., 0] = k + x / 16.0
    img[..., 1] = y / 16.0
    img[..., 2] = -0.25 * k
    x0, y0, x1, y1 = region
    img[y0:y1 + 1, x0:x1 + 1, 3] = 1.0
    return img


def write_exr(path: Path, img: np.ndarray, precision: str) -> None:
    dtype = np.float16 if precision == "half" else np.float32
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGBA": img.astype(dtype)}).write(str(path))


def write_exr_channels(path: Path, channels: dict) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, channels).write(str(path))


def grid_mesh():
    s = np.linspace(0.0, 1.0, N)
    gx, gy = np.meshgrid(s, s)
    pos = np.stack([gx.ravel(), gy.ravel(), 0.1 * np.sin(3 * gx.ravel())], 1).astype(np.float32)
    nrm = np.tile([0, 0, 1], (N * N, 1)).astype(np.float32)
    tan = np.tile([1, 0, 0, 1], (N * N, 1)).astype(np.float32)
    uv0 = np.stack([0.05 + 0.9 * gx.ravel(), 0.05 + 0.9 * gy.ravel()], 1).astype(np.float32)  # v up
    uv1 = np.stack([0.1 + 0.8 * gx.ravel(), 0.1 + 0.8 * gy.ravel()], 1).astype(np.float32)
    deform = (gx.ravel() > 0.1).astype(np.float32)
    tri = []
    for j in range(N - 1):
        for i in range(N - 1):
            a = j * N + i
            tri += [a, a + 1, a + N + 1, a, a + N + 1, a + N]
    return pos, nrm, tan, uv0, uv1, deform, np.array(tri, np.uint32)


def write_glb(path: Path, with_uv1: bool) -> tuple[int, int]:
    pos, nrm, tan, uv0, uv1, deform, idx = grid_mesh()
    flip = lambda uv: np.stack([uv[:, 0], 1.0 - uv[:, 1]], 1).astype(np.float32)  # glTF v
    arrays = [("POSITION", pos, "VEC3"), ("NORMAL", nrm, "VEC3"), ("TANGENT", tan, "VEC4"),
              ("TEXCOORD_0", flip(uv0), "VEC2")]
    if with_uv1:
        arrays.append(("TEXCOORD_1", flip(uv1), "VEC2"))
    arrays.append(("_DEFORM", deform, "SCALAR"))
    bin_ = bytearray()
    views, accessors, attrs = [], [], {}
    for name, a, typ in arrays:
        views.append({"buffer": 0, "byteOffset": len(bin_), "byteLength": a.nbytes})
        acc = {"bufferView": len(views) - 1, "componentType": 5126, "count": len(a), "type": typ}
        if name == "POSITION":
            acc["min"] = pos.min(0).tolist()
            acc["max"] = pos.max(0).tolist()
        accessors.append(acc)
        attrs[name] = len(accessors) - 1
        bin_ += a.tobytes()
    views.append({"buffer": 0, "byteOffset": len(bin_), "byteLength": idx.nbytes})
    accessors.append({"bufferView": len(views) - 1, "componentType": 5125, "count": len(idx), "type": "SCALAR"})
    bin_ += idx.tobytes()
    doc = {"asset": {"version": "2.0", "generator": "make_test_package.py"}, "scene": 0,
           "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "meshes": [{"primitives": [{"attributes": attrs, "indices": len(accessors) - 1, "mode": 4}]}],
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(bin_)}]}
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_ += b"\0" * (-len(bin_) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_)
    out = struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(bin_), 0x004E4942) + bytes(bin_)
    path.write_bytes(out)
    return len(pos), len(idx) // 3


def write_package(root: Path, name: str, precision: str, with_uv1: bool) -> None:
    pkg = root / f"{name}.facepkg"
    for d in ("geometry", "maps", "textures"):
        (pkg / d).mkdir(parents=True, exist_ok=True)
    nv, nt = write_glb(pkg / "geometry/lod0.glb", with_uv1)
    maps = []
    specs = [("jawOpen", "blendshape", "jawOpen", ["AU26"], [2, 3, 12, 14]),
             ("eyeBlink_L", "blendshape", "eyeBlinkLeft", ["AU45L"], [0, 0, 7, 5])]
    for k, (mname, src, arkit, facs, region) in enumerate(specs):
        write_exr(pkg / f"maps/{mname}.exr", map_values(k, RES, RES, region), precision)
        maps.append({"name": mname, "file": f"maps/{mname}.exr", "source": src, "arkit": arkit, "facs": facs,
                     "region": region, "max_displacement": float(k + 1.0),
                     "bake_error": {"rms": 0.0, "max": 0.0, "rel_rms": 0.0, "rel_max": 0.0, "vertices": nv,
                                    "uncovered": 0},
                     "bake_error_bound": {"rel_rms": 0.01, "rel_max": 0.25}})
    rgb = np.zeros((8, 12, 3), np.uint8)
    rgb[..., 0] = np.arange(12)[None, :] * 20
    rgb[..., 1] = np.arange(8)[:, None] * 30
    rgb[..., 2] = 200
    Image.fromarray(rgb, "RGB").save(pkg / "textures/color.png")
    (pkg / "expressions.json").write_text(json.dumps({"version": 1, "expressions": [
        {"name": "neutral", "kind": "shape", "weights": {}},
        {"name": "wink", "kind": "emotion", "weights": {"jawOpen": 0.5, "eyeBlinkLeft": 1.0}}]}))
    (pkg / "report.json").write_text(json.dumps({"version": 1}))
    manifest = {"format": "facelib-package", "version": 1, "name": name, "units": "cm", "up": "+Y",
                "forward": "+Z", "generator": "tests/runtime/make_test_package.py",
                "scale": {"mm_per_unit": 10.0, "source": "synthetic: the units say it"},
                "geometry": {"lods": ["geometry/lod0.glb"],
                             "deformation_uv": "TEXCOORD_1" if with_uv1 else "TEXCOORD_0",
                             "vertex_counts": [nv], "triangle_counts": [nt], "skin_parts": ["skin"],
                             "bounds": [0.0, 0.0, -0.1, 1.0, 1.0, 0.1]},
                "map_resolution": [RES, RES], "map_precision": precision, "maps": maps,
                "textures": {"color": "textures/color.png"},
                "expressions": "expressions.json", "report": "report.json"}
    (pkg / "package.json").write_text(json.dumps(manifest, indent=1))


def main(out: str) -> int:
    root = Path(out)
    write_package(root, "synthetic", "float", True)
    write_package(root, "synthetic-half", "half", False)
    ex = root / "extras"
    ex.mkdir(parents=True, exist_ok=True)
    write_exr(ex / "size32.exr", map_values(0, 32, 32, [0, 0, 31, 31]), "float")
    z = np.zeros((RES, RES), np.float32)
    write_exr_channels(ex / "uint.exr", {c: z.astype(np.uint32) for c in "RGBA"})
    write_exr_channels(ex / "rgb.exr", {c: z for c in "RGB"})
    write_exr_channels(ex / "mixed.exr", {"R": z, "G": z, "B": z, "A": z.astype(np.float16)})
    nan = map_values(0, RES, RES, [0, 0, RES - 1, RES - 1])
    nan[3, 5, 1] = np.nan
    write_exr(ex / "nan.exr", nan, "float")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
