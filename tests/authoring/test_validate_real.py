"""`validate` on the real meshes in ../shared/data: the findings their SOURCE.md facts predict."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.face_region import find_face_region
from facelib_bake.mesh.findings import validate_mesh
from facelib_bake.mesh.load import load_mesh
from facelib_bake.package.schema import schema_errors

pytestmark = pytest.mark.shared_data


@pytest.fixture(scope="session")
def ict(ict_dir):
    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    return mesh, validate_mesh(mesh, map_size=512)


@pytest.fixture(scope="session")
def lps_auto(lps_dir):
    mesh = load_mesh(lps_dir / "LeePerrySmith.glb")
    return mesh, validate_mesh(mesh, map_size=512)


@pytest.fixture(scope="session")
def lps_obj(lps_dir):
    mesh = load_mesh(lps_dir / "LeePerrySmith.glb", uv_convention="obj")
    return mesh, validate_mesh(mesh, map_size=512)


def one(findings, code):
    got = [f for f in findings if f.code == code]
    assert len(got) == 1, (code, [f.code for f in findings])
    return got[0]


def test_ict_bakes_but_its_uvs_cannot_serve(ict):
    mesh, f = ict
    assert not f.errors, [x.human() for x in f.errors]   # the baker works around all of it
    tiles = one(f, "uv.multi_tile")
    for part in ("M_BackHead", "M_GumsTongue", "M_Teeth", "M_EyeLashes", "M_LacrimalFluid"):
        assert part in tiles.message
    assert "M_Face" not in tiles.message.split(". A deformation")[0]
    between = [x for x in f if x.code == "uv.overlap" and "other parts" in x.message]
    assert len(between) == 1 and "TEXCOORD_1" in between[0].fix
    for part in ("M_Face", "M_ScleraLeft", "M_ScleraRight", "M_IrisLeft"):
        assert part in between[0].part
    assert "uv.mirrored_convention" not in f.codes()
    mirrored = one(f, "uv.mirrored_chart")
    assert "M_Teeth" in mirrored.part


def test_ict_openings_and_lashes(ict):
    mesh, f = ict
    assert "face.no_eye_holes" not in f.codes() and "face.no_mouth_hole" not in f.codes()
    region = find_face_region(mesh)
    assert mesh.parts[region.skin_part] == "M_Face" and region.how == "openings"
    assert [len(l) for l in region.eyes] == [42, 42] and len(region.mouth) == 74
    right, left = (mesh.positions[l].mean(0) for l in region.eyes)
    assert right[0] < 0 < left[0] and 6.0 < np.linalg.norm(left - right) < 6.8    # 6.39 cm between eyeballs
    assert mesh.positions[region.mouth][:, 1].mean() < right[1]
    coincident = one(f, "mesh.coincident_vertices")
    assert coincident.severity == "info" and "M_EyeLashes" in coincident.part
    assert coincident.count >= 468          # the lash roots and strips, and the face/back-of-head border
    assert "uv.seam_in_face" not in f.codes()  # M_Face is one chart over the face


def test_ict_texel_conflicts_in_the_eyelid_slits(ict):
    mesh, f = ict
    tc = one(f, "uv.texel_conflict")
    assert tc.part.split(",")[0] == "M_Face"
    region = find_face_region(mesh)
    eyes = mesh.positions[np.concatenate(region.eyes)]
    # the eyelid slits and the lips are named, and their pairs come first in `where`
    at_eyes = int(tc.message.split(" at the eye openings")[0].rsplit("(", 1)[1])
    at_mouth = int(tc.message.split(" at the mouth opening")[0].rsplit(" ", 1)[1])
    assert at_eyes >= 4 and at_mouth >= 1
    n = min(at_eyes + at_mouth, 25)
    pairs = np.array(tc.vertices[: 2 * n]).reshape(-1, 2)
    mouth = mesh.positions[region.mouth]
    de = np.linalg.norm(mesh.positions[pairs.ravel()][:, None] - eyes[None], axis=2).min(1).reshape(-1, 2)
    dm = np.linalg.norm(mesh.positions[pairs.ravel()][:, None] - mouth[None], axis=2).min(1).reshape(-1, 2)
    lim = 0.1 * region.eye_distance
    assert ((de < lim).all(1) | (dm < lim).all(1)).all()
    lids = pairs[(de < lim).all(1)]
    assert len(lids) >= 4
    # upper and lower lid: some pair straddles the slit (one above, one below the eye's centre line)
    centre_y = eyes[:, 1].mean()
    above = mesh.positions[lids, 1] > centre_y
    assert (above[:, 0] != above[:, 1]).any()


def test_lps_auto_notices_the_uv_convention(lps_auto):
    mesh, f = lps_auto
    m = one(f, "uv.mirrored_convention")
    assert m.severity == "error" and "--uv-convention obj" in m.fix
    share = int(m.message.split("%")[0])
    assert 95 <= share <= 97                # SOURCE.md: 96% of the triangles flip
    assert f.exit_code() == 1


def test_lps_obj_convention(lps_obj):
    mesh, f = lps_obj
    assert "uv.mirrored_convention" not in f.codes() and not f.errors
    assert one(f, "uv.zero_area").count == 12
    assert one(f, "uv.mirrored_chart").count == 662
    assert {"face.no_eye_holes", "face.no_mouth_hole"} <= f.codes()
    # its UV islands around the eyes and the mouth cut through the face
    seams = one(f, "uv.seam_in_face")
    assert seams.count > 50
    # the eye islands are squeezed to a point in UV: hundreds of conflicting vertices
    assert one(f, "uv.texel_conflict").count > 1000
    assert "mesh.coincident_vertices" not in f.codes()   # 9,279 render vertices weld to 8,844


def test_cli_json_on_real_meshes(lps_dir, capsys):
    rc = main(["validate", str(lps_dir / "LeePerrySmith.glb"), "--json", "--uv-convention", "obj"])
    out = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out)
    assert schema_errors(doc, "report") == []
    rc = main(["validate", str(lps_dir / "LeePerrySmith.glb")])
    assert rc == 1
