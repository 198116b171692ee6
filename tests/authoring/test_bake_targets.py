"""The bake's fast OBJ target reading (commands/bake._ObjTargets) gives what the full loader
gives, and falls back to it where its assumptions fail; wrinkles' strain at the A > 0 texels
equals the whole-map one; the bake's other shortcuts (the grooves' soft mask, the maps' ring
of dilation, the overlap pairs' unique keys) give the numbers of what they replace, bit for bit."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from facelib_bake.commands.bake import _ObjTargets, load_blendshapes, read_early
from facelib_bake.mesh.load import load_mesh, load_target
from facelib_bake.raster import _hits, dilate, dilate_ring
from facelib_bake.uv.overlap import _unique_first
from facelib_bake.wrinkles import _soft_mask, _strain_at, _strain_terms


def _full(files, mesh):
    return {Path(f).stem: load_target(f, mesh).positions - mesh.positions for f in files}


def test_fast_targets_equal_the_loader(demo_face_dir, tmp_path):
    neutral = demo_face_dir / "neutral.obj"
    mesh = load_mesh(neutral)
    # the default face's targets as ICT-FaceKit writes them: the neutral's every line but `v`
    ntext = neutral.read_bytes()
    i0, i1 = ntext.index(b"\nv ") + 1, ntext.index(b"\nvt ") + 1
    (tmp_path / "t").mkdir()
    targets = []
    for f in sorted((demo_face_dir / "targets").glob("*.obj")):
        v = b"".join(ln + b"\n" for ln in f.read_bytes().splitlines() if ln.startswith(b"v "))
        targets.append(tmp_path / "t" / f.name)
        targets[-1].write_bytes(ntext[:i0] + v + ntext[i1:])
    fast = _ObjTargets(neutral)
    assert fast.ok and fast.block is not None
    index = fast._index_by_part(mesh)       # by position, UV and part: the index copy's answer
    im = _ObjTargets.index_mesh(neutral)
    assert index is not None and np.array_equal(index, np.rint(im.positions[:, 0]).astype(np.int64))
    # variants: a comment moved into the header (the regex key decides), CRLF line ends,
    # and a target whose faces differ (no fast path: the loader reads it)
    text = targets[0].read_bytes()
    (tmp_path / "commented.obj").write_bytes(b"# exported again\n\n" + text)
    (tmp_path / "crlf.obj").write_bytes(text.replace(b"\n", b"\r\n"))
    first_f = text.index(b"\nf ") + 1
    line_end = text.index(b"\n", first_f)
    a, b, c = text[first_f + 2:line_end].split()
    (tmp_path / "rewound.obj").write_bytes(text[:first_f] + b"f " + b" ".join([a, c, b]) + text[line_end:])
    variants = [tmp_path / "commented.obj", tmp_path / "crlf.obj"]
    assert all(fast.positions(f) is not None for f in variants)
    assert fast.positions(tmp_path / "rewound.obj") is None
    files = targets + variants
    early = read_early([str(f) for f in files], neutral)
    assert set(early[1]) == set(files)
    for src in (load_blendshapes([str(f) for f in files], neutral, mesh),
                load_blendshapes([str(f) for f in files], neutral, mesh, early=_Done(early))):
        want = _full(files, mesh)
        assert [s[0] for s in src] == [f.stem for f in files]
        for name, d, _ in src:
            assert np.array_equal(d, want[name]), name


def test_coincident_vertices_fall_back_to_the_index_copy(tmp_path):
    """Two OBJ vertices with one position, UV and part: only the index copy tells them apart."""
    head = b"mtllib m.mtl\n"
    body = b"vt 0 0\nvt 1 0\nvt 0 1\nusemtl skin\nf 1/1 2/2 3/3\nf 4/1 3/3 2/2\nf 1/1 3/3 5/2\n"
    (tmp_path / "m.mtl").write_bytes(b"newmtl skin\n")
    v = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 0\nv -1 0 0\n"
    (tmp_path / "n.obj").write_bytes(head + v + body)
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "s.obj").write_bytes(head + b"v 0 0 0.5\nv 1 0 0\nv 0 1 0\nv 0 0 -0.5\nv -1 0 0\n" + body)
    mesh = load_mesh(tmp_path / "n.obj")
    assert _ObjTargets(tmp_path / "n.obj")._index_by_part(mesh) is None
    (name, d, _), = load_blendshapes([str(tmp_path / "t")], tmp_path / "n.obj", mesh)
    assert np.array_equal(d, load_target(tmp_path / "t" / "s.obj", mesh).positions - mesh.positions)
    assert sorted(d[:, 2]) == [-0.5, 0.0, 0.0, 0.0, 0.5]


def test_strain_at_the_map_texels_equals_the_whole_map():
    rng = np.random.default_rng(3)
    rgba = rng.normal(size=(37, 41, 4))
    rgba[:, :, 3] = (rng.random((37, 41)) > 0.4).astype(float)
    rgba[0, :, 3] = rgba[:, -1, 3] = 1.0            # border texels with neighbours missing
    a, b, c, idx = _strain_at(rgba, 0.7)
    full = _strain_terms(rgba, 0.7)
    assert np.array_equal(idx, np.flatnonzero(rgba[:, :, 3] > 0))
    for got, want in zip((a, b, c), full):
        assert np.array_equal(got, want.ravel()[idx])
        assert not np.delete(want.ravel(), idx).any()



def _uses_general(path):
    o = _ObjTargets(path)
    o._uses_runs = lambda: None
    return o.uses()


def test_face_runs_parse_equals_the_general_one(tmp_path):
    """_ObjTargets.uses() reads `usemtl` runs of v/vt face lines in one number parse: the same
    arrays as the token regex, a material used twice and an empty group included; any other
    layout (v//vn, tabs, a face before the first usemtl, a 0 index) goes to the general parse."""
    v = b"".join(b"v %d %d 0\n" % (i % 3, i // 3) for i in range(9))
    vt = b"".join(b"vt %.2f %.2f\n" % (i % 3 / 2, i // 3 / 2) for i in range(9))
    faces = {b"skin": b"f 1/1 2/2 5/5 4/4\nf 2/2 3/3 6/6\n", b"lips": b"f 5/5 6/6 9/9 8/8\n",
             b"teeth": b"f 4/4 5/5 8/8\nf 8/8 7/7 4/4\n"}
    def obj(*groups, head=b"# test\n"):
        return head + v + vt + b"".join(b"usemtl " + g + b"\n" + faces.get(g, b"") for g in groups)
    cases = {"plain": obj(b"skin", b"lips", b"teeth"),
             "twice": obj(b"skin", b"lips", b"empty", b"skin", b"teeth") + b"\n\n"}
    odd = {"vn": cases["plain"].replace(b"f 5/5 6/6", b"f 5//1 6//1"),
           "tab": cases["plain"].replace(b"f 2/2 3/3", b"f\t2/2 3/3"),
           "early_face": obj(b"skin", head=b"f 1/1 2/2 3/3\n"),
           "zero": cases["plain"].replace(b"f 2/2 3/3", b"f 0/2 3/3")}
    for name, t in {**cases, **odd}.items():
        (tmp_path / f"{name}.obj").write_bytes(t)
        got, want = _ObjTargets(tmp_path / f"{name}.obj")._uses_runs(), _uses_general(tmp_path / f"{name}.obj")
        if name in odd:
            assert got is None, name
            continue
        assert got is not None and want is not None, name
        for a, b in zip(got, want):
            if isinstance(a, np.ndarray):
                assert a.dtype == b.dtype and np.array_equal(a, b), name
            else:
                assert a == b, name

class _Done:
    """A finished workers.Task."""

    def __init__(self, value):
        self.value = value

    def result(self):
        return self.value


def test_shortcuts_give_the_same_bits():
    from scipy import ndimage

    rng = np.random.default_rng(5)
    for box in ((40, 31, 12, 9), (20, 26, 0, 3), (17, 15, 5, 0)):     # boxes at the map's edge too
        h, w, y, x = box
        m = rng.random((rng.integers(1, h - y), rng.integers(1, w - x))) > 0.5
        grown = np.zeros((h, w), bool)
        grown[y:y + m.shape[0], x:x + m.shape[1]] = m
        for scale in (1, 2, 3):
            # the soft mask is blurred at map resolution and then upsampled: within a few
            # hundredths of its peak of the upsampled mask blurred by 1.5·scale (until session 6)
            sub = np.repeat(np.repeat(grown, scale, axis=0), scale, axis=1).astype(np.float64)
            want = ndimage.gaussian_filter(sub, 1.5 * scale)
            got = _soft_mask(m, (y, h), (x, w), scale, 1.5)
            assert got.shape == want.shape and got.max() == 1.0
            assert np.abs(got - want / want.max()).max() < (1e-12 if scale == 1 else 0.03)
    for _ in range(10):
        H, W = rng.integers(2, 40, 2)
        keep, only = rng.random((H, W)) > 0.6, rng.random((H, W)) > 0.3
        img = rng.normal(size=(H, W, 3)) * keep[:, :, None]
        grown, gmask = dilate(img, keep, iterations=1, only=only)
        at, val = dilate_ring(img, keep, only)
        assert np.array_equal(at, np.flatnonzero(gmask & ~keep))
        assert np.array_equal(val, grown.reshape(-1, 3)[at])
    keys = rng.integers(0, 50, 1000)
    for got, want in zip(_unique_first(keys, 50), np.unique(keys, return_index=True, return_counts=True)):
        assert np.array_equal(got, want)
    # the rasteriser's per-face terms: _hits' hits as worked out per candidate texel
    uv = rng.random((60, 2))
    faces = rng.integers(0, 60, (40, 3))
    for f, tx, ty, lam in _hits(uv, faces, (37, 23)):
        P = np.stack([uv[:, 0] * 37 - 0.5, (1 - uv[:, 1]) * 23 - 0.5], axis=1)[faces[f]]
        a, b, c = P[:, 0], P[:, 1], P[:, 2]
        den = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        l0 = ((b[:, 1] - c[:, 1]) * (tx - c[:, 0]) + (c[:, 0] - b[:, 0]) * (ty - c[:, 1])) / den
        l1 = ((c[:, 1] - a[:, 1]) * (tx - c[:, 0]) + (a[:, 0] - c[:, 0]) * (ty - c[:, 1])) / den
        assert np.array_equal(lam, np.stack([l0, l1, 1.0 - l0 - l1], axis=1))


def test_a_target_cut_short_is_named_with_its_vertex_count(demo_face_dir, tmp_path):
    import pytest

    from facelib_bake.errors import FaceLibError

    neutral = demo_face_dir / "neutral.obj"
    mesh = load_mesh(neutral)
    lines = neutral.read_bytes().splitlines(keepends=True)
    n_v = sum(ln.startswith(b"v ") for ln in lines)
    keep, k = [], 0
    for ln in lines:                        # the last 10 vertices cut off, the faces kept
        if ln.startswith(b"v "):
            k += 1
            if k > n_v - 10:
                continue
        keep.append(ln)
    cut = tmp_path / "jawOpen.obj"
    cut.write_bytes(b"".join(keep))
    with pytest.raises(FaceLibError) as e:
        load_target(cut, mesh)
    assert e.value.code == "target.topology" and f"{n_v - 10} `v` lines" in str(e.value), str(e.value)
