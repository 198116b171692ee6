"""Bake-time surface textures: colour and normal maps taken from the user, a glb's embedded
images or an .mtl (textures.py), and wrinkle maps synthesised from the deformation maps
(wrinkles.py): the strain's sign and direction on known fields, grooves across the
compression direction."""
from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from facelib_bake.errors import FaceLibError
from facelib_bake.textures import _glb_images, check_normal_map
from facelib_bake.wrinkles import WrinkleSynth, strain


def _png(rgb: np.ndarray) -> bytes:
    b = io.BytesIO()
    Image.fromarray(rgb).save(b, format="PNG")
    return b.getvalue()


def test_glb_embedded_images_are_found(tmp_path):
    import trimesh

    col = np.zeros((8, 8, 3), np.uint8)
    col[..., 0] = 200
    nrm = np.full((8, 8, 3), (128, 128, 255), np.uint8)
    mesh = trimesh.creation.box()
    uv = np.random.default_rng(0).random((len(mesh.vertices), 2))
    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(col), normalTexture=Image.fromarray(nrm))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=mat)
    p = tmp_path / "box.glb"
    mesh.export(p)
    got = _glb_images(p)
    assert set(got) == {"color", "normal"}
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(got["color"])).convert("RGB")), col)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(got["normal"])).convert("RGB")), nrm)


def test_object_space_map_is_refused():
    flat = np.full((16, 16, 3), (128, 128, 255), np.uint8)
    check_normal_map(flat, "flat")
    obj = np.full((16, 16, 3), (255, 128, 128), np.uint8)     # +X everywhere: not tangent space
    with pytest.raises(FaceLibError) as e:
        check_normal_map(obj, "obj")
    assert e.value.code == "texture.not_tangent_normal"


def _field(k_u: float, k_v: float, n: int = 40, spacing: float = 0.1) -> np.ndarray:
    """Map texels with D_T = k_u·(arc length along u), D_B = k_v·(along v), A = 1."""
    y, x = np.mgrid[0:n, 0:n].astype(float)
    img = np.zeros((n, n, 4))
    img[..., 0] = k_u * (x - n / 2) * spacing
    img[..., 1] = k_v * -(y - n / 2) * spacing      # v up
    img[..., 3] = 1.0
    return img


def test_strain_sign_and_direction():
    e = strain(_field(-0.1, 0.0), 0.1)               # squeezed along u only
    assert np.allclose(e[..., 0, 0], -0.1) and np.allclose(e[..., 1, 1], 0.0)
    s = -(e[..., 0, 0] + e[..., 1, 1]) / 2           # the runtime's wrinkle factor
    assert (s > 0).all()
    assert (-(strain(_field(0.1, 0.1), 0.1)[..., 0, 0] + 0.1) / 2 < 0).all()


def test_grooves_run_across_the_compression():
    synth = WrinkleSynth(spacing=0.1, mm_unit=10.0)  # cm, 1 mm texels
    synth.add(_field(-0.1, 0.0).astype(np.float32))  # compressed along u: lines along v
    comp, stre, summary = synth.finish()
    assert summary["compressed_regions"] == 1 and summary["stretched_regions"] == 0
    n = comp.astype(float) / 127.5 - 1.0
    inner = n[10:-10, 10:-10]
    assert np.abs(inner[..., 0]).max() > 0.2         # the normal tilts along u (grooves across u)
    assert np.abs(inner[..., 1]).max() < 0.02        # not along v
    assert np.allclose(stre, (128, 128, 255), atol=1)  # nothing stretched: flat
