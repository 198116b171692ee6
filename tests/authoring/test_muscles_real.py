"""Muscles on real faces: ICT-FaceKit (similarity to the artist's blend shapes, left/right
mirror), Lee Perry-Smith (landmark file), and baking the default face with its muscles."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.load import load_mesh
from facelib_bake.muscles import compare
from facelib_bake.muscles.fields import muscle_fields, rig_skin
from facelib_bake.muscles.landmarks import read_landmarks
from facelib_bake.muscles.place import place
from facelib_bake.muscles.template import load_template
from facelib_bake.package.schema import schema_errors

DATA = Path(__file__).resolve().parents[1] / "data"
MIRROR_TOL_IOD = 0.02    # placed L points vs mirrored R points, on ICT-FaceKit (0.02 IOD = 1.3 mm)


@pytest.fixture(scope="session")
def ict(ict_dir):
    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    rig = place(mesh, load_template(), read_landmarks(ict_dir / "vertex_indices.json", mesh), "ict")
    skin = rig_skin(mesh, rig)
    return ict_dir, mesh, rig, skin, muscle_fields(skin, rig)


def test_ict_required_aus_match_blend_shapes(ict):
    ict_dir, mesh, rig, skin, fields = ict
    shapes, rows = {}, []
    for au, muscles, shape in compare.expand():
        if au.rstrip("RL") not in compare.REQUIRED:
            continue
        if shape not in shapes:
            shapes[shape] = (load_mesh(ict_dir / f"{shape}.obj").positions - mesh.positions)[skin.rep]
        cos, k, n = compare.similarity([fields[m] for m in muscles], shapes[shape])
        rows.append((au, shape, cos, n))
    print("\n".join(f"{a:6} {s:16} {c:.3f} ({n} positions)" for a, s, c, n in rows))
    assert {r[0] for r in rows} >= {"AU1R", "AU1L", "AU2R", "AU2L", "AU4R", "AU4L", "AU12R", "AU12L", "AU15R", "AU15L", "AU26"}
    low = [r for r in rows if r[2] < 0.7]
    assert not low, low


def test_surface_landmarks_on_ict(ict):
    # nose tip and chin found from the surface, given ICT's eye and mouth landmarks, land on
    # ICT's own (the brows are placed at ICT-measured heights, so ICT cannot validate those)
    from facelib_bake.muscles.auto_landmarks import complete_from_surface
    from facelib_bake.muscles.frame import FaceFrame
    ict_dir, mesh, rig, _, _ = ict
    lm = {int(k): np.array(v) for k, v in rig["landmarks"]["points"].items()}
    base = {k: v for k, v in lm.items() if 36 <= k <= 47 or 60 <= k <= 67 or k in (48, 54)}
    got = complete_from_surface(mesh, base, rig["skin_parts"])
    iod = FaceFrame.from_json(rig["frame"]).iod
    for k in (30, 8):
        assert np.linalg.norm(got[k] - lm[k]) < 0.05 * iod, k


def test_similarity_can_fail():
    # the measure is not trivially high: a field pointing the other way scores -1, an unrelated one ~0
    rng = np.random.default_rng(0)
    b = rng.normal(size=(200, 3))
    assert compare.similarity([b], b)[0] > 0.999
    assert compare.similarity([-b], b)[0] == 0.0         # k >= 0: the best fit is k = 0
    assert abs(compare.similarity([rng.normal(size=(200, 3))], b)[0]) < 0.2


def test_ict_rig_is_symmetric(ict):
    _, _, rig, _, fields = ict
    err = compare.mirror_error(rig)
    assert len(err) >= 15
    worst = max(err, key=err.get)
    assert err[worst] < MIRROR_TOL_IOD, (worst, err[worst])
    assert schema_errors(rig, "muscles") == []


def test_lee_perry_smith_places_with_landmark_file(lps_dir, tmp_path):
    out = tmp_path / "lps.json"
    rc = main(["muscles", str(lps_dir / "LeePerrySmith.glb"), "--uv-convention", "obj",
               "--landmarks", str(DATA / "lee-perry-smith.landmarks.json"), "--out", str(out)])
    assert rc == 0
    rig = json.loads(out.read_text())
    assert schema_errors(rig, "muscles") == []
    assert len(rig["muscles"]) == len(load_template()["muscles"])
    # same template, sensible placement: the zygomaticus pulls the mouth corner up and out
    from facelib_bake.muscles.frame import FaceFrame
    fr = FaceFrame.from_json(rig["frame"])
    z = next(m for m in rig["muscles"] if m["name"] == "zygomaticus_major_R")["geometry"]
    pull = fr.to_frame(z["attachment"]) - fr.to_frame(z["insertion"])
    assert pull[1] > 0 and pull[0] < 0


def test_bake_default_face_with_muscles(tmp_path):
    face = tmp_path / "face"
    assert main(["demo-face", "--out", str(face)]) == 0
    rig = tmp_path / "muscles.json"
    assert main(["muscles", str(face / "neutral.obj"), "--out", str(rig)]) == 0
    pkg = tmp_path / "demo.facepkg"
    assert main(["bake", str(face / "neutral.obj"), "--muscles", str(rig), "--out", str(pkg), "--map-size", "128", "-q"]) == 0
    manifest = json.loads((pkg / "package.json").read_text())
    maps = {m["name"]: m for m in manifest["maps"]}
    placed = json.loads(rig.read_text())["muscles"]
    for m in placed:
        e = maps[m["name"]]
        assert e["source"] == "muscle" and e["facs"] == m["facs"] and e["arkit"] == m["arkit"] and e["arkit"]
        assert e["max_displacement"] > 0 and (pkg / e["file"]).is_file()
    assert manifest.get("muscles") and (pkg / manifest["muscles"]).is_file()


FIELD_MIRROR_TOL = 0.05   # RMS over the zone, relative to the muscle's peak displacement


def test_ict_fields_mirror(ict):
    _, _, rig, skin, fields = ict
    err = compare.field_mirror_error(skin, rig, fields)
    worst = max(err, key=err.get)
    assert err[worst] < FIELD_MIRROR_TOL, (worst, err[worst])


def test_ict_jaw_carries_lower_teeth_only(ict):
    ict_dir, mesh, rig, skin, fields = ict
    d = fields["jaw_drop"]
    b = (load_mesh(ict_dir / "jawOpen.obj").positions - mesh.positions)[skin.rep]
    teeth = ~skin.is_skin
    moved_ours = np.linalg.norm(d[teeth], axis=1) > 1e-9
    moved_ict = np.linalg.norm(b[teeth], axis=1) > 1e-3
    assert moved_ours.any() and (moved_ours == moved_ict).mean() > 0.95
    # every tooth (a small rigid piece) moves whole or not at all, exactly as ICT's jawOpen moves it
    for c in np.unique(skin.comp[teeth]):
        s = skin.comp == c
        if s.sum() < 500:
            ours = np.linalg.norm(d[s], axis=1) > 1e-9
            assert ours.all() or not ours.any()
            assert ours.all() == (np.linalg.norm(b[s], axis=1) > 1e-3).all()
