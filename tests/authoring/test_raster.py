"""Texture space: the texel convention, the GL_LINEAR sampler, rasteriser, dilation and fit."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from facelib_bake.raster import (TexelFit, bilinear_weights, dilate, fit_domain, fit_texels, footprint_mask, rasterize,
                                 sample_bilinear, texel_uv)


def gl_linear_clamp(img, u, v):
    """Reference: the OpenGL spec's GL_LINEAR with CLAMP_TO_EDGE for one sample, with
    FaceLib's rows (row 0 = top, v up): t = 1 - v."""
    H, W = img.shape[:2]
    s, t = u, 1.0 - v
    x, y = s * W - 0.5, t * H - 0.5
    i0, j0 = int(np.floor(x)), int(np.floor(y))
    a, b = x - i0, y - j0
    c = lambda i, n: min(max(i, 0), n - 1)
    t00 = img[c(j0, H), c(i0, W)]
    t10 = img[c(j0, H), c(i0 + 1, W)]
    t01 = img[c(j0 + 1, H), c(i0, W)]
    t11 = img[c(j0 + 1, H), c(i0 + 1, W)]
    return (1 - a) * (1 - b) * t00 + a * (1 - b) * t10 + (1 - a) * b * t01 + a * b * t11


def test_texel_centre_convention_round_trip():
    W, H = 8, 4
    img = np.arange(W * H, dtype=float).reshape(H, W)
    ys, xs = np.mgrid[0:H, 0:W]
    uv = texel_uv(xs.ravel(), ys.ravel(), (W, H))
    # texel (x, y) sits at u = (x+0.5)/W, v = 1 - (y+0.5)/H and samples back exactly
    assert np.allclose(uv[:, 0], (xs.ravel() + 0.5) / W)
    assert np.allclose(uv[:, 1], 1 - (ys.ravel() + 0.5) / H)
    assert np.allclose(sample_bilinear(img, uv), img.ravel())
    # v = 1 is the top row (y = 0), v = 0 the bottom row
    assert sample_bilinear(img, np.array([[0.5 / W, 1.0]]))[0] == img[0, 0]
    assert sample_bilinear(img, np.array([[0.5 / W, 0.0]]))[0] == img[H - 1, 0]


@settings(max_examples=200, deadline=None)
@given(st.floats(-0.2, 1.2), st.floats(-0.2, 1.2), st.integers(0, 1000))
def test_sampler_matches_gl_linear_clamp_to_edge(u, v, seed):
    img = np.random.default_rng(seed).normal(size=(5, 7, 2))
    got = sample_bilinear(img, np.array([[u, v]]))[0]
    assert np.allclose(got, gl_linear_clamp(img, u, v), atol=1e-12)


def test_bilinear_weights_sum_to_one():
    uv = np.random.default_rng(1).uniform(-0.1, 1.1, size=(500, 2))
    ids, w = bilinear_weights(uv, (16, 16))
    assert np.allclose(w.sum(1), 1.0) and (w >= -1e-15).all() and ids.max() < 256


def test_rasterize_interpolates_linear_field_at_texel_centres():
    # two triangles covering the whole UV square; a linear field is reproduced exactly
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    val = np.c_[uv[:, 0] * 2 + uv[:, 1], uv[:, 1] - 3 * uv[:, 0]]
    img, mask, fid = rasterize(uv, faces, val, (16, 8))
    assert mask.all() and (fid >= 0).all()
    ys, xs = np.mgrid[0:8, 0:16]
    c = texel_uv(xs, ys, (16, 8))
    want = np.stack([c[..., 0] * 2 + c[..., 1], c[..., 1] - 3 * c[..., 0]], -1)
    assert np.allclose(img, want)


def test_rasterize_texel_centre_rule():
    # a triangle covering only the lower-left texel centre of a 4x4 map
    uv = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]])
    img, mask, _ = rasterize(uv, np.array([[0, 1, 2]]), np.ones((3, 1)), (4, 4))
    assert mask.sum() == 1 and mask[3, 0]


def test_dilate_grows_one_ring_with_neighbour_mean():
    img = np.zeros((5, 5, 1))
    mask = np.zeros((5, 5), bool)
    img[2, 2] = 4.0
    mask[2, 2] = True
    out, m = dilate(img, mask, 1)
    assert m.sum() == 9 and np.allclose(out[1:4, 1:4, 0], 4.0) and out[0, 0, 0] == 0


def test_fit_reproduces_vertex_values_better_than_rasterising():
    rng = np.random.default_rng(3)
    # a fine random mesh in UV: vertices closer than a texel
    n = 20
    y, x = np.mgrid[0:n, 0:n] / (n - 1.0)
    uv = np.c_[x.ravel(), y.ravel()] * 0.8 + 0.1
    f = []
    for j in range(n - 1):
        for i in range(n - 1):
            a = j * n + i
            f += [(a, a + 1, a + n + 1), (a, a + n + 1, a + n)]
    f = np.array(f)
    val = np.c_[np.sin(9 * uv[:, 0]) * np.cos(7 * uv[:, 1]), rng.normal(scale=0.05, size=len(uv))]
    size = (32, 32)
    ras, mask, _ = rasterize(uv, f, val, size)
    ras, _ = dilate(ras, mask, 2)
    e_ras = np.abs(sample_bilinear(ras, uv) - val).max()
    img = fit_texels(uv, val, size, domain=mask | footprint_mask(uv, size))
    e_fit = np.abs(sample_bilinear(img, uv) - val).max()
    assert e_fit < 0.5 * e_ras
    # with fewer vertices than texels the fit is exact up to the smoothness term
    sparse = uv[::7]
    v2 = val[::7]
    img2 = TexelFit(sparse, size, footprint_mask(sparse, size), smooth=1e-6).solve(v2)
    assert np.abs(sample_bilinear(img2, sparse) - v2).max() < 1e-3


def test_fit_refuses_a_domain_that_misses_footprints():
    uv = np.array([[0.5, 0.5]])
    with pytest.raises(ValueError):
        TexelFit(uv, (8, 8), np.zeros((8, 8), bool))


def test_fit_between_vertices_follows_the_linear_interpolation():
    """An iris-like fan (centre still, rim moving, triangles many texels wide): vertex rows
    alone leave the texels between them to the membrane, which sags like a tent; centroid
    rows and the free texels' pull to the linear interpolation keep the map linear between
    the vertices without losing them."""
    k = 12
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    uv = np.r_[[[0.5, 0.5]], 0.5 + 0.4 * np.c_[np.cos(ang), np.sin(ang)]]
    f = np.array([(0, 1 + i, 1 + (i + 1) % k) for i in range(k)])
    val = np.r_[0.0, np.ones(k)][:, None]
    size = (32, 32)
    centroid = uv[f].mean(1)
    want = val[f].mean(1)
    plain = TexelFit(uv, size, fit_domain(uv, f, size)).solve(val)
    fit = TexelFit(uv, size, fit_domain(uv, f, size), faces=f, between=0.2, interior=1.0)
    both = fit.solve(val)
    e_plain = np.abs(sample_bilinear(plain, centroid) - want).max()
    e_both = np.abs(sample_bilinear(both, centroid) - want).max()
    assert e_plain > 0.1 and e_both < 0.02, (e_plain, e_both)
    assert np.abs(sample_bilinear(both, uv) - val).max() < 0.02
    # the fit refuses a domain that misses the centroids' footprints
    with pytest.raises(ValueError):
        TexelFit(uv, size, footprint_mask(uv, size), faces=f, between=0.2)
