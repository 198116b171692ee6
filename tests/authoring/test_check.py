"""`facelib-bake check`: a real baked package passes; each corruption of a copy is caught
with its exact code; not-a-package is exit 2."""
from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.package.check import FAMILIES, family
from facelib_bake.package.glb import read_glb, write_glb
from facelib_bake.package.schema import schema_errors


@pytest.fixture(scope="session")
def baked(demo_package):
    return demo_package     # conftest.py: the default face baked at 256²


@pytest.fixture
def pkg(baked, tmp_path):
    dst = tmp_path / "demo.facepkg"
    shutil.copytree(baked, dst, symlinks=True)
    return dst


def run_check(capsys, path, *extra):
    capsys.readouterr()
    rc = main(["check", str(path), "--json", *extra])
    out = capsys.readouterr().out
    doc = json.loads(out) if out.strip() else None
    return rc, doc


def error_codes(doc):
    return {f["code"] for f in doc["findings"] if f["severity"] == "error"}


def manifest(pkg):
    return json.loads((pkg / "package.json").read_text())


def save_manifest(pkg, m):
    (pkg / "package.json").write_text(json.dumps(m, indent=2))


def first_map(pkg):
    m = manifest(pkg)
    return m, m["maps"][0], pkg / m["maps"][0]["file"]


def write_exr(path, channels: dict):
    import OpenEXR
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, channels).write(str(path))


def read_planes(path):
    import OpenEXR
    ch = OpenEXR.File(str(path), separate_channels=True).channels()
    return {k: np.array(v.pixels) for k, v in ch.items()}


# --- the clean package ----------------------------------------------------------------

def test_clean_package_passes(capsys, baked, tmp_path):
    junit = tmp_path / "check.xml"
    rc, doc = run_check(capsys, baked, "--junit", str(junit))
    assert rc == 0, doc["findings"]
    assert doc["errors"] == 0
    assert schema_errors(doc, "report") == []
    root = ET.parse(junit).getroot()
    cases = root.findall("./testsuite/testcase")
    assert [c.get("name") for c in cases] == list(FAMILIES)
    assert root.find("testsuite").get("failures") == "0"
    assert not root.findall(".//failure")


def test_not_a_package_is_exit_2(tmp_path, capsys):
    junit = tmp_path / "j.xml"
    assert main(["check", str(tmp_path / "nothing"), "--junit", str(junit)]) == 2
    err = ET.parse(junit).getroot().find("./testsuite/testcase/error")
    assert err is not None and err.get("type") == "input.missing"
    (tmp_path / "empty.facepkg").mkdir()
    assert main(["check", str(tmp_path / "empty.facepkg")]) == 2
    (tmp_path / "file").write_text("x")
    assert main(["check", str(tmp_path / "file")]) == 2


def test_junit_lists_the_failing_family(capsys, pkg, tmp_path):
    m, e, path = first_map(pkg)
    path.unlink()
    junit = tmp_path / "bad.xml"
    rc, doc = run_check(capsys, pkg, "--junit", str(junit))
    assert rc == 1
    root = ET.parse(junit).getroot()
    failed = {c.get("name"): c.find("failure") for c in root.findall("./testsuite/testcase")}
    assert failed["files"] is not None and failed["files"].get("type") == "pkg.missing_file"
    assert failed["glb"] is None and failed["schema"] is None
    assert root.find("testsuite").get("failures") == "1"


# --- schema ----------------------------------------------------------------------------

def test_manifest_schema(capsys, pkg):
    m = manifest(pkg)
    m["version"] = 2
    m["maps"][0]["source"] = "sculpture"
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.schema"}
    f = [f for f in doc["findings"] if f["code"] == "pkg.schema"][0]
    assert f["count"] == 2 and f["where"]["file"] == "package.json"


def test_broken_json(capsys, pkg):
    m = manifest(pkg)
    (pkg / m["expressions"]).write_text('{"version": 1, "expressions": [')
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.json"}


def test_expressions_schema_and_unknown_map(capsys, pkg):
    m = manifest(pkg)
    doc = json.loads((pkg / m["expressions"]).read_text())
    doc["expressions"].append({"name": "ghost", "weights": {"noSuchMap": 1.0}})
    (pkg / m["expressions"]).write_text(json.dumps(doc))
    rc, out = run_check(capsys, pkg)
    assert rc == 1 and error_codes(out) == {"expr.unknown_map"}
    doc["expressions"][-1]["weights"] = {m["maps"][0]["name"]: 9.0}     # above the schema's maximum
    (pkg / m["expressions"]).write_text(json.dumps(doc))
    rc, out = run_check(capsys, pkg)
    assert rc == 1 and error_codes(out) == {"pkg.schema"}


def test_muscles_json_is_validated_when_present(capsys, pkg):
    m = manifest(pkg)
    m["muscles"] = "muscles.json"
    save_manifest(pkg, m)
    (pkg / "muscles.json").write_text(json.dumps({"muscles": "not a list"}))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.schema"}
    assert [f["where"]["file"] for f in doc["findings"] if f["code"] == "pkg.schema"] == ["muscles.json"]


def test_unnamed_muscles_json_is_still_validated(capsys, pkg):
    (pkg / "muscles.json").write_text(json.dumps({"muscles": 3}))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.schema"}
    assert "pkg.unreferenced" in {f["code"] for f in doc["findings"]}


def test_real_muscles_json_passes(capsys, pkg, demo_face_dir, tmp_path):
    """The rig `facelib-bake muscles` writes for the default face validates in a package."""
    rig = tmp_path / "muscles.json"
    assert main(["muscles", str(demo_face_dir / "neutral.obj"), "--out", str(rig)]) == 0
    shutil.copy(rig, pkg / "muscles.json")
    m = manifest(pkg)
    m["muscles"] = "muscles.json"
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 0, doc["findings"]


# --- files -----------------------------------------------------------------------------

def test_missing_map_file(capsys, pkg):
    _, e, path = first_map(pkg)
    path.unlink()
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.missing_file"}


def test_missing_texture(capsys, pkg):
    m = manifest(pkg)
    (pkg / m["textures"]["color"]).unlink()
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.missing_file"}


@pytest.mark.parametrize("bad", ["../outside.exr", "maps/../../outside.exr", "/etc/passwd"])
def test_path_out_of_package(capsys, pkg, bad):
    m = manifest(pkg)
    m["maps"][0]["file"] = bad
    save_manifest(pkg, m)
    (pkg.parent / "outside.exr").write_bytes(b"")
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "pkg.path_escape" in error_codes(doc)
    assert error_codes(doc) <= {"pkg.path_escape", "pkg.schema"}


def test_symlink_out_of_package(capsys, pkg):
    _, e, path = first_map(pkg)
    outside = pkg.parent / "elsewhere.exr"
    shutil.copy(path, outside)
    path.unlink()
    path.symlink_to(outside)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.path_escape"}
    # a link that stays inside the package is fine
    path.unlink()
    shutil.copy(outside, pkg / "maps" / "real.exr")
    path.symlink_to("real.exr")
    rc, doc = run_check(capsys, pkg)
    assert rc == 0


# --- EXR -------------------------------------------------------------------------------

def test_exr_size(capsys, pkg):
    _, e, path = first_map(pkg)
    p = read_planes(path)
    write_exr(path, {k: v[::2, ::2].copy() for k, v in p.items()})
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "exr.size" in error_codes(doc)
    assert error_codes(doc) <= {"exr.size", "map.region"}


@pytest.mark.parametrize("change", ["drop_A", "extra_Z"])
def test_exr_channels(capsys, pkg, change):
    _, e, path = first_map(pkg)
    p = read_planes(path)
    if change == "drop_A":
        del p["A"]
    else:
        p["Z"] = np.zeros_like(p["R"])
    write_exr(path, p)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "exr.channels" in error_codes(doc)
    assert error_codes(doc) <= {"exr.channels", "map.region"}


@pytest.mark.parametrize("change", ["mixed", "all_float"])
def test_exr_type(capsys, pkg, change):
    m, e, path = first_map(pkg)
    assert m["map_precision"] == "half"
    p = read_planes(path)
    if change == "mixed":
        p["A"] = p["A"].astype(np.float32)
    else:
        p = {k: v.astype(np.float32) for k, v in p.items()}
    write_exr(path, p)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"exr.type"}


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_exr_nan_inf(capsys, pkg, value):
    _, e, path = first_map(pkg)
    p = read_planes(path)
    x0, y0, x1, y1 = e["region"]
    p["G"][(y0 + y1) // 2, (x0 + x1) // 2] = value
    write_exr(path, p)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"exr.nan"}
    f = [f for f in doc["findings"] if f["code"] == "exr.nan"][0]
    assert f["count"] == 1 and len(f["where"]["uv"]) == 1
    assert schema_errors(doc, "report") == []          # --json output follows the report schema


def test_exr_truncated(capsys, pkg):
    _, e, path = first_map(pkg)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"exr.unreadable"}


def test_exr_alpha_range(capsys, pkg):
    _, e, path = first_map(pkg)
    p = read_planes(path)
    x0, y0, x1, y1 = e["region"]
    p["A"][(y0 + y1) // 2, (x0 + x1) // 2] = 1.5
    write_exr(path, p)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"exr.alpha_range"}


# --- regions ---------------------------------------------------------------------------

def test_region_too_small(capsys, pkg):
    m = manifest(pkg)
    x0, y0, x1, y1 = m["maps"][0]["region"]
    m["maps"][0]["region"] = [x0 + 3, y0, x1, y1 - 2]
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"map.region"}


def test_region_outside_the_map(capsys, pkg):
    m = manifest(pkg)
    w, h = m["map_resolution"]
    m["maps"][0]["region"] = [0, 0, w, h - 1]
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"map.region"}


def test_pixels_outside_region(capsys, pkg):
    _, e, path = first_map(pkg)
    p = read_planes(path)
    x0, y0, x1, y1 = e["region"]
    assert x0 > 0 or y0 > 0
    p["R"][0 if y0 > 0 else y1 + 1, 0 if x0 > 0 else x1 + 1] = 0.25
    write_exr(path, p)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"map.region"}


def test_loose_region_is_a_warning(capsys, pkg):
    m = manifest(pkg)
    w, h = m["map_resolution"]
    m["maps"][0]["region"] = [0, 0, w - 1, h - 1]
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 0 and "map.region_loose" in {f["code"] for f in doc["findings"]}


# --- glb -------------------------------------------------------------------------------

def _rewrite_glb(pkg, fn):
    m = manifest(pkg)
    path = pkg / m["geometry"]["lods"][0]
    attrs, tris, _ = read_glb(path)
    attrs, tris = fn(attrs, tris)
    write_glb(path, attrs, tris)
    return m


def test_glb_missing_attribute(capsys, pkg):
    _rewrite_glb(pkg, lambda a, t: ({k: v for k, v in a.items() if k != "TANGENT"}, t))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.attribute"}


def test_glb_deformation_uv_missing(capsys, pkg):
    m = manifest(pkg)
    attrs, _, _ = read_glb(pkg / m["geometry"]["lods"][0])
    other = "TEXCOORD_1" if m["geometry"]["deformation_uv"] == "TEXCOORD_0" else "TEXCOORD_0"
    if other in attrs:   # an atlas package: drop TEXCOORD_1 from the glb instead
        _rewrite_glb(pkg, lambda a, t: ({k: v for k, v in a.items() if k != "TEXCOORD_1"}, t))
    else:
        m["geometry"]["deformation_uv"] = other
        save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.deformation_uv"}


def test_glb_counts(capsys, pkg):
    m = manifest(pkg)
    m["geometry"]["vertex_counts"][0] += 1
    m["geometry"]["triangle_counts"][0] -= 5
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.count"}
    assert sum(f["code"] == "glb.count" for f in doc["findings"]) == 2


def test_glb_fewer_triangles_than_manifest(capsys, pkg):
    _rewrite_glb(pkg, lambda a, t: (a, t[:-10]))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.count"}


def test_glb_truncated(capsys, pkg):
    m = manifest(pkg)
    path = pkg / m["geometry"]["lods"][0]
    path.write_bytes(path.read_bytes()[:1000])
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.invalid"}


def test_glb_bad_frame(capsys, pkg):
    def scale_normals(a, t):
        a = dict(a)
        a["NORMAL"] = a["NORMAL"].copy()
        a["NORMAL"][:7] *= 2.0
        return a, t
    _rewrite_glb(pkg, scale_normals)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.frame"}
    assert [f["count"] for f in doc["findings"] if f["code"] == "glb.frame"] == [7]


def test_glb_bounds(capsys, pkg):
    m = manifest(pkg)
    m["geometry"]["bounds"][4] += 1.0
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.bounds"}


# --- bake error ------------------------------------------------------------------------

def test_bake_error_above_bound(capsys, pkg):
    m = manifest(pkg)
    e = m["maps"][0]
    assert "bake_error_bound" in e
    e["bake_error"]["rel_max"] = e["bake_error_bound"]["rel_max"] * 1.5
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"bake.error_bound"}


def test_bake_uncovered_vertices(capsys, pkg):
    m = manifest(pkg)
    m["maps"][1]["bake_error"]["uncovered"] = 3
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"bake.uncovered"}


def _with_level_one(pkg):
    """The package with a second level (a copy of level 0) and every map's error on it."""
    m = manifest(pkg)
    g = m["geometry"]
    shutil.copy(pkg / g["lods"][0], pkg / "geometry" / "lod1.glb")
    g["lods"].append("geometry/lod1.glb")
    g["vertex_counts"].append(g["vertex_counts"][0])
    g["triangle_counts"].append(g["triangle_counts"][0])
    for e in m["maps"]:
        e["lod_errors"] = [{"lod": 1, "error": dict(e["bake_error"]), "bound": {"rel_rms": 0.02, "rel_max": 0.5}}]
    return m


def test_lod_error_is_gated_like_level_0(capsys, pkg):
    original = manifest(pkg)
    m = _with_level_one(pkg)
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 0, doc["findings"]
    m["maps"][0]["lod_errors"][0]["error"]["rel_max"] = 0.6
    m["maps"][1]["lod_errors"][0]["error"]["uncovered"] = 2
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"bake.lod_error_bound", "bake.lod_uncovered"}
    msg = next(f["message"] for f in doc["findings"] if f["code"] == "bake.lod_error_bound")
    assert "level of detail 1" in msg and "rel_max 0.6 > 0.5" in msg
    # a level the package does not have
    save_manifest(pkg, original)
    m = _with_level_one(pkg)
    m["maps"][0]["lod_errors"][0]["lod"] = 2
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"bake.lod_error_bound"}


def test_centroid_error_above_bound_warns(capsys, pkg):
    rep = json.loads((pkg / "report.json").read_text())
    r = rep["maps"][0]
    assert r["centroid_error"]["triangles"] > 0 and r["centroid_error_bound"] == {"rel_rms": 0.025, "rel_max": 1.0}
    r["centroid_error"]["rel_rms"] = 0.05
    (pkg / "report.json").write_text(json.dumps(rep))
    rc, doc = run_check(capsys, pkg)
    assert rc == 0
    warn = [f for f in doc["findings"] if f["code"] == "bake.between_vertices"]
    assert len(warn) == 1 and r["name"] in warn[0]["message"] and warn[0]["severity"] == "warning"


def test_family_of_every_code_is_known():
    for code in ("pkg.schema", "pkg.json", "pkg.missing_file", "pkg.path_escape", "exr.size", "exr.nan",
                 "map.region", "glb.count", "bake.error_bound", "tex.unreadable", "expr.unknown_map",
                 "bake.lod_error_bound", "bake.lod_uncovered", "bake.between_vertices"):
        assert family(code) in FAMILIES
    assert family("pkg.schema") == "schema" and family("pkg.path_escape") == "files"


# --- malformed manifests: findings, never a traceback -------------------------------------
MUTATIONS = {
    "maps_not_a_list": lambda m: m.update(maps="x"),
    "map_items_not_objects": lambda m: m.update(maps=[1, None]),
    "map_without_file": lambda m: m["maps"][0].pop("file"),
    "map_name_a_list": lambda m: m["maps"][0].update(name=["a"]),
    "geometry_a_list": lambda m: m.update(geometry=[]),
    "resolution_a_string": lambda m: m.update(map_resolution="512"),
    "region_floats": lambda m: m["maps"][0].update(region=[0.5, 0, 3, 3]),
    "bake_error_strings": lambda m: m["maps"][0]["bake_error"].update(rel_max="x", uncovered="2"),
    "textures_a_list": lambda m: m.update(textures=["a"]),
    "counts_strings": lambda m: m["geometry"].update(vertex_counts=["a"]),
    "bounds_strings": lambda m: m["geometry"].update(bounds=["a"] * 6),
    "manifest_a_list": None,
}


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_malformed_manifest(capsys, pkg, name):
    m = manifest(pkg)
    if MUTATIONS[name] is None:
        m = [1, 2]
    else:
        MUTATIONS[name](m)
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "pkg.schema" in error_codes(doc)


def test_malformed_expressions_and_report(capsys, pkg):
    (pkg / "expressions.json").write_text(json.dumps({"version": 1, "expressions": [{"name": "x", "weights": [1]}, 7]}))
    (pkg / "report.json").write_text(json.dumps({"version": 1, "findings": "none", "maps": [{"name": ["x"]}, 3]}))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"pkg.schema"}
    assert {f["where"]["file"] for f in doc["findings"] if f["code"] == "pkg.schema"} == {"expressions.json", "report.json"}


# --- the remaining codes -------------------------------------------------------------------

def test_duplicate_map_name(capsys, pkg):
    m = manifest(pkg)
    m["maps"][1]["name"] = m["maps"][0]["name"]
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    # the renamed map's own expression now names a map that is gone
    assert rc == 1 and error_codes(doc) == {"pkg.duplicate_name", "expr.unknown_map"}


def test_unreadable_texture(capsys, pkg):
    m = manifest(pkg)
    (pkg / m["textures"]["color"]).write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"tex.unreadable"}


def test_stray_map_file_is_a_warning(capsys, pkg):
    _, _, path = first_map(pkg)
    shutil.copy(path, pkg / "maps" / "leftover.exr")
    rc, doc = run_check(capsys, pkg)
    assert rc == 0 and "pkg.unreferenced" in {f["code"] for f in doc["findings"]}


def test_report_disagrees_with_manifest(capsys, pkg):
    m = manifest(pkg)
    rep = json.loads((pkg / m["report"]).read_text())
    rep["maps"][0]["bake_error"]["rms"] *= 3
    (pkg / m["report"]).write_text(json.dumps(rep))
    rc, doc = run_check(capsys, pkg)
    assert rc == 0 and "bake.report_mismatch" in {f["code"] for f in doc["findings"]}


def test_glb_nan_and_uv_range(capsys, pkg):
    m = manifest(pkg)
    duv = m["geometry"]["deformation_uv"]

    def spoil(a, t):
        a = {k: v.copy() for k, v in a.items()}
        a[duv][:4] = 1.5
        return a, t
    _rewrite_glb(pkg, spoil)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.uv_range"}

    path = pkg / m["geometry"]["lods"][0]
    # write_glb refuses NaN (as it should); patch the float in the BIN chunk directly
    data = bytearray(path.read_bytes())
    doc_json = json.loads(data[20:20 + int.from_bytes(data[12:16], "little")])
    acc = doc_json["accessors"][doc_json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    view = doc_json["bufferViews"][acc["bufferView"]]
    bin_start = 20 + int.from_bytes(data[12:16], "little") + 8
    off = bin_start + view.get("byteOffset", 0) + acc.get("byteOffset", 0) + 3 * 12
    data[off:off + 4] = np.array([np.nan], "<f4").tobytes()
    path.write_bytes(bytes(data))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "glb.nan" in error_codes(doc)


def test_exr_data_window(capsys, pkg):
    import OpenEXR
    _, e, path = first_map(pkg)
    p = read_planes(path)
    h, w = p["R"].shape
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "dataWindow": (np.array([0, 0], np.int32), np.array([w - 1, h - 1], np.int32)),
              "displayWindow": (np.array([0, 0], np.int32), np.array([w, h], np.int32))}
    OpenEXR.File(header, p).write(str(path))
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and "exr.window" in error_codes(doc)


def test_exr_tiled(capsys, pkg):
    import OpenEXR
    _, e, path = first_map(pkg)
    p = read_planes(path)
    try:
        tiles = OpenEXR.TileDescription()
        tiles.xSize, tiles.ySize, tiles.mode = 32, 32, OpenEXR.ONE_LEVEL
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.tiledimage, "tiles": tiles}
        OpenEXR.File(header, p).write(str(path))
    except Exception as ex:   # the binding may not write tiles
        pytest.skip(f"OpenEXR binding cannot write a tiled file here: {ex}")
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"exr.layout"}


def test_every_level_of_detail_is_checked(capsys, pkg):
    m = _with_level_one(pkg)
    g = m["geometry"]
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 0, doc["findings"]
    g["vertex_counts"][1] -= 100
    save_manifest(pkg, m)
    rc, doc = run_check(capsys, pkg)
    assert rc == 1 and error_codes(doc) == {"glb.count"}
    assert [f["where"]["file"] for f in doc["findings"] if f["code"] == "glb.count"] == ["geometry/lod1.glb"]
