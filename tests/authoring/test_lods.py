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
from facelib_bake.bake import BETWEEN, INTERIOR
from facelib_bake.raster import TexelFit, fit_domain

SKIN = ["M_Face", "M_BackHead"]
MAP = 512
# the skin's motion of every kind: the jaw, the mouth corner, the lids, the brows, the cheek
SHAPES = ["mouthSmile_L", "jawOpen", "eyeBlink_L", "browInnerUp_R", "cheekPuff_L"]


@pytest.fixture(scope="session")
def skin(ict_dir):
    full = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    mesh, used = full.submesh(SKIN)
    shapes = {n: load_target(ict_dir / f"{n}.obj", full).positions[used] - mesh.positions for n in SHAPES}
    duv = mesh.uv * [0.5, 1.0]
    return mesh, duv, shapes


@pytest.fixture(scope="session")
def levels(skin):
    mesh, duv, shapes = skin
    return make_lods(mesh, duv, 3, motion=np.stack(list(shapes.values())))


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


def test_levels_carry_labels(skin, levels):
    """Lod.pick: a level-0 label (the bake's _MATERIAL) reaches each coarser vertex from its
    source point: the part it lies on, but for vertices on the seam between two parts."""
    vp0 = skin[0].vertex_part()
    for lod in levels[1:]:
        agree = (lod.pick(vp0) == lod.mesh.vertex_part()).mean()
        print(f"level of {lod.mesh.n_vertices} vertices: {100 * agree:.2f}% take their own part's label")
        assert agree > 0.99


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


def test_levels_sit_on_level_zero_vertices(skin, levels):
    """Every coarse vertex is a level-0 vertex (half-edge collapse, lod_collapse.py), with its
    UVs: it reads the maps where level 0 does and its truth is that vertex's own displacement;
    the copies of one position on a UV seam all stand for one level-0 point."""
    mesh, duv, shapes = skin
    disp = shapes["jawOpen"]
    for lod in levels[1:]:
        assert lod.on_level0().all()
        corner = np.asarray(lod.faces0)[lod.source_face, np.argmax(lod.source_bary, axis=1)]
        assert np.array_equal(lod.mesh.positions, mesh.positions[corner])
        assert np.array_equal(lod.deform_uv, duv[corner]) and np.array_equal(lod.mesh.uv, mesh.uv[corner])
        t = lod.truth(disp)
        assert np.allclose(t, disp[corner], rtol=0, atol=1e-9)
        # one truth per position and part
        key = np.c_[lod.mesh.positions, lod.mesh.vertex_part()]
        _, g = np.unique(key, axis=0, return_inverse=True)
        g = g.reshape(-1)
        first = np.zeros(g.max() + 1, dtype=np.int64)
        first[g] = np.arange(len(g))
        assert np.array_equal(t, t[first[g]])


def test_levels_stay_near_the_surface(skin, levels):
    """The collapse keeps the shape and the motion: level 0's vertices lie close to each coarser
    surface, and each shape's true displacement at the coarse vertices, interpolated over the
    coarse triangle where a level-0 vertex's deformation UV lies, gives that vertex its own
    (what a level shows between its vertices with perfect maps) within 2% RMS of the shape's
    largest at level 1, 4% at level 2 (measured 0.5-0.9% and 1.9-3.3%, as with pymeshlab's
    optimal placement before)."""
    import trimesh

    from facelib_bake.lods import locate

    mesh, duv, shapes = skin
    scale = float(np.ptp(mesh.positions, axis=0).max())
    vp0 = mesh.vertex_part()
    for li, lod in enumerate(levels[1:], start=1):
        m = lod.mesh
        _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(m.positions, m.faces, process=False), mesh.positions)
        rel = dist / scale
        print(f"level {li}, {len(m.faces)} triangles: level-0 vertices off it by median {np.median(rel):.2e}, "
              f"99th percentile {np.percentile(rel, 99):.2e}, worst {rel.max():.2e} of the mesh's size")
        assert np.median(rel) < 1e-3 * 2 ** li and np.percentile(rel, 99) < 5e-3 * 2 ** li and rel.max() < 0.01 * 2 ** li
        f, b = np.zeros(mesh.n_vertices, dtype=np.int64), np.zeros((mesh.n_vertices, 3))
        for p in np.unique(vp0):
            sel, fids = vp0 == p, np.flatnonzero(m.face_part == p)
            fi, bi = locate(duv[sel], mesh.positions[sel], lod.deform_uv, m.positions, m.faces[fids])
            f[sel], b[sel] = fids[fi], bi
        for name, disp in shapes.items():
            moving = np.linalg.norm(disp, axis=1) > 1e-6
            got = (lod.truth(disp)[m.faces[f]] * b[:, :, None]).sum(1)
            e = np.linalg.norm(got - disp, axis=1)[moving] / np.linalg.norm(disp, axis=1).max()
            rms = float(np.sqrt((e ** 2).mean()))
            print(f"   {name}: between the coarse vertices rel RMS {rms:.4f}")
            assert rms <= 0.01 * 2 ** li, (name, li, rms)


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


@pytest.fixture(scope="session")
def level_errors(skin, levels):
    """Five shapes baked on level 0 (texel fit over the UV triangles, held linear between the
    vertices, as the baker does), read back on every level through the frames its glb
    would store (and through the level's own frames), against the level's true
    displacement at the level-0 surface point each vertex stands for.
    Returns {shape: [(carried-frame error, own-frame error) per level]}."""
    mesh, duv, shapes = skin
    size = (MAP, MAP)
    fr0 = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
    fit = TexelFit(duv, size, fit_domain(duv, mesh.faces, size), faces=mesh.faces, between=BETWEEN, interior=INTERIOR)
    imgs = fit.solve(np.concatenate([to_tangent(d, fr0) for d in shapes.values()], axis=1))
    out = {}
    for k, (name, disp) in enumerate(shapes.items()):
        rgba = np.concatenate([imgs[:, :, 3 * k:3 * k + 3], np.ones(size + (1,))], axis=2)
        out[name] = []
        for li, lod in enumerate(levels):
            m = lod.mesh
            e = level_error(lod, mesh, disp, rgba, carried_frames(lod, fr0))
            o = level_error(lod, mesh, disp, rgba, tangent_frames(m.positions, m.faces, None, m.uv, weld=m.weld))
            print(f"{name} level {li}: {len(m.faces)} triangles, rel RMS {e['rel_rms']:.4f}, rel max {e['rel_max']:.4f}"
                  f" (own frames: {o['rel_rms']:.4f}, {o['rel_max']:.4f})")
            out[name].append((e, o))
    return out


def _median_rel_max(level_errors):
    return np.median([[lv[0]["rel_max"] for lv in errs] for errs in level_errors.values()], axis=0)


def test_per_level_bake_error_bounded(skin, levels, level_errors):
    """Every shape within the baker's per-map bound of its level (level 0's doubled per level,
    what `check` gates) and, since a coarse level's vertices are level-0 vertices, its worst
    vertex no worse than level 0's; level 0's frames carried over better than a coarse
    level's own, and the truth never above the level-0 field's largest displacement."""
    from facelib_bake.bake import lod_bound

    mesh, _, shapes = skin
    for name, errs in level_errors.items():
        for li, (e, o) in enumerate(errs):
            assert e["vertices"] > 100
            bound = lod_bound(li)
            assert e["rel_rms"] <= bound["rel_rms"] and e["rel_max"] <= bound["rel_max"], (name, li, e)
            if li:
                assert e["rel_rms"] < o["rel_rms"], (name, li)
                assert e["rel_max"] <= errs[0][0]["rel_max"] + 1e-9, (name, li)
    med = _median_rel_max(level_errors)
    print("median rel max per level", np.round(med, 4))
    assert med[0] <= 0.08, med
    for disp in shapes.values():
        peak = np.linalg.norm(disp, axis=1).max()
        for lod in levels[1:]:
            assert np.linalg.norm(lod.truth(disp), axis=1).max() <= peak * (1 + 1e-9)


def test_per_level_median_meets_issue_10_targets(level_errors):
    med = _median_rel_max(level_errors)
    assert med[1] <= 0.10 and med[2] <= 0.20, med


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
    glb levels, each ~1/4 of the previous, every map's error measured on every level and
    gated by level 0's bound."""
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
            # its vertices are level-0 vertices: its worst is no worse than level 0's
            assert e["rel_rms"] < 0.01 and e["rel_max"] <= m["bake_error"]["rel_max"] + 1e-9, (m["name"], e)
    # package.json holds the same errors with their bounds (level 0's): check gates them
    for m, r in zip(doc["maps"], report["maps"]):
        assert [le["lod"] for le in m["lod_errors"]] == [1, 2]
        for le, re in zip(m["lod_errors"], r["lod_errors"]):
            assert le["error"]["rel_max"] == re["rel_max"] and le["error"]["rel_rms"] == re["rel_rms"]
            assert le["bound"] == m["bake_error_bound"] == {"rel_rms": 0.01, "rel_max": 0.25}
    for li in (1, 2):
        med = np.median([next(e for e in m["lod_errors"] if e["lod"] == li)["rel_max"] for m in report["maps"]])
        assert med <= np.median([m["bake_error"]["rel_max"] for m in report["maps"]]) + 1e-9, (li, med)
    assert main(["check", str(pkg)]) == 0


def test_truth_stays_on_its_side_of_a_slit():
    """Two lips 0.1 apart, moving apart: a coarse vertex of the upper lip that the collapse
    left in the slit, nearer the lower lip, still takes the upper lip's motion (the nearest
    point over the whole mesh would be the lower lip's)."""
    from types import SimpleNamespace

    from facelib_bake.lods import Lod

    xs = np.linspace(0.0, 1.0, 6)
    upper = np.c_[np.repeat(xs, 2), np.tile([0.05, 0.5], 6), np.zeros(12)]
    lower = upper * [1, -1, 1]
    pos0 = np.r_[upper, lower]
    strip = [(2 * i, 2 * i + 2, 2 * i + 1) for i in range(5)] + [(2 * i + 1, 2 * i + 2, 2 * i + 3) for i in range(5)]
    faces0 = np.r_[strip, np.array(strip) + 12]
    disp = np.r_[np.tile([0, 1.0, 0], (12, 1)), np.tile([0, -1.0, 0], (12, 1))]
    q = np.array([[0.5, -0.02, 0.0]])                    # in the slit, nearer the lower lip
    lod = Lod(SimpleNamespace(positions=q, n_vertices=1), np.zeros((1, 2)), np.array([4]), np.full((1, 3), 1 / 3),
              faces0=faces0, positions0=pos0)
    assert np.allclose(lod.truth(disp), [[0, 1.0, 0]])


def test_principal_poses_span_the_motion():
    """make_lods(motion=) follows the sources that span the motion, each at the largest one's
    peak: the largest first, as many as there are independent ones (at most lods.POSES),
    spanning all of them."""
    from facelib_bake.lods import principal_poses

    rng = np.random.default_rng(1)
    shapes = rng.normal(size=(4, 50, 3))
    shapes[2] *= 3.0
    shapes[3] = 2.0 * shapes[0] - shapes[1]             # rank 3
    poses = principal_poses(shapes)
    peak = np.linalg.norm(shapes, axis=2).max(1)
    assert poses.shape == (3, 50, 3) and np.allclose(np.linalg.norm(poses, axis=2).max(1), peak.max())
    assert all(any(np.allclose(p, s * peak.max() / ps) for s, ps in zip(shapes, peak)) for p in poses)
    basis = np.linalg.qr(poses.reshape(3, -1).T)[0]
    flat = shapes.reshape(4, -1)
    assert np.abs(flat - (flat @ basis) @ basis.T).max() < 1e-9
    assert len(principal_poses(rng.normal(size=(10, 20, 3)))) == 6
