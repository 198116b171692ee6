"""`validate` on constructed meshes: each finding triggered by one small defect, the clean
mesh giving none of them, broken files exiting 2 with one line, and --json per the schema."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.findings import validate_mesh
from facelib_bake.mesh.load import load_mesh
from facelib_bake.package.schema import schema_errors
from meshkit import face_grid, grid, write_glb, write_obj


def findings_of(path, map_size=None, uv_convention="auto"):
    return validate_mesh(load_mesh(path, uv_convention=uv_convention), map_size=map_size)


def by_code(findings, code):
    return [f for f in findings if f.code == code]


@pytest.fixture
def clean(tmp_path):
    pos, faces, uv = face_grid()
    return write_obj(tmp_path / "face.obj", pos, faces, uv)


def test_clean_face_has_no_problems(clean):
    f = findings_of(clean, map_size=256)
    assert not f.errors
    assert [x.code for x in f if x.severity != "info"] == []
    openings = by_code(f, "face.openings")
    assert openings and "eyes" in openings[0].message and "mouth" in openings[0].message


def test_no_holes(tmp_path):
    pos, faces, uv = face_grid(holes=False)
    f = findings_of(write_obj(tmp_path / "closed.obj", pos, faces, uv))
    assert {"face.no_eye_holes", "face.no_mouth_hole"} <= f.codes()
    assert not f.errors   # a closed face still bakes; muscles need landmarks then


def test_mouth_only(tmp_path):
    pos, faces, uv = face_grid()
    c = pos[faces].mean(axis=1)
    # fill the eyes back in: keep the mouth hole only
    full_pos, full_faces, _ = face_grid(holes=False)
    fc = full_pos[full_faces].mean(axis=1)
    mouth = (fc[:, 0] / 2.6) ** 2 + ((fc[:, 1] + 4.0) / 0.6) ** 2 < 1.0
    f = findings_of(write_obj(tmp_path / "m.obj", full_pos, full_faces[~mouth], uv))
    assert "face.no_eye_holes" in f.codes() and "face.no_mouth_hole" not in f.codes()


def test_uv_missing(tmp_path):
    pos, faces, _ = face_grid()
    f = findings_of(write_obj(tmp_path / "nouv.obj", pos, faces))
    (m,) = by_code(f, "uv.missing")
    assert m.severity == "error" and "unwrap" in m.fix
    assert not any(x.code.startswith("uv.") and x.code != "uv.missing" for x in f)


def test_nan_coordinates(tmp_path):
    pos, faces, uv = face_grid()
    pos[5] = np.nan
    f = findings_of(write_obj(tmp_path / "nan.obj", pos, faces, uv))
    (m,) = by_code(f, "mesh.nan_coordinates")
    assert m.severity == "error" and m.vertices == [5] and m.count == 1
    assert set(m.faces) == set(np.nonzero((faces == 5).any(axis=1))[0].tolist())


def test_uv_overlap_between_parts(tmp_path):
    pos, faces, uv = grid(4)
    pos2 = pos + [0.0, 0.0, -5.0]           # an "eyeball" behind, sharing the face tile
    allpos = np.concatenate([pos, pos2])
    allf = np.concatenate([faces, faces + len(pos)])
    alluv = np.concatenate([uv, uv * 0.5 + 0.25])
    parts = ["skin"] * len(faces) + ["eye"] * len(faces)
    f = findings_of(write_obj(tmp_path / "ov.obj", allpos, allf, alluv, parts=parts))
    (m,) = by_code(f, "uv.overlap")
    assert m.severity == "warning" and "TEXCOORD_1" in m.fix
    assert "eye" in m.part and "skin" in m.part
    assert m.count > len(faces)   # every eye triangle and the skin ones under it


def test_uv_overlap_within_part(tmp_path):
    pos, faces, uv = grid(4)
    allpos = np.concatenate([pos, pos + [30.0, 0, 0]])     # mirrored-teeth style: two halves, one layout
    f = findings_of(write_obj(tmp_path / "ov2.obj", allpos, np.concatenate([faces, faces + len(pos)]),
                              np.concatenate([uv, uv])))
    (m,) = by_code(f, "uv.overlap")
    assert "own part" in m.message and m.count == 2 * len(faces)


def test_adjacent_triangles_do_not_overlap(tmp_path):
    pos, faces, uv = grid(16)
    f = findings_of(write_obj(tmp_path / "g.obj", pos, faces, uv))
    assert "uv.overlap" not in f.codes() and "uv.flipped" not in f.codes()


def test_uv_flipped_fold(tmp_path):
    pos, faces, uv = grid(8)
    uv = uv.copy()
    inner = 4 * 9 + 4                      # the centre vertex
    uv[inner] = uv[inner] + [0.3, 0.0]     # dragged across its neighbours: a fold
    f = findings_of(write_obj(tmp_path / "fold.obj", pos, faces, uv))
    (m,) = by_code(f, "uv.flipped")
    assert 0 < m.count < 8
    assert all(inner in faces[i] for i in m.faces)
    assert "uv.overlap" in f.codes()


def test_uv_zero_area(tmp_path):
    pos, faces, uv = grid(4)
    uv = uv.copy()
    a, b, c = faces[0]
    uv[c] = 0.5 * (uv[a] + uv[b])          # collinear in UV, fine in 3D
    f = findings_of(write_obj(tmp_path / "z.obj", pos, faces, uv))
    (m,) = by_code(f, "uv.zero_area")
    assert 0 in m.faces


def test_uv_multi_tile(tmp_path):
    pos, faces, uv = grid(4)
    allpos = np.concatenate([pos, pos + [30.0, 0, 0]])
    alluv = np.concatenate([uv * 0.9, uv * 0.9 + [1.0, 0.0]])    # UDIM 1002
    parts = ["face"] * len(faces) + ["back"] * len(faces)
    f = findings_of(write_obj(tmp_path / "t.obj", allpos, np.concatenate([faces, faces + len(pos)]), alluv,
                              parts=parts))
    (m,) = by_code(f, "uv.multi_tile")
    assert m.count == len(faces) and "back: tile u1 v0" in m.message and "face:" not in m.message


def test_mirrored_convention_glb(tmp_path):
    pos, faces, uv = face_grid()
    wrong = uv.copy()
    wrong[:, 1] = 1.0 - wrong[:, 1]        # a file whose TEXCOORD_0 has v up, against the spec
    path = write_glb(tmp_path / "vup.glb", pos, faces, wrong)
    f = findings_of(path)
    (m,) = by_code(f, "uv.mirrored_convention")
    assert m.severity == "error" and "--uv-convention obj" in m.fix and "100%" in m.message
    ok = findings_of(path, uv_convention="obj")
    assert "uv.mirrored_convention" not in ok.codes() and not ok.errors
    spec = findings_of(write_glb(tmp_path / "spec.glb", pos, faces, uv))
    assert "uv.mirrored_convention" not in spec.codes()


def test_mirrored_chart_is_info(tmp_path):
    pos, faces, uv = grid(4)
    allpos = np.concatenate([pos, pos + [30.0, 0, 0]])
    m2 = uv * [0.4, 0.9] + [0.05, 0.05]
    m3 = uv * [0.4, 0.9] + [0.55, 0.05]
    m3[:, 0] = 1.1 - m3[:, 0]              # the second half mirrored in u
    f = findings_of(write_obj(tmp_path / "mir.obj", allpos, np.concatenate([faces, faces + len(pos)]),
                              np.concatenate([m2, m3])))
    (m,) = by_code(f, "uv.mirrored_chart")
    assert m.severity == "info" and m.count == len(faces)
    assert "uv.mirrored_convention" not in f.codes() and "uv.flipped" not in f.codes()


def test_seam_in_face(tmp_path):
    pos, faces, uv = face_grid()
    # cut the UVs along the midline: the right half's vertices get their own vt, shifted
    n = len(uv)
    right = uv.copy()
    right[:, 0] += 0.02
    face_uv = faces.copy()
    c = pos[faces].mean(axis=1)
    on_right = c[:, 0] > 0
    face_uv[on_right] += n
    all_uv = np.concatenate([uv * [0.97, 1.0], right * [0.97, 1.0]])
    f = findings_of(write_obj(tmp_path / "seam.obj", pos, faces, all_uv, face_uv=face_uv))
    (m,) = by_code(f, "uv.seam_in_face")
    assert m.severity == "warning"
    # the seam runs along x = 0; the region excludes the grid's top and bottom rows
    assert np.allclose(load_mesh(tmp_path / "seam.obj").positions[m.vertices][:, 0], 0.0)


def test_seam_behind_face_is_fine(tmp_path):
    pos, faces, uv = face_grid(size=24.0)
    n = len(uv)
    face_uv = faces.copy()
    c = pos[faces].mean(axis=1)
    low = c[:, 1] < -11.0                  # a seam along the very bottom row: under the chin
    face_uv[low] += n
    all_uv = np.concatenate([uv * [1, 0.95] + [0, 0.05], uv * [1, 0.95] + [0, 0.0]])
    f = findings_of(write_obj(tmp_path / "chin.obj", pos, faces, all_uv, face_uv=face_uv))
    assert "uv.seam_in_face" not in f.codes()


def test_texel_conflict(tmp_path):
    # two lips: strips far apart on the surface (not connected) but half a texel apart in UV at 64²
    pos, faces, uv = grid(6, 2.0)
    top = pos + [0, 0, 0]
    bottom = pos + [0, -0.01, 2.0]
    uv_top = uv * [0.8, 0.3] + [0.1, 0.5 + 0.5 / 64]
    uv_bot = uv * [0.8, 0.3] + [0.1, 0.2]
    path = write_obj(tmp_path / "slit.obj", np.concatenate([top, bottom]),
                     np.concatenate([faces, faces + len(pos)]), np.concatenate([uv_top, uv_bot]))
    f = findings_of(path, map_size=64)
    (m,) = by_code(f, "uv.texel_conflict")
    assert m.count >= 7                    # the 7 vertices of each facing border, at least
    mesh = load_mesh(path)
    v = mesh.uv[m.vertices]
    assert np.all(np.abs(v[:, 1] - 0.5) < 3 / 64)
    assert "uv.texel_conflict" not in findings_of(path, map_size=1024).codes()
    assert "uv.texel_conflict" not in findings_of(path).codes()     # no map size: no density check


def test_texel_conflict_ignores_neighbours(tmp_path):
    pos, faces, uv = grid(32)              # ~2 texels per edge at 64²: neighbours share footprints
    f = findings_of(write_obj(tmp_path / "dense.obj", pos, faces, uv), map_size=64)
    assert "uv.texel_conflict" not in f.codes()


def test_non_manifold_edge(tmp_path):
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    uv = np.array([[0, 0], [1, 0], [0, 1], [0.5, 0.5], [0.9, 0.9]])
    f = findings_of(write_obj(tmp_path / "nm.obj", pos, faces, uv))
    (m,) = by_code(f, "mesh.non_manifold_edge")
    assert m.count == 1 and sorted(m.faces) == [0, 1, 2]


def test_degenerate_face(tmp_path):
    pos, faces, uv = grid(4)
    pos = np.concatenate([pos, [[0.5, 0.5, 0.0]]])
    a, b = faces[0][0], faces[0][1]
    pos[-1] = 0.5 * (pos[a] + pos[b])                 # collinear in 3D
    uv = np.concatenate([uv, [[0.9, 0.9]]])
    faces = np.concatenate([faces, [[a, b, len(pos) - 1]]])
    f = findings_of(write_obj(tmp_path / "deg.obj", pos, faces, uv))
    (m,) = by_code(f, "mesh.degenerate_face")
    assert m.faces == [len(faces) - 1]


def test_duplicate_face(tmp_path):
    pos, faces, uv = grid(4)
    faces = np.concatenate([faces, faces[3:4]])
    f = findings_of(write_obj(tmp_path / "dup.obj", pos, faces, uv))
    (m,) = by_code(f, "mesh.duplicate_face")
    assert m.count == 1 and m.faces == [len(faces) - 1]


def test_inconsistent_winding(tmp_path):
    pos, faces, uv = grid(4)
    faces = faces.copy()
    faces[10] = faces[10][::-1]
    f = findings_of(write_obj(tmp_path / "wind.obj", pos, faces, uv))
    (m,) = by_code(f, "mesh.inconsistent_winding")
    assert m.severity == "error" and 10 in m.faces and m.count == 3


def test_coincident_vertices(tmp_path):
    pos, faces, uv = grid(4)
    lash = np.array([pos[12], pos[12] + [0, 0, 1], pos[13]])       # a lash rooted exactly on the skin
    allpos = np.concatenate([pos, lash])
    allf = np.concatenate([faces, [[len(pos), len(pos) + 1, len(pos) + 2]]])
    alluv = np.concatenate([uv, [[0.1, 0.1], [0.2, 0.1], [0.1, 0.2]]])
    parts = ["skin"] * len(faces) + ["lashes"]
    path = write_obj(tmp_path / "lash.obj", allpos, allf, alluv, parts=parts)
    f = findings_of(path)
    (m,) = by_code(f, "mesh.coincident_vertices")
    assert m.severity == "info" and m.count == 4 and "do not merge" in m.fix
    mesh = load_mesh(path)
    assert len(np.unique(mesh.weld)) == len(allpos)     # the loader kept them apart too
    # within one part, a hair apart and not joined: a crack
    crack = allpos.copy()
    crack[len(pos)] += 1e-9
    f2 = findings_of(write_obj(tmp_path / "crack.obj", crack, allf, alluv))
    (c,) = by_code(f2, "mesh.coincident_vertices")
    assert c.severity == "warning" and c.count == 2


# --- the command: exit codes, one-line errors, --json ---------------------------------

def run_cli(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_exit_codes_and_json(tmp_path, capsys, clean):
    rc, out, err = run_cli(["validate", str(clean), "--json", "--map-size", "256"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    assert schema_errors(doc, "report") == []
    assert doc["errors"] == 0 and "validate" in err

    pos, faces, _ = face_grid()
    rc, out, err = run_cli(["validate", str(write_obj(tmp_path / "n.obj", pos, faces)), "--json"], capsys)
    assert rc == 1
    doc = json.loads(out)
    assert schema_errors(doc, "report") == []
    assert any(f["code"] == "uv.missing" and f["severity"] == "error" for f in doc["findings"])


BROKEN = {
    "empty.obj": b"",
    "text.obj": b"hello\nthis is not a mesh\n",
    "text.glb": b"hello\nthis is not a mesh\n",
    "cut.obj": b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3",
    "points.obj": b"v 0 0 0\nv 1 0 0\nv 1 1 0\n",
    "badindex.obj": b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 9\n",
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_cli_unreadable_exit_2(tmp_path, capsys, name):
    p = tmp_path / name
    p.write_bytes(BROKEN[name])
    rc, out, err = run_cli(["validate", str(p), "--json"], capsys)
    assert rc == 2
    assert out == ""
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in err


def test_cli_truncated_glb(tmp_path, capsys):
    pos, faces, uv = face_grid()
    good = write_glb(tmp_path / "g.glb", pos, faces, uv).read_bytes()
    p = tmp_path / "cut.glb"
    p.write_bytes(good[: len(good) // 2])
    rc, _, err = run_cli(["validate", str(p)], capsys)
    assert rc == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1


def test_cli_usage_errors(tmp_path, capsys, clean):
    assert run_cli(["validate", str(tmp_path / "missing.obj")], capsys)[0] == 2
    assert run_cli(["validate", str(clean), "--map-size", "0"], capsys)[0] == 2
    assert run_cli(["validate", str(clean), "--uv-convention", "sideways"], capsys)[0] == 2


from hypothesis import HealthCheck, given, settings, strategies as st


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_validate_never_raises_on_triangle_soup(data):
    """Random little soups (repeated indices, NaN, Inf, UVs off the tile, several parts):
    validate always answers with findings, never an exception."""
    from facelib_bake.mesh.load import FaceMesh, _weld
    n = data.draw(st.integers(1, 10))
    nf = data.draw(st.integers(1, 12))
    coord = st.one_of(st.sampled_from([0.0, 1.0, 2.0, float("nan"), float("inf")]), st.floats(-3, 3))
    pos = np.array(data.draw(st.lists(st.tuples(coord, coord, coord), min_size=n, max_size=n)), float)
    faces = np.array(data.draw(st.lists(st.tuples(*[st.integers(0, n - 1)] * 3), min_size=nf, max_size=nf)))
    uv = None
    if data.draw(st.booleans()):
        uvc = st.one_of(st.sampled_from([0.0, 0.5, 1.0, 1.5]), st.floats(-1, 2))
        uv = np.array(data.draw(st.lists(st.tuples(uvc, uvc), min_size=n, max_size=n)), float)
    nparts = data.draw(st.integers(1, 3))
    fp = np.array(data.draw(st.lists(st.integers(0, nparts - 1), min_size=nf, max_size=nf)), np.int32)
    m = FaceMesh(positions=pos, faces=faces, uv=uv, face_part=fp, parts=[f"p{i}" for i in range(nparts)],
                 weld=np.zeros(0, np.int64))
    m.weld = _weld(m.positions, m.vertex_part())
    f = validate_mesh(m, map_size=data.draw(st.sampled_from([None, 4, 64])))
    for x in f:
        assert x.severity in ("error", "warning", "info") and x.count >= 0
    if not np.isfinite(pos[faces]).all():
        assert "mesh.nan_coordinates" in f.codes()


def test_uv_nan(tmp_path):
    pos, faces, uv = face_grid()
    uv = uv.copy()
    uv[7] = np.nan
    f = findings_of(write_obj(tmp_path / "nanuv.obj", pos, faces, uv))
    (m,) = by_code(f, "uv.nan_coordinates")
    assert m.severity == "error" and m.vertices == [7]
    assert set(m.faces) == set(np.nonzero((faces == 7).any(axis=1))[0].tolist())
    # the other UV checks still run on the remaining faces, and find nothing wrong there
    assert not {"uv.overlap", "uv.flipped", "uv.zero_area"} & f.codes()


def test_mouth_is_not_the_neck_opening(tmp_path):
    pos, faces, uv = face_grid(32, 24.0)
    c = pos[faces].mean(axis=1)
    neck = (c[:, 0] / 6.0) ** 2 + ((c[:, 1] + 10.0) / 0.9) ** 2 < 1.0     # wider than the mouth, lower
    path = write_obj(tmp_path / "neck.obj", pos, faces[~neck], uv)
    from facelib_bake.mesh.face_region import find_face_region
    mesh = load_mesh(path)
    region = find_face_region(mesh)
    assert region.mouth is not None
    assert abs(mesh.positions[region.mouth][:, 1].mean() + 4.0) < 0.7
    assert len(region.other_holes) == 1


# --- texel conflicts measured on blend-shape motion (validate --blendshapes) -------------
def _slit(tmp_path):
    """Two strips half a texel apart in UV at 64² (the test_texel_conflict slit); returns the
    file, the mesh and which vertices belong to the top strip."""
    pos, faces, uv = grid(6, 2.0)
    path = write_obj(tmp_path / "slit.obj", np.concatenate([pos, pos + [0, -0.01, 2.0]]),
                     np.concatenate([faces, faces + len(pos)]),
                     np.concatenate([uv * [0.8, 0.3] + [0.1, 0.5 + 0.5 / 64], uv * [0.8, 0.3] + [0.1, 0.2]]))
    mesh = load_mesh(path)
    return path, mesh, mesh.positions[:, 2] < 1.0


def test_texel_conflict_on_motion(tmp_path):
    path, mesh, top = _slit(tmp_path)
    lift = np.zeros((mesh.n_vertices, 3))
    lift[top, 1] = 0.5                                 # a blink: only the upper lid moves
    both = np.tile([0.0, 0.3, 0.0], (mesh.n_vertices, 1))   # both lids move alike
    f = validate_mesh(mesh, map_size=64, displacements={"blink": lift, "raise": both})
    (m,) = by_code(f, "uv.texel_conflict")
    assert m.count >= 7 and "blink" in m.message and "proxy" not in m.message
    pairs = np.array(m.vertices).reshape(-1, 2)
    assert (top[pairs[:, 0]] != top[pairs[:, 1]]).all()          # every pair straddles the slit
    # the same far-apart pairs moving alike are no conflict, whatever the geometry says
    f = validate_mesh(mesh, map_size=64, displacements={"raise": both})
    assert "uv.texel_conflict" not in f.codes()
    # without motion the geometric proxy reports them, and says it is a proxy
    (m,) = by_code(validate_mesh(mesh, map_size=64), "uv.texel_conflict")
    assert "proxy" in m.message and "--blendshapes" in m.message
    (m,) = by_code(validate_mesh(mesh, map_size=64, displacements={"still": 0 * lift}), "uv.texel_conflict")
    assert "proxy" in m.message and "move no vertex" in m.message
    from facelib_bake.errors import FaceLibError
    with pytest.raises(FaceLibError, match="shape short"):
        validate_mesh(mesh, map_size=64, displacements={"short": lift[:-1]})


def test_texel_conflict_motion_ranks_and_thresholds(tmp_path):
    # a dense grid (one texel per edge at 32²: neighbours share footprints); a shape that
    # tears it along one line makes the pairs across that line conflict, worst first
    pos, faces, uv = grid(32)
    mesh = load_mesh(write_obj(tmp_path / "dense.obj", pos, faces, uv))
    smooth = np.zeros((mesh.n_vertices, 3))
    smooth[:, 2] = mesh.positions[:, 0] / 10.0            # a smooth ramp: neighbours move alike
    assert "uv.texel_conflict" not in validate_mesh(mesh, map_size=32, displacements={"ramp": smooth}).codes()
    d = np.zeros((mesh.n_vertices, 3))
    x = mesh.positions[:, 0]
    d[:, 2] = np.where(x > 0.1, 1.0, 0.0) + np.where(x > 5.1, 0.05, 0.0)   # a 100% step and a 5% one
    (m,) = by_code(validate_mesh(mesh, map_size=32, displacements={"tear": d}), "uv.texel_conflict")
    pairs = np.array(m.vertices).reshape(-1, 2)
    across = (x[pairs] > 0.1).sum(axis=1) == 1
    assert across.all()                                  # the 5% step is below the threshold
    assert "95% in tear" in m.message                     # 1.0 of the shape's largest 1.05
    # ranking: a bigger step elsewhere comes first
    d2 = np.zeros_like(d)
    d2[:, 2] = np.where(x > -5.1, 0.5, 0.0)
    (m,) = by_code(validate_mesh(mesh, map_size=32, displacements={"tear": d * 0.5, "big": d2 * 4}),
                   "uv.texel_conflict")
    first = np.array(m.vertices[:2])
    assert ((x[first] > -5.1).sum() == 1) and m.message.index("in big") < m.message.index("Shapes that")


def test_cli_validate_blendshapes(tmp_path, capsys):
    path, mesh, top = _slit(tmp_path)
    pos = mesh.positions.copy()
    obj = path.read_text().splitlines()
    vlines = [i for i, ln in enumerate(obj) if ln.startswith("v ")]
    shapes = tmp_path / "shapes"
    shapes.mkdir()
    moved = pos + np.where(top[:, None], [0, 0.5, 0], [0, 0, 0])
    out = list(obj)
    for i, p in zip(vlines, moved):      # the OBJ's v order is the render order here (no seams)
        out[i] = "v %.9g %.9g %.9g" % tuple(p)
    (shapes / "blink.obj").write_text("\n".join(out) + "\n")
    rc = main(["validate", str(path), "--map-size", "64", "--blendshapes", str(shapes), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and schema_errors(doc, "report") == []
    (tc,) = [x for x in doc["findings"] if x["code"] == "uv.texel_conflict"]
    assert "blink" in tc["message"] and tc["count"] >= 7
    assert main(["validate", str(path), "--blendshapes", str(shapes)]) == 2          # needs --map-size
    assert main(["validate", str(path), "--map-size", "64", "-b", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "--map-size" in err


def test_bake_report_measures_texel_conflicts_on_motion(tmp_path):
    """The bake hands its sources to validate: report.json's conflicts name the shape, no proxy."""
    from facelib_bake.bake import bake_package
    path, mesh, top = _slit(tmp_path)
    lift = np.zeros((mesh.n_vertices, 3))
    lift[top, 1] = 0.5
    bake_package(mesh, [("blink", lift, {"source": "blendshape"})], tmp_path / "slit.facepkg", map_size=64)
    rep = json.loads((tmp_path / "slit.facepkg" / "report.json").read_text())
    (tc,) = [f for f in rep["findings"] if f["code"] == "uv.texel_conflict"]
    assert "proxy" not in tc["message"] and "% in blink" in tc["message"] and tc["count"] >= 7
