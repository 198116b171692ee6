"""Tangent frames: orthonormal, right handedness (B = w·(N × T)), T along +u, exact round trip."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from facelib_bake.frames import from_tangent, smooth_frames, tangent_frames, to_tangent, vertex_normals


def grid(n=6, mirror=False):
    """A bumpy n×n height field with UVs; mirror=True flips u (negative UV winding)."""
    y, x = np.mgrid[0:n, 0:n] / (n - 1.0)
    z = 0.1 * np.sin(3 * x) * np.cos(2 * y)
    pos = np.c_[x.ravel(), y.ravel(), z.ravel()]
    uv = np.c_[x.ravel(), y.ravel()]
    if mirror:
        uv[:, 0] = 1.0 - uv[:, 0]
    f = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            f += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    return pos, np.array(f), uv


def check_orthonormal(T, B, N, w):
    for v in (T, B, N):
        assert np.allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-9)
    assert np.allclose((T * N).sum(1), 0, atol=1e-9)
    assert np.allclose((B * N).sum(1), 0, atol=1e-9)
    assert np.allclose((T * B).sum(1), 0, atol=1e-9)
    assert set(np.unique(w)) <= {-1.0, 1.0}
    assert np.allclose(B, w[:, None] * np.cross(N, T), atol=1e-9)


@pytest.mark.parametrize("mirror", [False, True])
def test_frames_orthonormal_and_handedness(mirror):
    pos, f, uv = grid(mirror=mirror)
    T, B, N, w = tangent_frames(pos, f, None, uv)
    check_orthonormal(T, B, N, w)
    # faces wind counter-clockwise seen from +z: N points up
    assert (N[:, 2] > 0.9).all()
    # T follows +u; mirrored UVs flip T and the handedness, B still follows +v
    sign = -1.0 if mirror else 1.0
    assert (T[:, 0] * sign > 0.9).all()
    assert (B[:, 1] > 0.9).all()
    assert (w == (-1.0 if mirror else 1.0)).all()


def test_frames_without_uv_are_deterministic_and_orthonormal():
    pos, f, _ = grid()
    a = tangent_frames(pos, f, None, None)
    b = tangent_frames(pos.copy(), f.copy(), None, None)
    check_orthonormal(*a)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


def test_degenerate_uv_falls_back_to_normal_frame():
    pos, f, uv = grid()
    uv[:] = 0.5                    # every UV triangle has zero area
    T, B, N, w = tangent_frames(pos, f, None, uv)
    check_orthonormal(T, B, N, w)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_tangent_round_trip(seed):
    rng = np.random.default_rng(seed)
    pos, f, uv = grid()
    pos = pos + rng.normal(scale=0.01, size=pos.shape)
    fr = tangent_frames(pos, f, None, uv)
    d = rng.normal(size=pos.shape)
    assert np.allclose(from_tangent(to_tangent(d, fr), fr), d, atol=1e-12)


def test_smoothed_frames_stay_orthonormal_and_keep_normals():
    pos, f, uv = grid()
    fr = tangent_frames(pos, f, None, uv)
    sm = smooth_frames(fr, f, None, 10)
    check_orthonormal(*sm)
    assert np.allclose(sm[2], fr[2])
    assert np.array_equal(sm[3], fr[3])


def test_welded_normals_agree_across_a_seam():
    pos, f, uv = grid()
    # split vertex 14 into a seam copy used by half its faces
    pos2 = np.vstack([pos, pos[14]])
    f2 = f.copy()
    half = np.flatnonzero((f2 == 14).any(1))[:3]
    f2[half] = np.where(f2[half] == 14, len(pos), f2[half])
    weld = np.r_[np.arange(len(pos)), 14]
    n = vertex_normals(pos2, f2, weld)
    assert np.allclose(n[14], n[len(pos)])


def test_norm3_is_numpys_norm_bit_for_bit():
    """frames.norm3 replaces np.linalg.norm(v, axis=-1) in the bake (faster): the same bits."""
    from facelib_bake.frames import norm3
    rng = np.random.default_rng(3)
    for shape in [(7, 3), (26000, 3), (64, 64, 3)]:
        v = rng.normal(size=shape) * rng.random(shape) ** 4 * 10.0
        assert np.array_equal(norm3(v), np.linalg.norm(v, axis=-1))
