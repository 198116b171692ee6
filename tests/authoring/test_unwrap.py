"""`unwrap`: xatlas UVs for a mesh without any, per part, one atlas; the result validates."""
from __future__ import annotations

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.mesh.findings import validate_mesh
from facelib_bake.mesh.load import load_mesh
from facelib_bake.uv.overlap import signed_uv_areas
from meshkit import face_grid, write_obj

BAD_UV = {"uv.missing", "uv.nan_coordinates", "uv.overlap", "uv.flipped", "uv.zero_area", "uv.multi_tile",
          "uv.mirrored_convention", "uv.mirrored_chart"}


@pytest.fixture(scope="session")
def lps_stripped(lps_dir, tmp_path_factory):
    """Lee Perry-Smith's welded positions and triangles, no UVs."""
    m = load_mesh(lps_dir / "LeePerrySmith.glb")
    w, first, inv = np.unique(m.weld, return_index=True, return_inverse=True)
    path = tmp_path_factory.mktemp("lps") / "lps_positions.obj"
    return write_obj(path, m.positions[first], inv.reshape(-1)[m.faces])


@pytest.mark.shared_data
def test_unwrap_lee_perry_smith(lps_stripped, tmp_path, capsys):
    src = load_mesh(lps_stripped)
    assert src.uv is None
    out = tmp_path / "lps_uv.obj"
    assert main(["unwrap", str(lps_stripped), "--out", str(out)]) == 0
    res = load_mesh(out)
    f = validate_mesh(res, map_size=512)
    assert not f.errors, [x.human() for x in f.errors]
    assert not (f.codes() & BAD_UV), [x.human() for x in f if x.code in BAD_UV]
    assert len(res.faces) == len(src.faces)
    assert (signed_uv_areas(res) > 0).all() and res.uv.min() >= 0 and res.uv.max() <= 1
    # same surface: every triangle, as a set of positions, is one of the input's
    key = lambda m: {tuple(sorted(map(tuple, np.round(m.positions[t], 5)))) for t in m.faces}
    assert key(res) == key(src)
    # welding the output gives the input's vertices back (seams only split, never move)
    assert len(np.unique(res.weld)) == len(src.positions)


def test_unwrap_keeps_parts_apart_in_one_atlas(tmp_path):
    pos, faces, _ = face_grid(12)
    pos2 = pos * 0.3 + [0, 2.5, 1.0]                      # a small "eye" part in front
    allpos = np.concatenate([pos, pos2])
    allf = np.concatenate([faces, faces + len(pos)])
    parts = ["skin"] * len(faces) + ["eye"] * len(faces)
    src = write_obj(tmp_path / "two.obj", allpos, allf, parts=parts)
    for suffix in (".obj", ".glb"):
        out = tmp_path / f"two_uv{suffix}"
        assert main(["unwrap", str(src), "--out", str(out), "--resolution", "512"]) == 0
        res = load_mesh(out)
        assert sorted(res.parts) == ["eye", "skin"], res.parts
        f = validate_mesh(res, map_size=256)
        # no uv.overlap: the two parts' charts occupy different texels of the one atlas
        assert not (f.codes() & BAD_UV), [x.human() for x in f if x.code in BAD_UV]
        for p in range(2):
            sel = res.faces[res.face_part == p]
            assert len(sel) == len(faces)
        assert (signed_uv_areas(res) > 0).all()


def test_unwrap_bad_usage(tmp_path, capsys):
    pos, faces, _ = face_grid(6)
    src = write_obj(tmp_path / "a.obj", pos, faces)
    assert main(["unwrap", str(src), "--out", str(tmp_path / "a.ply")]) == 2
    assert main(["unwrap", str(src), "--out", str(tmp_path / "nodir" / "a.obj")]) == 2
    empty = tmp_path / "e.obj"
    empty.write_text("")
    assert main(["unwrap", str(empty), "--out", str(tmp_path / "e_uv.obj")]) == 2
    pos[3] = np.nan
    nan = write_obj(tmp_path / "nan.obj", pos, faces)
    assert main(["unwrap", str(nan), "--out", str(tmp_path / "nan_uv.obj")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.obj", "e.obj", "nan.obj"]
    err = capsys.readouterr().err
    assert "Traceback" not in err


def test_unwrap_face_chart_is_one_seamless_chart(tmp_path):
    from facelib_bake.mesh.face_region import find_face_region
    from facelib_bake.uv.overlap import uv_charts
    pos, faces, _ = face_grid(32, 24.0)
    src = write_obj(tmp_path / "f.obj", pos, faces)
    out = tmp_path / "f_uv.obj"
    assert main(["unwrap", str(src), "--out", str(out), "--face-chart", "--resolution", "512"]) == 0
    res = load_mesh(out)
    f = validate_mesh(res, map_size=256)
    assert not (f.codes() & (BAD_UV | {"uv.seam_in_face"})), [x.human() for x in f]
    region = find_face_region(res)
    in_face = region.vertex_mask[res.faces].all(axis=1)
    assert in_face.sum() > 100 and len(np.unique(uv_charts(res)[in_face])) == 1
