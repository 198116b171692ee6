"""The bake's other sources (sources.py) on ICT-FaceKit's face part: a vector displacement
map round trip, a painted mask splitting a symmetric shape, re-topologised targets."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from facelib_bake.errors import FaceLibError
from facelib_bake.frames import from_tangent, tangent_frames, to_tangent
from facelib_bake.mesh.load import load_mesh, load_target
from facelib_bake.raster import fit_texels, footprint_mask, rasterize, sample_bilinear
from facelib_bake.sources import mask_weight, parse_axes, retopo_source, vdm_source

SIZE = (256, 256)
MOVE = 1e-6


@pytest.fixture(scope="session")
def face(ict_dir):
    full = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    mesh, used = full.submesh(["M_Face"])
    shapes = {n: load_target(ict_dir / f"{n}.obj", full).positions[used] - mesh.positions
              for n in ("mouthSmile_L", "mouthSmile_R")}
    frames = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
    return mesh, shapes, frames


def _bake(mesh, uv, values):
    """The baker's texel fit over the UV triangles (as bake.py does it)."""
    domain = rasterize(uv, mesh.faces, np.zeros((len(uv), 1)), SIZE)[1] | footprint_mask(uv, SIZE)
    return fit_texels(uv, values, SIZE, domain=domain)


def _rel(got, want):
    moving = np.linalg.norm(want, axis=1) > MOVE
    err = np.linalg.norm(got - want, axis=1)[moving]
    peak = np.linalg.norm(want, axis=1).max()
    return float(np.sqrt((err ** 2).mean()) / peak), float(err.max() / peak)


def _write_exr(path, rgb, half=False):
    import OpenEXR

    arr = np.ascontiguousarray(rgb.astype(np.float16 if half else np.float32))
    key = "RGBA" if arr.shape[2] == 4 else "RGB"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {key: arr}).write(str(path))


# ---- vector displacement maps -------------------------------------------------------------

@pytest.fixture(scope="session")
def smile_vdm(face, tmp_path_factory):
    """mouthSmile_L baked as a tangent-space VDM over TEXCOORD_0 (what a sculpting app exports)."""
    mesh, shapes, frames = face
    tan = to_tangent(shapes["mouthSmile_L"], frames)
    img = _bake(mesh, mesh.uv, tan)
    d = tmp_path_factory.mktemp("vdm")
    _write_exr(d / "smile.exr", img)
    _write_exr(d / "smile_half.exr", img, half=True)
    flipped = img.copy()
    flipped[:, :, 1] *= -1
    _write_exr(d / "smile_flip_y.exr", flipped)
    _write_exr(d / "smile_alpha.exr", np.concatenate([img, np.full(img.shape[:2] + (1,), 0.5)], axis=2))
    return d, img


def test_vdm_round_trip(face, smile_vdm):
    mesh, shapes, frames = face
    d, img = smile_vdm
    name, disp, meta = vdm_source("smile", d / "smile.exr", mesh, frames)
    assert name == "smile" and meta["source"] == "vdm" and meta["resolution"] == [256, 256]
    # exactly what the map holds at each vertex, through the frames
    assert np.abs(disp - from_tangent(sample_bilinear(img, mesh.uv), frames)).max() < 1e-5
    rms, mx = _rel(disp, shapes["mouthSmile_L"])
    print(f"VDM round trip at 256²: rel RMS {rms:.4f}, rel max {mx:.4f}")
    assert rms < 0.01 and mx < 0.25
    # half-precision files read the same within half's resolution
    _, dh, _ = vdm_source("smile", d / "smile_half.exr", mesh, frames)
    assert np.abs(dh - disp).max() < 2e-3 * np.abs(disp).max()


def test_vdm_axes_conventions(face, smile_vdm):
    mesh, shapes, frames = face
    d, _ = smile_vdm
    _, ref, _ = vdm_source("s", d / "smile.exr", mesh, frames)
    _, fixed, _ = vdm_source("s", d / "smile_flip_y.exr", mesh, frames, axes="flip-y")
    _, wrong, _ = vdm_source("s", d / "smile_flip_y.exr", mesh, frames)
    assert np.abs(fixed - ref).max() < 1e-6
    assert _rel(wrong, ref)[0] > 0.05          # the convention matters, and is caught
    assert np.array_equal(parse_axes("T,N,-B"), [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    for bad in ("T,B", "T,T,N", "X,Y,Z"):
        with pytest.raises(FaceLibError) as e:
            parse_axes(bad)
        assert e.value.code == "usage"


def test_vdm_alpha_weights(face, smile_vdm):
    mesh, _, frames = face
    d, _ = smile_vdm
    _, ref, _ = vdm_source("s", d / "smile.exr", mesh, frames)
    _, half, _ = vdm_source("s", d / "smile_alpha.exr", mesh, frames)
    assert np.abs(half - 0.5 * ref).max() < 1e-5


def test_vdm_bad_files(face, tmp_path):
    mesh, _, frames = face
    (tmp_path / "text.exr").write_text("not an exr")
    with pytest.raises(FaceLibError) as e:
        vdm_source("x", tmp_path / "text.exr", mesh, frames)
    assert e.value.code == "vdm.unreadable"
    import OpenEXR
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.zeros((4, 4), np.float32)}).write(str(tmp_path / "y.exr"))
    with pytest.raises(FaceLibError) as e:
        vdm_source("x", tmp_path / "y.exr", mesh, frames)
    assert e.value.code == "vdm.channels"
    nan = np.zeros((4, 4, 3), np.float32)
    nan[1, 1, 0] = np.nan
    _write_exr(tmp_path / "nan.exr", nan)
    with pytest.raises(FaceLibError) as e:
        vdm_source("x", tmp_path / "nan.exr", mesh, frames)
    assert e.value.code == "vdm.nonfinite"
    with pytest.raises(FaceLibError) as e:
        vdm_source("x", tmp_path / "missing.exr", mesh, frames)
    assert e.value.code == "input.missing"


# ---- masks ------------------------------------------------------------------------------

def test_mask_splits_a_symmetric_shape(face, tmp_path):
    """Smile left + smile right is symmetric; a mask white over the subject's left (+X, which
    is u > 0.5 on ICT's face tile) with a short ramp at the midline gives the left half."""
    from PIL import Image

    mesh, shapes, _ = face
    both = shapes["mouthSmile_L"] + shapes["mouthSmile_R"]
    W = 256
    u = (np.arange(W) + 0.5) / W
    ramp = np.clip((u - 0.5) / 0.02 + 0.5, 0.0, 1.0)         # 0 left of u=0.49, 1 right of u=0.51
    img = np.tile(np.round(ramp * 255).astype(np.uint8), (64, 1))
    Image.fromarray(img, "L").save(tmp_path / "left.png")
    w = mask_weight(tmp_path / "left.png", mesh)
    assert w.shape == (mesh.n_vertices,) and w.min() >= 0 and w.max() <= 1
    x = mesh.positions[:, 0]
    left, right = x > 1.0, x < -1.0
    assert np.all(w[left] > 0.999) and np.all(w[right] < 1e-3)
    split = both * w[:, None]
    assert np.abs(split[right]).max() < 1e-3 * np.abs(both).max()
    assert np.abs(split[left] - both[left]).max() < 1e-3 * np.abs(both).max()
    # 16-bit and colour PNGs read the same weights
    Image.fromarray((np.tile(ramp, (64, 1)) * 65535).astype(np.uint16)).save(tmp_path / "left16.png")
    assert np.abs(mask_weight(tmp_path / "left16.png", mesh) - w).max() < 1e-2
    Image.fromarray(np.stack([img] * 3, axis=2), "RGB").save(tmp_path / "leftrgb.png")
    assert np.abs(mask_weight(tmp_path / "leftrgb.png", mesh) - w).max() < 1e-2


def test_mask_bad_file(face, tmp_path):
    mesh = face[0]
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with pytest.raises(FaceLibError) as e:
        mask_weight(tmp_path / "bad.png", mesh)
    assert e.value.code == "mask.unreadable"
    with pytest.raises(FaceLibError) as e:
        mask_weight(tmp_path / "bad.png", replace(mesh, uv=None))
    assert e.value.code == "uv.missing"


# ---- re-topologised targets ---------------------------------------------------------------

def _write_obj(path, V, F, UV, material="M_Face"):
    with open(path, "w") as fh:
        np.savetxt(fh, V, fmt="v %.9f %.9f %.9f")
        np.savetxt(fh, UV, fmt="vt %.9f %.9f")
        fh.write(f"usemtl {material}\n")
        np.savetxt(fh, np.repeat(F + 1, 2, axis=1), fmt="f %d/%d %d/%d %d/%d")


@pytest.fixture(scope="session")
def subdivided_smile(face, tmp_path_factory):
    """mouthSmile_L's face part, each triangle split in four (midpoints, UVs interpolated)."""
    import trimesh

    mesh, shapes, _ = face
    V, F, attr = trimesh.remesh.subdivide(mesh.positions + shapes["mouthSmile_L"], mesh.faces,
                                          vertex_attributes={"uv": mesh.uv})
    path = tmp_path_factory.mktemp("retopo") / "smile_sub.obj"
    _write_obj(path, V, F, attr["uv"])
    return path, V, F, attr["uv"]


def test_retopo_subdivided_target_gives_the_same_map(face, subdivided_smile):
    mesh, shapes, frames = face
    path, V, F, _ = subdivided_smile
    assert len(F) == 4 * len(mesh.faces)
    name, disp, meta = retopo_source("mouthSmile_L", path, mesh)
    truth = shapes["mouthSmile_L"]
    assert meta["uncovered"] == 0 and meta["source"] == "blendshape"
    # the midpoint subdivision keeps the target surface: exact up to the OBJ's 9 digits
    assert np.abs(disp - truth).max() < 1e-6
    a = _bake(mesh, mesh.uv, to_tangent(truth, frames))
    b = _bake(mesh, mesh.uv, to_tangent(disp, frames))
    diff = np.abs(a - b).max() / np.abs(a).max()
    print(f"retopo (subdivided) map vs original map: max texel difference {diff:.2e} of the map's peak")
    assert diff < 1e-5


def test_retopo_remeshed_target(face, tmp_path):
    """A target that shares no vertex with the neutral: mouthSmile_L re-meshed as a regular
    grid in UV space (one vertex per texel centre of its 256² position map, two triangles per
    grid square, none bridging the eyelid and lip slits), like a scan re-meshed onto the
    neutral's UV layout. What it gives differs from the original by the grid's own surface
    error: small almost everywhere, large only where the neutral packs more vertices into a
    texel than the grid can resolve (nostrils, lid and lip slits)."""
    mesh, shapes, _ = face
    n = 256
    pos_map, covered, _ = rasterize(mesh.uv, mesh.faces, mesh.positions + shapes["mouthSmile_L"], (n, n))
    ids = np.full((n, n), -1)
    ids[covered] = np.arange(covered.sum())
    ys, xs = np.nonzero(covered)
    V = pos_map[covered]
    UV = np.stack([(xs + 0.5) / n, 1.0 - (ys + 0.5) / n], axis=1)
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, :-1], ids[1:, 1:]
    tris = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    tris = tris[(tris >= 0).all(1)]
    edge = np.max([np.linalg.norm(V[tris[:, i]] - V[tris[:, j]], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
    tris = tris[edge < 4 * np.median(edge)]
    out = tmp_path / "grid.obj"
    _write_obj(out, V, tris, UV)
    # the grid stops up to one texel (1/256) short of the chart borders
    name, disp, meta = retopo_source("mouthSmile_L", out, mesh, tolerance=1.0 / n)
    from scipy.spatial import cKDTree
    shared = (cKDTree(V).query(mesh.positions + shapes["mouthSmile_L"])[0] < 1e-6).mean()
    rms, mx = _rel(disp, shapes["mouthSmile_L"])
    truth = shapes["mouthSmile_L"]
    moving = np.linalg.norm(truth, axis=1) > MOVE
    rel = np.linalg.norm(disp - truth, axis=1)[moving] / np.linalg.norm(truth, axis=1).max()
    print(f"retopo (UV grid {n}², {len(tris)} triangles, {shared:.1%} of the neutral's vertices among its own, "
          f"{meta['uncovered']} uncovered): rel RMS {rms:.4f}, rel max {mx:.4f}, median {np.median(rel):.4f}, "
          f"90th percentile {np.percentile(rel, 90):.4f}")
    assert shared < 0.01
    assert meta["uncovered"] <= 0.05 * mesh.n_vertices
    assert np.median(rel) < 0.005 and np.percentile(rel, 90) < 0.05


def test_retopo_rejects_other_uvs(face, subdivided_smile, tmp_path):
    mesh = face[0]
    _, V, F, UV = subdivided_smile
    _write_obj(tmp_path / "shifted.obj", V, F, UV * 0.5 + 0.6)
    with pytest.raises(FaceLibError) as e:
        retopo_source("x", tmp_path / "shifted.obj", mesh)
    assert e.value.code == "target.uv_mismatch"
    with open(tmp_path / "nouv.obj", "w") as fh:
        np.savetxt(fh, V, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, F + 1, fmt="f %d %d %d")
    with pytest.raises(FaceLibError) as e:
        retopo_source("x", tmp_path / "nouv.obj", mesh)
    assert e.value.code == "target.no_uv"


def test_bake_cli_other_sources(demo_face_dir, tmp_path):
    """`facelib-bake bake --vdm --mask --retopo-target` on the default face: a VDM exported
    from the smile, the symmetric smile masked to its left half, the smile re-meshed by
    subdivision; each comes out as the map of what it describes."""
    import json

    import trimesh
    from PIL import Image

    from facelib_bake.cli import main
    from facelib_bake.package.exr import read_map

    mesh = load_mesh(demo_face_dir / "neutral.obj")
    tg = {n: load_target(demo_face_dir / "targets" / f"{n}.obj", mesh).positions - mesh.positions
          for n in ("mouthSmile_L", "mouthSmile_R")}
    fr = tangent_frames(mesh.positions, mesh.faces, None, mesh.uv, weld=mesh.weld)
    _write_exr(tmp_path / "both.exr", _bake(mesh, mesh.uv, to_tangent(tg["mouthSmile_L"] + tg["mouthSmile_R"], fr)))
    # the subject's left (+X) is u > 0.5 on this face's UVs
    assert np.corrcoef(mesh.uv[:, 0], mesh.positions[:, 0])[0, 1] > 0.5
    u = (np.arange(256) + 0.5) / 256
    Image.fromarray(np.tile(np.round(np.clip((u - 0.5) / 0.02 + 0.5, 0, 1) * 255).astype(np.uint8), (16, 1)),
                    "L").save(tmp_path / "left.png")
    V, F, attr = trimesh.remesh.subdivide(mesh.positions + tg["mouthSmile_L"], mesh.faces,
                                          vertex_attributes={"uv": mesh.uv})
    _write_obj(tmp_path / "smile_sub.obj", V, F, attr["uv"], material=mesh.parts[0])
    pkg = tmp_path / "x.facepkg"
    assert main(["bake", str(demo_face_dir / "neutral.obj"), "-b", str(demo_face_dir / "targets" / "mouthSmile_L.obj"),
                 "--vdm", f"bothVdm={tmp_path / 'both.exr'}", "--mask", f"bothVdm={tmp_path / 'left.png'}",
                 "--retopo-target", f"smileRetopo={tmp_path / 'smile_sub.obj'}",
                 "--out", str(pkg), "--map-size", "128", "-q"]) == 0
    doc = json.loads((pkg / "package.json").read_text())
    maps = {m["name"]: m for m in doc["maps"]}
    assert maps["bothVdm"]["source"] == "vdm" and maps["smileRetopo"]["source"] == "blendshape"
    img = {n: read_map(pkg / maps[n]["file"])[0] for n in ("mouthSmile_L", "bothVdm", "smileRetopo")}
    pre = {n: a[:, :, :3] * a[:, :, 3:4] for n, a in img.items()}
    peak = np.abs(pre["mouthSmile_L"]).max()
    # the re-meshed smile bakes into the smile's own map (half precision)
    assert np.abs(pre["smileRetopo"] - pre["mouthSmile_L"]).max() < 2e-3 * peak
    # the masked symmetric VDM peaks like the one-sided smile (unmasked it would too, so the
    # left/right split itself is tested on vertices in test_mask_splits_a_symmetric_shape)
    assert abs(maps["bothVdm"]["max_displacement"] - maps["mouthSmile_L"]["max_displacement"]) < 0.02 * peak
    assert main(["check", str(pkg)]) == 0
