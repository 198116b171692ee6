"""The model's scale in mm (facelib_bake/scale.py): estimated from the inter-ocular distance
for 'unit' meshes, recorded in the manifest's `scale`, which the schema checks."""
import copy
import json

import pytest

from facelib_bake.package.schema import schema_errors
from facelib_bake.scale import INTEROCULAR_MM, MM_PER_UNIT, estimate_scale


def test_ict_estimate_matches_its_centimetres(ict_dir):
    """ICT-FaceKit is in cm: the estimate from its eye openings must say ~10 mm per unit."""
    from facelib_bake.mesh.load import load_mesh
    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    s = estimate_scale(mesh)
    assert s is not None and "eye openings" in s["source"]
    assert abs(s["mm_per_unit"] / MM_PER_UNIT["cm"] - 1.0) < 0.05, s


def test_rig_iod_wins_and_scales_inversely(ict_dir):
    from facelib_bake.mesh.load import load_mesh
    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    s = estimate_scale(mesh, {"frame": {"iod": 2.0}})
    assert s["mm_per_unit"] == pytest.approx(INTEROCULAR_MM / 2.0) and "landmark" in s["source"]


def test_manifest_scale_schema(demo_package):
    man = json.loads((demo_package / "package.json").read_text())
    assert "scale" not in man or man["units"] == "unit"
    ok = copy.deepcopy(man)
    ok["units"] = "unit"
    ok["scale"] = {"mm_per_unit": 47.9, "source": "estimated"}
    assert schema_errors(ok, "package") == []
    for bad in ({"mm_per_unit": 0, "source": "x"}, {"mm_per_unit": 1.0}, {"mm_per_unit": 1.0, "source": "x", "y": 1}):
        doc = copy.deepcopy(ok)
        doc["scale"] = bad
        assert schema_errors(doc, "package"), bad
    dm = copy.deepcopy(man)
    dm["units"] = "dm"   # MakeHuman exports decimetres
    assert schema_errors(dm, "package") == []
