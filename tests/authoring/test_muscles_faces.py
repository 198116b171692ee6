"""Issue 10: the muscles hold on faces the template was not tuned on, and on meshes that lost
their material names.

ICT-FaceKit's neutral (copied without its .mtl) and two identity-like variants of it (face
width, jaw width and depth, nose and lip size warped by 10-15%), each with ICT's own expression
deltas as the truth, measured over every vertex the shape moves > 10% of its largest
displacement (muscles/holds.py; scripts/muscle_variants.py prints the full table).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.load import load_mesh
from facelib_bake.muscles import compare, holds
from facelib_bake.muscles.variants import random_variants

N_VARIANTS = 2
READBACK_FACE = "variant1"   # baked at 256² and read back from the package
READBACK_SIZE = 256
PACKAGE_LID_GAP_MM = 1.5     # at 256² (the fields themselves: holds.LID_GAP_MM = 0.5)


@pytest.fixture(scope="session")
def faces(ict_dir, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faces")
    res = holds.evaluate(ict_dir, N_VARIANTS, seed=10, package_size=READBACK_SIZE, workdir=tmp,
                         package_faces={READBACK_FACE})
    print("\n" + holds.table(res))
    return tmp, res


def test_variants_are_other_faces():
    for v in random_variants(N_VARIANTS, seed=10):
        f = np.abs([v.face_width, v.jaw_width, v.nose, v.lips])
        assert ((f >= 0.10) & (f <= 0.15)).all() and 0.10 <= abs(v.jaw_depth) <= 0.15


def test_muscles_hold_on_ict_and_its_variants(faces):
    _, res = faces
    assert [r["face"] for r in res] == ["ict"] + [f"variant{i + 1}" for i in range(N_VARIANTS)]
    for r in res:
        bounded = {row["au"].rstrip("RL") for row in r["fields"]} & set(holds.BOUNDS)
        assert bounded == set(holds.BOUNDS), r["face"]
        assert len(r["lid_gap_mm"]) == 2
        bad = [f for f in r["failures"] if not f.startswith("package")]
        assert not bad, (r["face"], bad)


def test_maps_read_back_from_the_package_hold(faces):
    _, res = faces
    r = next(r for r in res if r["face"] == READBACK_FACE)
    assert r["package_size"] == READBACK_SIZE
    bad = [f for f in r["failures"] if f.startswith("package ")]
    assert not bad, bad
    # the lids close in the maps too, up to the bake's own error at the lid slit (at 256² about
    # 1 mm; the 256² map accuracy is the other half of issue 10)
    assert max(r["package_lid_gap_mm"].values()) < PACKAGE_LID_GAP_MM, r["package_lid_gap_mm"]
    # the maps say what the fields say
    for a, b in zip(r["fields"], r["package"]):
        assert abs(a["cosine"] - b["cosine"]) < 0.02, (a, b)


def test_lid_gap_can_fail(faces, ict_dir):
    # no motion leaves the eye open: the gap is the opening's height (about 1 cm on ICT)
    tmp, _ = faces
    from facelib_bake.muscles.fields import rig_skin
    from facelib_bake.muscles.landmarks import read_landmarks
    from facelib_bake.muscles.place import place
    from facelib_bake.muscles.template import load_template
    mesh = load_mesh(tmp / "ict" / "generic_neutral_mesh.obj")
    lm = read_landmarks(ict_dir / "vertex_indices.json", mesh)
    skin = rig_skin(mesh, place(mesh, load_template(), lm, "ict"))
    still = {n: np.zeros_like(mesh.positions) for n in holds.BLINK}
    gaps = holds.lid_gaps(skin, lm, still, mesh.positions)
    assert all(5.0 < g < 15.0 for g in gaps.values()), gaps


def test_obj_without_mtl_keeps_its_part_names(faces, ict_dir):
    tmp, res = faces
    obj = tmp / "ict" / "generic_neutral_mesh.obj"
    assert not list(obj.parent.glob("*.mtl"))
    mesh = load_mesh(obj)
    assert mesh.parts == load_mesh(ict_dir / "generic_neutral_mesh.obj").parts
    assert {"M_Teeth", "M_GumsTongue"} <= set(mesh.parts)
    from facelib_bake.mesh.findings import validate_mesh
    f = [x for x in validate_mesh(mesh) if x.code == "mesh.mtl_missing"]
    assert f and f[0].severity == "warning" and "ICTFaceModelMaterial.mtl" in f[0].message
    jaw = {r["au"]: r["cosine"] for r in res[0]["fields"] if r["au"] in ("AU26", "AU27")}
    assert min(jaw.values()) >= 0.85, jaw


def test_mesh_without_parts_finds_teeth_and_tongue(ict_dir, tmp_path):
    # no usemtl at all: one part; the teeth and the gums/tongue are the pieces behind the lips
    src = (ict_dir / "generic_neutral_mesh.obj").read_text().splitlines(keepends=True)
    obj = tmp_path / "generic_neutral_mesh.obj"
    obj.write_text("".join(line for line in src if not line.startswith(("usemtl", "mtllib"))))
    res = holds.measure_face("noparts", obj, ict_dir, rows=[("AU27", ["jaw_stretch"], "jawOpen")])
    assert res["fields"][0]["cosine"] >= 0.85, res["fields"]
    ref = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    vp = ref.vertex_part()
    inside = np.isin(vp, [ref.parts.index("M_Teeth"), ref.parts.index("M_GumsTongue")])
    found = res["rigid_positions"]
    from scipy.spatial import cKDTree
    d, _ = cKDTree(found).query(ref.positions[inside])
    assert (d < 1e-6).mean() > 0.99          # every tooth and the tongue are found ...
    d, i = cKDTree(ref.positions).query(found)
    assert inside[i].mean() > 0.99           # ... and nothing else


def test_parts_option_names_the_jaw_parts(faces, ict_dir, tmp_path):
    tmp, _ = faces
    obj = tmp / "ict" / "generic_neutral_mesh.obj"
    rig = tmp_path / "rig.json"
    lm = ["--landmarks", str(ict_dir / "vertex_indices.json")]
    assert main(["muscles", str(obj), "--out", str(rig), "--parts", "jaw=M_Teeth", *lm]) == 0
    doc = json.loads(rig.read_text())
    assert doc["jaw_parts"] == ["M_Teeth"]
    assert main(["muscles", str(obj), "--out", str(tmp_path / "bad.json"), "--parts", "jaw=M_Nope", *lm]) == 2
    assert not (tmp_path / "bad.json").exists()
