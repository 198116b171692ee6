"""Levels of detail (lods.py) on ICT-FaceKit's skin (face + back of head, 28k triangles).

The deformation UVs are the artist's two tiles squeezed side by side into one (u/2): a
valid single-tile layout, so every level can be checked against the same maps."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from facelib_bake.errors import FaceLibError
from facelib_bake.frames import tangent_frames, to_tangent
from facelib_bake.lods import carried_frames, level_error, make_lods
from facelib_bake.mesh.findings import validate_mesh
from facelib_bake.mesh.load import load_mesh, load_target
from facelib_bake.raster import fit_texels, footprint_mask, rasterize

SKIN = ["M_Face", "M_BackHead"]
MAP = 512


@pytest.fixture(scope="session")
def skin(ict_dir):
    full = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    mesh, used = full.submesh(SKIN)
    smile = load_target(ict_dir / "mouthSmile_L.obj", full).positions[used] - mesh.positions
    duv = mesh.uv * [0.5, 1.0]
    return mesh, duv, smile


@pytest.fixture(scope="session")
def levels(skin):
    mesh, duv, _ = skin
    return make_lods(mesh, duv, 3)


def test_level_zero_is_the_input(skin, levels):
    mesh, duv, _ = skin
    m0, d0 = levels[0]
    assert m0 is mesh and d0 is duv


def test_each_level_about_a_quarter(levels):
    counts = [len(lod.mesh.faces) for lod in levels]
    for a, b in zip(counts, counts[1:]):
        assert 0.2 <= b / a <= 0.33, counts
    for lod in levels[1:]:
        assert not lod.notes, lod.notes


def test_parts_kept_apart_and_borders_closed(skin, levels):
    """Each part keeps a share of the triangles; where the face meets the back of the head the two parts
    share their vertices exactly (no T-junction, so no crack opens between them)."""
    import trimesh

    mesh = skin[0]
    for lod in levels[1:]:
        m = lod.mesh
        assert m.parts == mesh.parts
        for i, p in enumerate(m.parts):
            # decimated where it is flat, but never decimated away
            assert (m.face_part == i).mean() >= 0.3 * (mesh.face_part == i).mean(), p
        fi, bi = m.parts.index("M_Face"), m.parts.index("M_BackHead")
        for a, b in ((fi, bi), (bi, fi)):
            pa = m.positions[np.unique(m.faces[m.face_part == a])]
            pb = {tuple(v) for v in np.round(m.positions[np.unique(m.faces[m.face_part == b])], 9)}
            other = trimesh.Trimesh(m.positions, m.faces[m.face_part == b], process=False)
            _, dist, _ = trimesh.proximity.closest_point(other, pa)
            touching = pa[dist < 1e-6]
            assert len(touching) > 50
            assert all(tuple(p) in pb for p in np.round(touching, 9))


def test_uvs_preserved(skin, levels):
    """Both UV sets come from the level-0 surface point each vertex sits on."""
    mesh, duv, _ = skin
    for lod in levels[1:]:
        m = lod.mesh
        # the carried artist UVs and the deformation UVs are the same layout (u/2 here)
        assert np.abs(m.uv * [0.5, 1.0] - lod.deform_uv).max() < 1e-9
        # every deformation UV lies on a level-0 chart
        assert lod.deform_uv.min() >= duv.min() - 1e-9 and lod.deform_uv.max() <= duv.max() + 1e-9
        # positions stay close to the level-0 surface point their UV names (the worst are
        # vertices where the face/back-of-head border drifted by a collapse: measured by the
        # per-level bake error below, which takes its truth from the nearest surface point)
        p0 = lod.carry(mesh.positions)
        rel = np.linalg.norm(p0 - m.positions, axis=1) / np.ptp(mesh.positions, axis=0).max()
        assert np.median(rel) < 2e-3 and np.percentile(rel, 95) < 0.02 and rel.max() < 0.1


def _uv_errors(mesh):
    return {(f.code, f.count) for f in validate_mesh(mesh) if f.code.startswith("uv.")}


def test_each_level_validates(skin, levels):
    """No UV finding on any level that level 0 does not have, for either UV set."""
    mesh, duv, _ = skin
    base_art = {c for c, _ in _uv_errors(mesh)}
    base_def = {c for c, _ in _uv_errors(replace(mesh, uv=duv))}
    assert not {c for c in base_def if c in ("uv.flipped", "uv.overlap")}
    for lod in levels[1:]:
        assert {c for c, _ in _uv_errors(lod.mesh)} <= base_art | {"uv.mirrored_chart"}
        assert {c for c, _ in _uv_errors(replace(lod.mesh, uv=lod.deform_uv))} <= base_def


def test_per_level_bake_error_bounded(skin, levels):
    """Bake mouthSmile_L on level 0 (texel fit over the UV triangles, as the baker does),
    read it back on every level through the frames its glb would store, against the
    level's true displacement at the nearest level-0 surface point."""
    mesh, duv, smile = skin
    size = (MAP, MAP)
    fr0 = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
    domain = rasterize(duv, mesh.faces, np.zeros((len(duv), 1)), size)[1] | footprint_mask(duv, size)
    img = fit_texels(duv, to_tangent(smile, fr0), size, domain=domain)
    rgba = np.concatenate([img, np.ones(img.shape[:2] + (1,))], axis=2)
    errs, own = [], []
    for lod in levels:
        m = lod.mesh
        e = level_error(lod, mesh, smile, rgba, carried_frames(lod, fr0))
        errs.append(e)
        own.append(level_error(lod, mesh, smile, rgba, tangent_frames(m.positions, m.faces, None, m.uv, weld=m.weld)))
        print(f"level {len(errs) - 1}: {len(m.faces)} triangles, rel RMS {e['rel_rms']:.4f}, rel max {e['rel_max']:.4f}"
              f" (own frames: {own[-1]['rel_rms']:.4f}, {own[-1]['rel_max']:.4f})")
        assert e["vertices"] > 100
    assert errs[0]["rel_rms"] < 0.01 and errs[0]["rel_max"] < 0.3
    assert errs[1]["rel_rms"] < 0.025 and errs[1]["rel_max"] < 0.6
    assert errs[2]["rel_rms"] < 0.05 and errs[2]["rel_max"] < 0.8
    # level 0's frames carried over beat the coarse levels' own
    for e, o in zip(errs[1:], own[1:]):
        assert e["rel_rms"] < o["rel_rms"]
    # the truth is the level-0 field: never larger than its maximum
    peak = np.linalg.norm(smile, axis=1).max()
    for lod in levels[1:]:
        assert np.linalg.norm(lod.truth(smile), axis=1).max() <= peak * (1 + 1e-9)


def test_bad_requests(skin):
    mesh, duv, _ = skin
    with pytest.raises(FaceLibError) as e:
        make_lods(mesh, duv, 0)
    assert e.value.code == "usage"
    with pytest.raises(FaceLibError) as e:
        make_lods(mesh, duv[:10], 2)
    assert e.value.code == "lod.no_uv"
    assert len(make_lods(mesh, duv, 1)) == 1


def test_bake_writes_levels_that_check(demo_face_dir, tmp_path):
    """`facelib-bake bake --lods 3` on the default face (deformation atlas, TEXCOORD_1): three
    glb levels, each ~1/4 of the previous, every map's error measured on every level."""
    import json

    from facelib_bake.cli import main

    pkg = tmp_path / "lods.facepkg"
    assert main(["bake", str(demo_face_dir / "neutral.obj"), "-b", str(demo_face_dir / "targets"), "--out", str(pkg),
                 "--map-size", "128", "--lods", "3", "-q"]) == 0
    doc = json.loads((pkg / "package.json").read_text())
    assert doc["geometry"]["lods"] == [f"geometry/lod{i}.glb" for i in range(3)]
    report = json.loads((pkg / "report.json").read_text())
    counts = doc["geometry"]["triangle_counts"]
    assert counts[1:] == [r["triangles"] for r in report["lods"]] and len(counts) == 3
    for a, b in zip(counts, counts[1:]):
        assert 0.2 <= b / a <= 0.33, counts
    for m in report["maps"]:
        errs = {e["lod"]: e for e in m["lod_errors"]}
        assert sorted(errs) == [1, 2]
        for e in errs.values():
            assert e["uncovered"] == 0
            assert e["rel_rms"] < 0.03 and e["rel_max"] < 0.2, (m["name"], e)
    assert main(["check", str(pkg)]) == 0
