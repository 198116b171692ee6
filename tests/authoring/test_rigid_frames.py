"""The mouth's rigid parts displace in the model axes (_DNORMAL, _DTANGENT), not their surface
frame: a tooth curves within a texel, and one rigid motion in frames that turn by up to 160°
between vertices sharing texels asks one texel for opposite values (ICT 256² jawOpen: 51%)."""
import numpy as np
import pytest

import facelib_bake.bake as bk
import facelib_bake.parts.rigid as rigid_parts
from facelib_bake.frames import from_tangent, norm3
from facelib_bake.mesh.load import FaceMesh
from facelib_bake.package.check import check_package
from facelib_bake.package.exr import read_map
from facelib_bake.package.glb import displacement_frame, read_glb
from facelib_bake.raster import sample_bilinear
from facelib_bake.refine import refine_attributes


def _sheet_and_tooth():
    """A skin sheet (the face) and a small sphere (part M_Teeth), with the sheet's vertices first."""
    import trimesh

    n = 9
    g = np.linspace(0, 1, n)
    X, Y = np.meshgrid(g, g)
    P = np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)]
    uv = np.c_[0.05 + 0.55 * X.ravel(), 0.05 + 0.55 * Y.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    F = np.r_[np.c_[idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()],
              np.c_[idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()]]
    sph = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    P = np.r_[P, sph.vertices + [0.5, 0.5, -0.3]]
    uv = np.r_[uv, 0.75 + sph.vertices[:, :2]]
    part = np.r_[np.zeros(len(F)), np.ones(len(sph.faces))].astype(np.int32)
    F = np.r_[F, sph.faces + n * n]
    return FaceMesh(P, F, uv, part, ["skin", "M_Teeth"], np.arange(len(P), dtype=np.int64)), n * n


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """The same jaw-like source (the tooth turned rigidly, the sheet bent) baked at 16² with the
    tooth in the model axes and, for comparison, everything in its shading frame (RIGID_KINDS
    and DISP_SMOOTH emptied: the package before the displacement frame)."""
    mesh, ns = _sheet_and_tooth()
    d = np.zeros_like(mesh.positions)
    d[:ns, 2] = 0.1 * np.sin(3 * mesh.positions[:ns, 0])
    th = 0.2
    R = np.array([[1, 0, 0], [0, np.cos(th), -np.sin(th)], [0, np.sin(th), np.cos(th)]])
    pc = mesh.positions[ns:] - [0.5, 0.8, -0.3]
    d[ns:] = pc @ R.T - pc
    out = {}
    for label, kinds in (("model", bk.RIGID_KINDS), ("surface", ())):
        pkg = tmp_path_factory.mktemp(label) / "t.facepkg"
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(bk, "RIGID_KINDS", kinds)
            mp.setattr(rigid_parts, "RIGID_KINDS", kinds)
            if not kinds:
                mp.setattr(bk, "DISP_SMOOTH", ())
            out[label] = (pkg, bk.bake_package(mesh, [("jaw", d, {})], pkg, map_size=16, validate=False,
                                               parts="off", wrinkles="off"))
    return mesh, ns, d, out


def test_rigid_part_displaces_in_the_model_axes(baked):
    mesh, ns, d, out = baked
    pkg, summary = out["model"]
    attrs, _, _ = read_glb(pkg / "geometry/lod0.glb")
    tooth = attrs["_MATERIAL"] == 1 if "_MATERIAL" in attrs else norm3(attrs["POSITION"] - [0.5, 0.5, -0.3]) < 0.06
    assert tooth.any() and (~tooth).any()
    # the tooth: model axes; the skin: its surface frame, smoothed further than the shading
    # frame (bake.DISP_SMOOTH); NORMAL stays the surface's for shading
    assert np.allclose(attrs["_DNORMAL"][tooth], [0, 0, 1]) and np.allclose(attrs["_DTANGENT"][tooth], [1, 0, 0, 1])
    assert (np.einsum("ij,ij->i", attrs["_DNORMAL"][~tooth], attrs["NORMAL"][~tooth]) > 0.7).all()
    assert np.abs(attrs["NORMAL"][tooth] @ [0, 0, 1]).min() < 0.5
    # read back as the runtime does (the displacement frame), against the source: the stored error
    rgba, _ = read_map(pkg / "maps/jaw.exr")
    got = from_tangent(sample_bilinear(rgba[:, :, :3] * rgba[:, :, 3:4], attrs["TEXCOORD_1"]), displacement_frame(attrs))
    from scipy.spatial import cKDTree
    near = cKDTree(mesh.positions).query(attrs["POSITION"])[1]
    rel = norm3(got - d[near]).max() / norm3(d).max()
    assert rel == pytest.approx(summary["worst_rel_max"], rel=0.02, abs=1e-3)
    assert not [f for f in check_package(pkg) if f.severity == "error" and f.code.startswith("glb")]


def test_model_axes_beat_the_surface_frames_on_a_curved_rigid_part(baked):
    _, _, _, out = baked
    model, surface = out["model"][1], out["surface"][1]
    attrs, _, _ = read_glb(out["surface"][0] / "geometry/lod0.glb")
    assert "_DNORMAL" not in attrs and "_DTANGENT" not in attrs      # nothing rigid: the contract as before
    # measured: 4.6% / 0.9% against 18% / 3.7% rel max / rel RMS
    assert model["worst_rel_max"] < 0.5 * surface["worst_rel_max"]
    assert model["map_errors"]["jaw"]["rel_rms"] < 0.5 * surface["map_errors"]["jaw"]["rel_rms"]


def test_refine_keeps_the_displacement_frame(baked):
    pkg = baked[3]["model"][0]
    attrs, faces, _ = read_glb(pkg / "geometry/lod0.glb")
    fine, _, _ = refine_attributes(attrs, faces)
    T, B, N = displacement_frame(fine)
    assert np.allclose(norm3(N), 1) and np.abs((T * N).sum(1)).max() < 1e-9
    axes = lambda a: np.isclose(a["_DNORMAL"], [0, 0, 1], atol=1e-12).all(1) & np.isclose(a["_DTANGENT"], [1, 0, 0, 1]).all(1)
    assert axes(fine).sum() > axes(attrs).sum() > 0       # the split tooth keeps the model axes


def test_rigid_parts_get_no_wrinkles():
    """The rigid parts' maps hold a rigid motion in the model axes, not skin strain: the wrinkle
    synthesis skips their texels (WrinkleSynth(skip=))."""
    from facelib_bake.wrinkles import WrinkleSynth

    H = W = 48
    rgba = np.zeros((H, W, 4), np.float32)
    rgba[..., 0] = -0.1 * np.arange(W)[None, :] * 0.1          # squeezed along u, 10% strain
    rgba[..., 3] = 1.0
    skip = np.zeros((H, W), bool)
    skip[:, W // 2:] = True
    _, comp, _ = WrinkleSynth(0.1, 10.0).regions(rgba)
    _, comp_skip, _ = WrinkleSynth(0.1, 10.0, skip=skip).regions(rgba)
    assert len(comp) == 1 and len(comp_skip) == 1
    assert comp[0][0][1].stop == W and comp_skip[0][0][1].stop <= W // 2     # the region ends where the skip starts


def test_unnamed_teeth_found_behind_the_lips(tmp_path):
    """A mesh that names no part (an OBJ without usemtl lines): the tooth is found as the small
    piece behind the lips (parts/rigid.py, the muscles' test) and displaces in the model axes;
    without landmarks nothing is found and it keeps its surface frame."""
    import trimesh

    n = 25
    g = np.linspace(0, 1, n)
    X, Y = np.meshgrid(g, g)
    idx = np.arange(n * n).reshape(n, n)
    F = np.r_[np.c_[idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()],
              np.c_[idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()]]
    sph = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    P = np.r_[np.c_[X.ravel(), Y.ravel(), np.zeros(n * n)], sph.vertices + [0.5, 0.45, -0.1]]
    uv = np.r_[np.c_[0.05 + 0.55 * X.ravel(), 0.05 + 0.55 * Y.ravel()], 0.75 + sph.vertices[:, :2]]
    F = np.r_[F, sph.faces + n * n]
    mesh = FaceMesh(P, F, uv, np.zeros(len(F), np.int32), ["material_0"], np.arange(len(P), dtype=np.int64))
    d = np.zeros_like(P)
    d[: n * n, 2] = 0.05 * np.sin(3 * P[: n * n, 0])
    d[n * n:, 1] = -0.05                               # the tooth drops with the jaw
    # eyes (36-47) 0.3 apart, the mouth (48-67) under them, the tooth's centre 0.1 behind it
    lm = {i: np.array([0.35, 0.75, 0.0]) for i in range(36, 42)}
    lm |= {i: np.array([0.65, 0.75, 0.0]) for i in range(42, 48)}
    lm |= {i: np.array([0.5, 0.45, 0.0]) for i in range(48, 68)}
    tooth = None
    for given in (lm, None):
        pkg = tmp_path / f"t{given is None}.facepkg"
        s = bk.bake_package(mesh, [("jaw", d, {})], pkg, map_size=32, validate=False, parts="off",
                            wrinkles="off", landmarks=given)
        attrs, _, _ = read_glb(pkg / "geometry/lod0.glb")
        tooth = attrs["POSITION"][:, 2] < -0.01
        axes = np.isclose(attrs["_DNORMAL"], [0, 0, 1]).all(1) & np.isclose(attrs["_DTANGENT"], [1, 0, 0, 1]).all(1)
        if given is not None:
            assert tooth.sum() > 100 and axes[tooth].all() and not axes[~tooth].any()
            assert any("found as the pieces behind the lips" in x for x in s["notes"])
        else:
            assert not axes[tooth].all()
