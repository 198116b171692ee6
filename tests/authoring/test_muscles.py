"""Muscles: Waters' equations against hand-computed values, the other field types, placement
on the default face (automatic landmarks), each vertex displaced once, bad input."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.errors import FaceLibError
from facelib_bake.mesh.load import load_mesh
from facelib_bake.muscles import linear, sheet, sphincter
from facelib_bake.muscles.fields import muscle_fields, muscle_sources, rig_skin
from facelib_bake.muscles.frame import FaceFrame
from facelib_bake.muscles.landmarks import find_landmarks, read_landmarks
from facelib_bake.muscles.place import place
from facelib_bake.muscles.rotate import rotate
from facelib_bake.muscles.template import DEFAULT_TEMPLATE, load_template
from facelib_bake.package.schema import schema_errors

S2 = np.sqrt(0.5)


# ---- Waters eq. 4-5 (π/2-scaled, toward the attachment), values worked out by hand
def test_waters_radial_factor_by_hand():
    # Rs = 1, Rf = 2: r(0) = cos(π/2) = 0, r(0.5) = cos(π/4), r(1) = 1, r(1.5) = cos(π/4), r(2) = 0, r(2.1) = 0
    r = linear.radial_factor(np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.1]), 1.0, 2.0)
    assert np.allclose(r, [0.0, S2, 1.0, S2, 0.0, 0.0], atol=1e-12)


def test_waters_angular_factor_by_hand():
    zone = np.radians(45)
    a = linear.angular_factor(np.radians([0.0, 30.0, 45.0, 50.0]), zone)
    assert np.allclose(a, [1.0, 0.5, 0.0, 0.0], atol=1e-12)   # cos(30/45·90°) = cos 60° = 0.5


def test_waters_displacement_by_hand():
    v1, v2, k = [0, 0, 0], [1, 0, 0], 0.1
    c30, s30 = np.cos(np.radians(30)), np.sin(np.radians(30))
    P = np.array([[0.5, 0, 0],            # on the axis, D = 0.5 < Rs: r = cos(π/4), A = 1
                  [1.0, 0, 0],            # at Rs: full k
                  [1.5 * c30, 1.5 * s30, 0],   # D = 1.5, α = 30°: r = cos(π/4), A = 0.5
                  [0, 0, 0],              # the attachment itself
                  [np.cos(np.radians(50)), np.sin(np.radians(50)), 0],   # outside the 45° zone
                  [2.1, 0, 0]])           # beyond Rf
    d = linear.waters_linear(P, v1, v2, 1.0, 2.0, np.radians(45), k)
    want = np.array([[-0.1 * S2, 0, 0], [-0.1, 0, 0], [-0.1 * S2 * 0.5 * c30, -0.1 * S2 * 0.5 * s30, 0],
                     [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    assert np.allclose(d, want, atol=1e-12)
    # toward the attachment: every moved point gets closer to v1
    moved = np.linalg.norm(d, axis=1) > 0
    assert (np.linalg.norm(P[moved] + d[moved], axis=1) < np.linalg.norm(P[moved], axis=1)).all()


def test_waters_field_is_continuous_at_zone_edge_and_rf():
    zone = np.radians(40)
    ang = np.radians([39.999, 40.001])
    P = np.stack([np.cos(ang), np.sin(ang), [0, 0]], axis=1)
    d = linear.waters_linear(P, [0, 0, 0], [1, 0, 0], 1.0, 2.0, zone, 1.0)
    assert np.abs(d).max() < 1e-3
    d = linear.waters_linear(np.array([[1.9999, 0, 0], [2.0001, 0, 0]]), [0, 0, 0], [1, 0, 0], 1.0, 2.0, zone, 1.0)
    assert np.abs(d).max() < 1e-3


def _identity_frame():
    return FaceFrame(np.zeros(3), np.eye(3), 1.0)


def test_sphincter_by_hand():
    g = {"centre": np.zeros(3), "semi_axes": [2.0, 1.0], "inner": 0.0, "gain": [1.0, 1.0, 0.0], "depth": 1.0}
    P = np.array([[1.0, 0, 0], [0, 0.5, 0], [3.0, 0, 0]])
    N = np.tile([0, 0, 1.0], (3, 1))
    d = sphincter.field(P, N, g, _identity_frame(), 0.1)
    # ρ = 0.5 for both: f = cos(π/4); toward the centre; outside the ellipse nothing
    assert np.allclose(d, [[-0.1 * S2, 0, 0], [0, -0.1 * S2, 0], [0, 0, 0]], atol=1e-12)


def test_sheet_by_hand():
    g = {"insertion": np.zeros(3), "direction": np.array([0, 1.0, 0]), "length": 1.0, "half_width": 1.0,
         "taper": 0.5, "depth": 1.0}
    P = np.array([[0, 0, 0], [0, 0.5, 0], [0.5, 0.5, 0], [0, -0.25, 0], [0, 1.0, 0], [2.0, 0, 0]])
    N = np.tile([0, 0, 1.0], (len(P), 1))
    d = sheet.field(P, N, g, _identity_frame(), 0.1)
    # s = 1 at the brow (f = 1), s = 0.5 (f = sin(π/4)), across 0.5 (g = cos(π/4)), below the brow
    # by half the taper (f = cos(π/4)), at the fixed edge (f = 0), outside the band (g = 0)
    assert np.allclose(d[:, 1], [0.1, 0.1 * S2, 0.1 * 0.5, 0.1 * S2, 0.0, 0.0], atol=1e-12)
    assert np.allclose(d[:, [0, 2]], 0)


def test_rotation_turns_front_down():
    out = rotate(np.array([[0, 0, 1.0]]), np.zeros(3), np.array([1.0, 0, 0]), np.radians([90.0]))
    assert np.allclose(out, [[0, -1, 0]], atol=1e-12)


# ---- the default face: automatic landmarks, placement, fields
@pytest.fixture(scope="session")
def demo_face(demo_face_dir):
    return demo_face_dir     # conftest.py: `facelib-bake demo-face` once per session


@pytest.fixture(scope="session")
def demo_rig(demo_face):
    mesh = load_mesh(demo_face / "neutral.obj")
    rig = place(mesh, load_template(), find_landmarks(mesh), "auto")
    return mesh, rig


def test_template_covers_required_aus_both_sides():
    t = load_template()
    aus = {a for m in t["muscles"] for a in m["facs"]}
    need = {f"AU{n}" for n in (1, 2, 4, 5, 6, 7, 9, 10, 12, 13, 14, 15, 16, 17, 18, 20, 22, 23, 24, 25, 26, 27, 45)}
    assert need <= aus
    for m in t["muscles"]:
        assert m["muscle"] and m["arkit"] and m["type"] in ("linear", "sheet", "sphincter", "lid", "jaw")
    names = {m["name"] for m in t["muscles"]}
    for m in t["muscles"]:
        if m["side"] == "R":
            assert m["name"][:-2] + "_L" in names


def test_auto_landmarks_on_default_face(demo_rig):
    mesh, rig = demo_rig
    pts = {int(k): np.array(v) for k, v in rig["landmarks"]["points"].items()}
    fr = FaceFrame.from_json(rig["frame"])
    q = {k: fr.to_frame(p) for k, p in pts.items()}
    # the default face's eyes are 6.3 cm apart (demo_face.EYE_X = 3.15)
    assert abs(rig["frame"]["iod"] - 6.3) < 0.3
    assert q[36][0] < q[39][0] < 0 < q[42][0] < q[45][0]          # right eye on -x, corners ordered
    assert q[37][1] > q[41][1] and q[44][1] > q[46][1]             # upper lid above lower
    assert q[62][1] < q[30][1] < 0 and q[8][1] < q[66][1]          # nose between eyes and mouth, chin below
    assert q[30][2] > q[62][2]                                     # the nose tip sticks out
    assert q[19][1] > q[37][1]                                     # brows above the eyes
    assert schema_errors(rig, "muscles") == []
    # against the generator's own geometry (demo_face: eye and mouth openings, cm)
    from facelib_bake import demo_face as df
    assert np.allclose([pts[36][0], pts[39][0]], [-df.EYE_X - df.EYE_A, -df.EYE_X + df.EYE_A], atol=0.15)
    assert np.allclose([pts[42][0], pts[45][0]], [df.EYE_X - df.EYE_A, df.EYE_X + df.EYE_A], atol=0.15)
    assert np.allclose([pts[60][0], pts[64][0]], [-df.MOUTH_A, df.MOUTH_A], atol=0.15)
    assert abs(0.5 * (pts[62][1] + pts[66][1]) - df.MOUTH_Y) < 0.15


def test_each_vertex_displaced_once(demo_rig):
    mesh, rig = demo_rig
    src = {n: d for n, d, _ in muscle_sources(mesh, rig)}
    # seam-split copies of one position move together
    order = np.argsort(mesh.weld, kind="stable")
    w = mesh.weld[order]
    same = w[1:] == w[:-1]
    assert same.any(), "the default face should have seam-split vertices"
    for d in src.values():
        assert np.array_equal(d[order][1:][same], d[order][:-1][same])
    # the baked source is exactly Waters' field at each vertex (not summed per polygon corner)
    m = next(m for m in rig["muscles"] if m["name"] == "zygomaticus_major_R")
    g = m["geometry"]
    skin = rig_skin(mesh, rig)
    want = linear.waters_linear(mesh.positions, g["attachment"], g["insertion"], g["rs"], g["rf"],
                                np.radians(g["zone_deg"]), m["strength"])
    want[~np.isin(np.array(mesh.parts + ["-"], dtype=object)[mesh.vertex_part()], skin.parts)] = 0
    assert np.allclose(src["zygomaticus_major_R"], want, atol=1e-12)
    assert np.abs(want).max() > 0


def test_every_muscle_moves_the_default_face(demo_rig):
    mesh, rig = demo_rig
    for name, d, meta in muscle_sources(mesh, rig):
        assert np.abs(d).max() > 0, name
        assert meta["source"] == "muscle" and meta["facs"] and meta["arkit"]


def test_cli_writes_rig_and_picture(demo_face, tmp_path):
    out, pic = tmp_path / "m.json", tmp_path / "m.png"
    assert main(["muscles", str(demo_face / "neutral.obj"), "--out", str(out), "--picture", str(pic)]) == 0
    rig = json.loads(out.read_text())
    assert schema_errors(rig, "muscles") == [] and len(rig["muscles"]) == len(load_template()["muscles"])
    from PIL import Image
    im = np.asarray(Image.open(pic).convert("RGB")).astype(int)
    assert im.shape[0] > 300 and im.std() > 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.png"]   # no temporary left


# ---- bad input: a clear error with a code, nothing written
def _fails(argv, tmp_path, capsys, *words):
    out = tmp_path / "out.json"
    rc = main(argv + ["--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert not out.exists() and not any(tmp_path.glob("*.tmp*"))
    for w in words:
        assert w in err, err
    assert "Traceback" not in err


def test_landmarks_wrong_count(demo_face, tmp_path, capsys):
    f = tmp_path / "lm.json"
    f.write_text(json.dumps(list(range(67))))
    _fails(["muscles", str(demo_face / "neutral.obj"), "--landmarks", str(f)], tmp_path, capsys, "67 landmarks", "68")
    with pytest.raises(FaceLibError) as e:
        read_landmarks(f, load_mesh(demo_face / "neutral.obj"))
    assert e.value.code == "landmarks.count"


def test_landmarks_out_of_range(demo_face, tmp_path, capsys):
    f = tmp_path / "lm.json"
    f.write_text(json.dumps([0] * 67 + [10 ** 7]))
    _fails(["muscles", str(demo_face / "neutral.obj"), "--landmarks", str(f)], tmp_path, capsys, "landmark 67", "outside")
    with pytest.raises(FaceLibError) as e:
        read_landmarks(f, load_mesh(demo_face / "neutral.obj"))
    assert e.value.code == "landmarks.index"


def test_template_failing_schema(demo_face, tmp_path, capsys):
    t = json.loads(DEFAULT_TEMPLATE.read_text())
    t["muscles"][0]["type"] = "spring"
    f = tmp_path / "bad_template.json"
    f.write_text(json.dumps(t))
    _fails(["muscles", str(demo_face / "neutral.obj"), "--template", str(f)], tmp_path, capsys, "muscle-template.schema")
    with pytest.raises(FaceLibError) as e:
        load_template(f)
    assert e.value.code == "template.schema"


def test_template_l_not_mirroring_r(tmp_path):
    t = json.loads(DEFAULT_TEMPLATE.read_text())
    m = next(m for m in t["muscles"] if m["name"] == "zygomaticus_major_L")
    m["geometry"]["insertion"]["offset"][0] += 0.1
    f = tmp_path / "t.json"
    f.write_text(json.dumps(t))
    with pytest.raises(FaceLibError) as e:
        load_template(f)
    assert e.value.code == "template.invalid" and "mirror" in str(e.value)


def test_muscle_zone_covering_no_vertex(demo_face, tmp_path, capsys):
    t = json.loads(DEFAULT_TEMPLATE.read_text())
    m = copy.deepcopy(next(m for m in t["muscles"] if m["name"] == "procerus"))
    m["name"] = "floating"
    m["geometry"]["attachment"] = {"at": [39, 42], "offset": [0, 0, 3.0], "surface": "free"}
    m["geometry"]["insertion"] = {"at": [39, 42], "offset": [0, 0, 3.1], "surface": "free"}
    t["muscles"] = [m]
    f = tmp_path / "t.json"
    f.write_text(json.dumps(t))
    _fails(["muscles", str(demo_face / "neutral.obj"), "--template", str(f)], tmp_path, capsys, "floating", "covers no vertex")
    mesh = load_mesh(demo_face / "neutral.obj")
    rig = place(mesh, load_template(f), find_landmarks(mesh), "auto")
    with pytest.raises(FaceLibError) as e:
        muscle_fields(rig_skin(mesh, rig), rig)
    assert e.value.code == "muscles.empty_zone"


def test_no_holes_no_landmarks_says_what_is_missing(tmp_path, capsys):
    import trimesh
    p = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=2).export(p)
    _fails(["muscles", str(p)], tmp_path, capsys, "36-47", "--landmarks")


def test_landmark_file_missing_points_names_them(demo_face, demo_rig, tmp_path, capsys):
    mesh, rig = demo_rig
    pts = [rig["landmarks"]["points"].get(str(i)) for i in range(68)]
    pts[30] = None
    pts[45] = None
    f = tmp_path / "lm.json"
    f.write_text(json.dumps({"landmarks": pts}))
    _fails(["muscles", str(demo_face / "neutral.obj"), "--landmarks", str(f)], tmp_path, capsys, "[30, 45]", "--landmarks")


def test_rig_from_another_mesh_is_refused(demo_rig, ict_dir):
    _, rig = demo_rig
    ict = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    with pytest.raises(FaceLibError) as e:
        muscle_sources(ict, rig)
    assert e.value.code == "muscles.rig_mismatch"
    bad = dict(rig, muscles=[dict(rig["muscles"][0], type="spring")])
    with pytest.raises(FaceLibError) as e:
        muscle_sources(ict, bad)
    assert e.value.code == "muscles.rig_schema"


def test_cli_json_summary(demo_face, tmp_path, capsys):
    out = tmp_path / "m.json"
    capsys.readouterr()
    assert main(["muscles", str(demo_face / "neutral.obj"), "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["muscles"] == len(load_template()["muscles"]) and s["landmark_count"] >= 34
    assert all(n > 0 for n in s["moved_vertices"].values())
