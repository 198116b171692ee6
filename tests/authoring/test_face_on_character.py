"""Issue 10: the face is found on a whole character (the default face on a body of tubes with
arms and legs, in decimetres, a helper tube beside the head and a hidden one in the torso, no
.mtl: meshkit.character), and a body with no face is a clear error naming what was found."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.face_openings import find_face_openings
from facelib_bake.mesh.load import load_mesh
from facelib_bake.muscles.landmarks import find_landmarks
from meshkit import character


@pytest.fixture(scope="module")
def body(demo_face_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("character")
    return character(demo_face_dir / "neutral.obj", d / "character.obj")


def test_openings_on_the_character_are_the_face(body, demo_face_dir):
    mesh = load_mesh(body)
    assert {"skin", "body", "helper", "hidden"} <= set(mesh.parts)
    face = find_face_openings(mesh)
    head = find_face_openings(load_mesh(demo_face_dir / "neutral.obj"))
    assert face.eyes and face.mouth is not None and face.candidates >= 14
    assert {mesh.parts[o.part] for o in face.eyes + [face.mouth]} == {"skin"}
    for a, b in zip(face.eyes + [face.mouth], head.eyes + [head.mouth]):
        assert np.allclose(a.centre, 0.1 * b.centre, atol=1e-6)      # the head's own openings, in dm
    # in decimetres the eyes are a face's 63 mm apart; the same mesh read as millimetres is no face
    assert find_face_openings(mesh, "dm").eyes
    none = find_face_openings(mesh, "mm")
    assert not none.eyes and "40-90 mm" in none.why


def test_validate_reports_the_face_not_the_arms(body):
    from facelib_bake.mesh.findings import validate_mesh
    f = {x.code: x for x in validate_mesh(load_mesh(body))}
    assert "mesh.mtl_missing" in f and f["mesh.mtl_missing"].severity == "warning"
    msg = f["face.openings"].message
    assert "(skin)" in msg and "0.63" in msg, msg


def test_muscles_place_on_the_character(body, demo_face_dir, tmp_path):
    rig = tmp_path / "rig.json"
    assert main(["muscles", str(body), "--out", str(rig)]) == 0
    doc = json.loads(rig.read_text())
    assert doc["skin_parts"] == ["skin"]
    lm_body = find_landmarks(load_mesh(body))
    lm_head = find_landmarks(load_mesh(demo_face_dir / "neutral.obj"))
    iod = doc["frame"]["iod"]
    assert 0.6 < iod < 0.67
    for k in lm_head:
        assert np.linalg.norm(lm_body[k] - 0.1 * lm_head[k]) < 0.02 * iod, k


def test_body_without_a_face_is_a_clear_error(demo_face_dir, tmp_path, capsys):
    obj = character(demo_face_dir / "neutral.obj", tmp_path / "noface.obj", face=False)
    out = tmp_path / "rig.json"
    assert main(["muscles", str(obj), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no face found" in err and "openings found" in err and "--landmarks" in err
    assert not out.exists()
