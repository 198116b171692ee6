"""`facelib-bake bake` on the default face: the package, its files, exit codes, atomicity."""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.frames import from_tangent
from facelib_bake.package.exr import read_map, write_map
from facelib_bake.package.glb import displacement_frame, read_glb, write_glb
from facelib_bake.package.schema import schema_errors
from facelib_bake.raster import sample_bilinear


@pytest.fixture(scope="session")
def demo_dir(demo_face_dir):
    return demo_face_dir     # conftest.py: `facelib-bake demo-face` once per session


@pytest.fixture(scope="session")
def demo_pkg(demo_package_128):
    return demo_package_128  # conftest.py: the blend shapes at 128²


def tree_digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_package_layout_and_schemas(demo_pkg, demo_dir):
    man = json.loads((demo_pkg / "package.json").read_text())
    assert schema_errors(man, "package") == []
    assert schema_errors(json.loads((demo_pkg / "report.json").read_text()), "report") == []
    assert schema_errors(json.loads((demo_pkg / "expressions.json").read_text()), "expressions") == []
    names = {p.stem for p in (demo_dir / "targets").glob("*.obj")}
    assert {m["name"] for m in man["maps"]} == names
    assert man["map_resolution"] == [128, 128] and man["map_precision"] == "half"
    for m in man["maps"]:
        assert (demo_pkg / m["file"]).is_file()
        x0, y0, x1, y1 = m["region"]
        assert 0 <= x0 <= x1 < 128 and 0 <= y0 <= y1 < 128
        assert m["bake_error"]["uncovered"] == 0 and m["bake_error"]["vertices"] > 0
        assert m["bake_error"]["rel_max"] <= m["bake_error_bound"]["rel_max"]
    assert (demo_pkg / "textures/color.png").is_file()
    exprs = json.loads((demo_pkg / "expressions.json").read_text())["expressions"]
    assert {e["name"] for e in exprs} >= names


def test_maps_reproduce_the_targets(demo_pkg, demo_dir):
    """Independent re-measurement from the files alone: glb displacement frames + EXR texels + target OBJs."""
    from facelib_bake.mesh.load import load_mesh, load_target

    man = json.loads((demo_pkg / "package.json").read_text())
    attrs, idx, _ = read_glb(demo_pkg / man["geometry"]["lods"][0])
    duv = attrs[man["geometry"]["deformation_uv"]]
    T, B, N = displacement_frame(attrs)        # _DNORMAL/_DTANGENT where the package has them
    neutral = load_mesh(demo_dir / "neutral.obj")
    from scipy.spatial import cKDTree
    _, near = cKDTree(neutral.positions).query(attrs["POSITION"])
    for m in man["maps"]:
        rgba, prec = read_map(demo_pkg / m["file"])
        assert prec == "half" and rgba.shape == (128, 128, 4)
        d = load_target(demo_dir / "targets" / f"{m['name']}.obj", neutral).positions - neutral.positions
        d = d[near]
        got = from_tangent(sample_bilinear(rgba[:, :, :3] * rgba[:, :, 3:4], duv), (T, B, N))
        moving = np.linalg.norm(d, axis=1) > 1e-6
        err = np.linalg.norm(got - d, axis=1)[moving]
        dmax = np.linalg.norm(d, axis=1).max()
        assert err.max() / dmax == pytest.approx(m["bake_error"]["rel_max"], rel=0.05, abs=2e-3)


def test_glb_attributes_follow_the_contract(demo_pkg):
    attrs, idx, doc = read_glb(demo_pkg / "geometry/lod0.glb")
    n = len(attrs["POSITION"])
    assert np.allclose(np.linalg.norm(attrs["NORMAL"], axis=1), 1, atol=1e-5)
    T = attrs["TANGENT"]
    assert np.allclose(np.linalg.norm(T[:, :3], axis=1), 1, atol=1e-5)
    assert np.abs((T[:, :3] * attrs["NORMAL"]).sum(1)).max() < 1e-4
    assert set(np.unique(T[:, 3])) <= {-1.0, 1.0}
    assert idx.max() < n and doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]["componentType"] == 5125
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0 and "byteStride" not in view


def test_glb_round_trip_and_v_flip(tmp_path):
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(5, 3))
    uv = rng.uniform(size=(5, 2))
    attrs = {"POSITION": pos, "NORMAL": np.tile([0, 0, 1.0], (5, 1)), "TANGENT": np.tile([1, 0, 0, 1.0], (5, 1)),
             "TEXCOORD_0": uv, "TEXCOORD_1": uv[::-1], "_DEFORM": np.array([1, 1, 0, 1, 0.0])}
    write_glb(tmp_path / "a.glb", attrs, np.array([[0, 1, 2], [2, 3, 4]]))
    back, idx, doc = read_glb(tmp_path / "a.glb")
    for k, v in attrs.items():
        assert np.allclose(back[k].reshape(v.shape), v, atol=1e-6), k
    # the file holds glTF's convention: v_gltf = 1 - v
    raw = (tmp_path / "a.glb").read_bytes()
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    jlen = int.from_bytes(raw[12:16], "little")
    stored = np.frombuffer(raw, "<f4", count=10, offset=20 + jlen + 8 + view["byteOffset"]).reshape(5, 2)
    assert np.allclose(stored[:, 1], 1 - uv[:, 1], atol=1e-6) and np.allclose(stored[:, 0], uv[:, 0], atol=1e-6)
    assert doc["accessors"][0]["min"] == pytest.approx(list(pos.min(0)), rel=1e-6)


def test_glb_reader_rejects_garbage(tmp_path):
    from facelib_bake.errors import FaceLibError

    p = tmp_path / "bad.glb"
    p.write_bytes(b"glTF\x02\x00\x00\x00" + b"\x00" * 30)
    with pytest.raises(FaceLibError) as e:
        read_glb(p)
    assert e.value.code == "glb.invalid"


def test_exr_round_trip_float_and_half(tmp_path):
    rgba = np.random.default_rng(2).normal(size=(6, 5, 4)).astype(np.float32)
    for prec in ("half", "float"):
        write_map(tmp_path / f"{prec}.exr", rgba, prec)
        back, p = read_map(tmp_path / f"{prec}.exr")
        assert p == prec and back.shape == (6, 5, 4)
        assert np.allclose(back, rgba, atol=2e-3 if prec == "half" else 0)


def test_json_summary_and_float_precision(demo_dir, tmp_path, capsys):
    out = tmp_path / "f.facepkg"
    rc = main(["bake", str(demo_dir / "neutral.obj"), "-b", str(demo_dir / "targets" / "jawOpen.obj"),
               "--out", str(out), "--map-size", "64", "--precision", "float", "--json", "--name", "jaw-only"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["maps"] == 1 and summary["uncovered"] == 0
    man = json.loads((out / "package.json").read_text())
    assert man["name"] == "jaw-only" and man["map_precision"] == "float"
    assert read_map(out / "maps/jawOpen.exr")[1] == "float"


def test_exit_codes(demo_dir, tmp_path):
    neutral = str(demo_dir / "neutral.obj")
    assert main(["bake", str(tmp_path / "missing.obj"), "-b", str(demo_dir / "targets"), "--out", str(tmp_path / "x.facepkg")]) == 2
    assert main(["bake", neutral, "--out", str(tmp_path / "x.facepkg")]) == 2          # nothing to bake
    assert main(["bake", neutral, "-b", str(demo_dir / "targets"), "--out", str(tmp_path / "x.facepkg"),
                 "--map-size", "3"]) == 2                                                  # bad option value
    assert main(["bake", neutral, "-b", str(demo_dir / "targets"), "--out", str(tmp_path / "x.facepkg"),
                 "--skin-material", "no_such_material"]) == 2
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")                             # other topology
    assert main(["bake", neutral, "-b", str(bad), "--out", str(tmp_path / "x.facepkg")]) == 2
    assert not (tmp_path / "x.facepkg").exists()
    assert not list(tmp_path.glob(".x.facepkg.*"))                                       # no temp left


def test_failed_bake_leaves_existing_package_byte_identical(demo_pkg, demo_dir, tmp_path, monkeypatch):
    import shutil

    import facelib_bake.bake as bake_mod

    pkg = tmp_path / "keep.facepkg"
    shutil.copytree(demo_pkg, pkg)
    before = tree_digest(pkg)

    def boom(*a, **k):
        raise RuntimeError("disk full (simulated)")

    # fail late: after the maps are written into the temporary directory
    monkeypatch.setattr(bake_mod, "write_textures", boom)
    with pytest.raises(RuntimeError):
        main(["bake", str(demo_dir / "neutral.obj"), "-b", str(demo_dir / "targets"), "--out", str(pkg),
              "--map-size", "64", "-q"])
    assert tree_digest(pkg) == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.facepkg"]
    # and a successful bake replaces it completely
    monkeypatch.undo()
    assert main(["bake", str(demo_dir / "neutral.obj"), "-b", str(demo_dir / "targets" / "jawOpen.obj"),
                 "--out", str(pkg), "--map-size", "64", "-q"]) == 0
    assert sorted(p.name for p in (pkg / "maps").iterdir()) == ["jawOpen.exr"]
    assert [p.name for p in tmp_path.iterdir()] == ["keep.facepkg"]


def _glb_with_morph_target(path: Path, n: int = 12):
    """A bumpy n×n grid with UVs and one morph target (a bulge), written by hand: the
    baker's own writer does not do morph targets."""
    import struct

    y, x = np.mgrid[0:n, 0:n] / (n - 1.0)
    pos = np.c_[x.ravel(), y.ravel(), 0.05 * np.sin(3 * x.ravel())].astype("<f4")
    uv = np.c_[x.ravel(), 1 - y.ravel()].astype("<f4")        # glTF v down
    f = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            f += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    idx = np.array(f, "<u4").ravel()
    r2 = (x.ravel() - 0.5) ** 2 + (y.ravel() - 0.5) ** 2
    delta = np.c_[np.zeros(n * n), np.zeros(n * n), 0.2 * np.exp(-r2 / 0.05)].astype("<f4")
    blobs = [pos.tobytes(), uv.tobytes(), delta.tobytes(), idx.tobytes()]
    views, off = [], 0
    for b in blobs:
        views.append({"buffer": 0, "byteOffset": off, "byteLength": len(b)})
        off += len(b)
    acc = [{"bufferView": 0, "componentType": 5126, "count": n * n, "type": "VEC3",
            "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
           {"bufferView": 1, "componentType": 5126, "count": n * n, "type": "VEC2"},
           {"bufferView": 2, "componentType": 5126, "count": n * n, "type": "VEC3",
            "min": delta.min(0).tolist(), "max": delta.max(0).tolist()},
           {"bufferView": 3, "componentType": 5125, "count": len(idx), "type": "SCALAR"}]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "materials": [{"name": "skin", "pbrMetallicRoughness": {}}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 3, "material": 0,
                                       "targets": [{"POSITION": 2}]}], "weights": [0.0],
                       "extras": {"targetNames": ["bulge"]}}],
           "accessors": acc, "bufferViews": views, "buffers": [{"byteLength": off}]}
    js = json.dumps(doc).encode()
    js += b" " * ((4 - len(js) % 4) % 4)
    binc = b"".join(blobs)
    with open(path, "wb") as fh:
        fh.write(struct.pack("<III", 0x46546C67, 2, 28 + len(js) + len(binc)))
        fh.write(struct.pack("<II", len(js), 0x4E4F534A) + js)
        fh.write(struct.pack("<II", len(binc), 0x004E4942) + binc)
    return pos, delta


def test_gltf_morph_targets_as_blend_shapes(tmp_path):
    glb = tmp_path / "grid.glb"
    pos, delta = _glb_with_morph_target(glb)
    out = tmp_path / "m.facepkg"
    assert main(["bake", str(glb), "-b", str(glb), "--out", str(out), "--map-size", "64", "-q"]) == 0
    man = json.loads((out / "package.json").read_text())
    (m,) = man["maps"]
    assert m["name"] == "bulge" and m["source"] == "blendshape"
    assert m["max_displacement"] == pytest.approx(float(np.linalg.norm(delta, axis=1).max()), rel=1e-5)
    assert m["bake_error"]["rel_max"] < 0.05 and m["bake_error"]["uncovered"] == 0
    # one UV chart in [0, 1], nothing overlapping: TEXCOORD_0 serves as deformation UV
    assert man["geometry"]["deformation_uv"] == "TEXCOORD_0"


def test_reweight_only_when_the_first_fit_misses_the_bounds():
    """The second texel fit (bake._reweight) runs only when a map misses issue 2's bounds or
    the median map's rel max is over 5%; its weights grow with each vertex's worst error."""
    from facelib_bake.bake import ERROR_BOUND, REWEIGHT_CAP, _reweight

    def res(rel_max, rel_rms, per_vertex):
        return {"err": {"rel_max": rel_max, "rel_rms": rel_rms}, "rel_vertex": np.asarray(per_vertex, np.float32)}

    fine = [res(0.02, 0.002, [0.0, 0.01, 0.02]), None, res(0.04, 0.003, [0.04, 0.0, 0.0])]
    assert _reweight(fine, ERROR_BOUND) is None
    over = [res(0.30, 0.002, [0.0, 0.30, 0.02]), res(0.04, 0.003, [0.04, 0.0, 0.0])]
    w = _reweight(over, ERROR_BOUND)
    assert w.shape == (3,) and w[1] == REWEIGHT_CAP and 1.0 < w[2] < w[0] < REWEIGHT_CAP
    median_high = [res(0.08, 0.002, [0.08, 0.0, 0.0]), res(0.07, 0.002, [0.0, 0.07, 0.0])]
    assert _reweight(median_high, ERROR_BOUND) is not None
