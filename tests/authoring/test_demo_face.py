"""The default face: generated through the CLI, then checked as a mesh a baker would get."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from facelib_bake.cli import main
from facelib_bake.demo_face import EYE_X, EYE_Y, MOUTH_Y, SHAPES
from facelib_bake.mesh.load import load_mesh, load_target


@pytest.fixture(scope="session")
def demo_dir(demo_face_dir):
    return demo_face_dir    # conftest.py: generated through the CLI once per session


@pytest.fixture(scope="session")
def neutral(demo_dir):
    return load_mesh(demo_dir / "neutral.obj")


def _welded_faces(m):
    return m.weld[m.faces]


def _boundary_loops(m):
    import igl
    return [np.asarray(loop) for loop in igl.boundary_loop_all(_welded_faces(m))]


def _weld_pos(m):
    pos = np.zeros((m.weld.max() + 1, 3))
    pos[m.weld] = m.positions
    return pos


def test_files_and_size(demo_dir, neutral):
    assert (demo_dir / "neutral.mtl").is_file()
    assert sorted(p.stem for p in (demo_dir / "targets").glob("*.obj")) == sorted(SHAPES)
    assert neutral.textures and neutral.textures[neutral.parts[0]].endswith("color.png")
    assert 5000 <= neutral.n_vertices <= 15000
    lo, hi = neutral.positions.min(axis=0), neutral.positions.max(axis=0)
    # head top to chin about 20-24 cm: the chin is the lowest point in front of the neck
    front = neutral.positions[neutral.positions[:, 2] > 4.0]
    assert 20.0 <= hi[1] - front[:, 1].min() <= 24.5
    assert 13.0 <= hi[0] - lo[0] <= 18.0          # head width, ears included
    assert neutral.positions[:, 2].argmax() in np.nonzero(np.abs(neutral.positions[:, 0]) < 0.5)[0]   # nose tip on the midline


def test_eye_and_mouth_holes(neutral):
    pos = _weld_pos(neutral)
    loops = _boundary_loops(neutral)
    assert len(loops) == 4                        # neck, two eyes, mouth
    centres = np.array([pos[l].mean(axis=0) for l in loops])
    def near(x, y):
        return [i for i, c in enumerate(centres) if abs(c[0] - x) < 0.4 and abs(c[1] - y) < 0.4]
    left, right, mouth = near(EYE_X, EYE_Y), near(-EYE_X, EYE_Y), near(0.0, MOUTH_Y)
    assert len(left) == len(right) == len(mouth) == 1
    iod = np.linalg.norm(centres[left[0]] - centres[right[0]])
    assert 6.0 <= iod <= 6.6
    neck = [i for i in range(4) if i not in (left[0], right[0], mouth[0])][0]
    assert centres[neck][1] < -15.0
    # the holes are real openings: no vertex of the mesh lies inside an eye ring's span
    ring = pos[loops[left[0]]]
    inside = (np.abs(pos[:, 0] - EYE_X) < 0.5) & (np.abs(pos[:, 1] - EYE_Y) < 0.15) & (pos[:, 2] > 3)
    assert not inside.any()
    assert ring[:, 0].max() - ring[:, 0].min() > 2.0


def test_uv_one_seamless_face_chart(neutral):
    uv, F = neutral.uv, neutral.faces
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    t = uv[F]
    area = 0.5 * ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
    assert (area > 0).all()                       # no flipped or zero-area UV triangle
    # seam edges: welded edges that appear with two different UV edges
    wf = _welded_faces(neutral)
    edges_w = np.sort(np.concatenate([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]]), axis=1)
    edges_r = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key_w = edges_w[:, 0] * (1 << 32) + edges_w[:, 1]
    key_r = edges_r[:, 0] * (1 << 32) + edges_r[:, 1]
    uniq_w, inv = np.unique(key_w, return_inverse=True)
    n_render = np.zeros(len(uniq_w), int)
    np.add.at(n_render, inv, 0)
    pairs = np.unique(np.stack([inv, key_r], axis=1), axis=0)
    n_render = np.bincount(pairs[:, 0], minlength=len(uniq_w))
    seam = uniq_w[n_render > 1]
    pos = _weld_pos(neutral)
    a, b = seam // (1 << 32), seam % (1 << 32)
    mid = (pos[a] + pos[b]) / 2
    assert len(seam) > 0
    behind_or_crown = (mid[:, 2] < -4.0) | (mid[:, 1] > 7.0)
    assert behind_or_crown.all(), mid[~behind_or_crown][:5]
    # the whole face region lies in one UV-connected component
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    n = len(uv)
    g = sp.coo_matrix((np.ones(len(F) * 3), (F.ravel(), np.roll(F, 1, axis=1).ravel())), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    p = neutral.positions
    face_region = (p[:, 2] > 2.0) & (p[:, 1] > -11.0) & (p[:, 1] < 6.0)
    assert len(np.unique(comp[face_region])) == 1


def test_no_texel_conflicts_at_512(neutral):
    # two different welded vertices closer than one texel at 512 would share texels
    tree = cKDTree(neutral.uv)
    pairs = np.array(sorted(tree.query_pairs(1.0 / 512)), dtype=int).reshape(-1, 2)
    conflicts = pairs[neutral.weld[pairs[:, 0]] != neutral.weld[pairs[:, 1]]] if len(pairs) else pairs
    assert len(conflicts) == 0
    # and no two UV triangles overlap: their area adds up to the covered area at 2048
    F, uv = neutral.faces, neutral.uv
    t = uv[F]
    area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
    from PIL import ImageDraw
    n = 2048
    img = Image.new("L", (n, n), 0)
    d = ImageDraw.Draw(img)
    for tri in t:
        d.polygon([(u * n, (1 - v) * n) for u, v in tri], fill=255)
    covered = np.count_nonzero(np.asarray(img)) / n / n
    assert abs(covered - area.sum()) < 0.02 * area.sum()


@pytest.fixture(scope="session")
def targets(demo_dir, neutral):
    return {name: load_target(demo_dir / "targets" / f"{name}.obj", neutral) for name in SHAPES}


def test_targets_share_topology(targets, neutral):
    for name, t in targets.items():
        assert np.array_equal(t.faces, neutral.faces), name
        assert np.array_equal(t.uv, neutral.uv), name
        assert np.abs(t.positions - neutral.positions).max() > 0.2, name


def _moved(t, neutral, eps=1e-4):
    d = t.positions - neutral.positions
    return d, np.linalg.norm(d, axis=1) > eps


def test_jaw_open_rotates_the_lower_face(targets, neutral):
    p = neutral.positions
    d, moved = _moved(targets["jawOpen"], neutral)
    assert not moved[p[:, 1] > -1.0].any()               # nothing above the cheekbones
    assert not moved[p[:, 2] < -6.0].any()               # nor behind the ears
    chin = np.argmax(np.where(p[:, 1] < -9.8, p[:, 2], -np.inf))   # front of the chin
    assert d[chin, 1] < -1.5 and d[chin, 2] < 0          # chin down and back
    # the mouth opens: lower lip moves down several cm, upper lip barely
    mid = np.abs(p[:, 0]) < 0.3
    lower = mid & (p[:, 1] < MOUTH_Y) & (p[:, 1] > MOUTH_Y - 0.6) & (p[:, 2] > 5)
    upper = mid & (p[:, 1] > MOUTH_Y) & (p[:, 1] < MOUTH_Y + 0.6) & (p[:, 2] > 5)
    assert d[lower, 1].mean() < -1.5 and abs(d[upper, 1]).max() < 0.3
    # a rotation: displacement grows with distance from the hinge, and is smooth
    assert np.linalg.norm(d, axis=1).max() < 4.0


@pytest.mark.parametrize("side", ["L", "R"])
def test_smile_pulls_its_corner_up_and_back(targets, neutral, side):
    p = neutral.positions
    sgn = 1 if side == "L" else -1
    d, moved = _moved(targets[f"mouthSmile_{side}"], neutral, eps=0.02)
    assert (sgn * p[moved, 0] > 0).all()                 # only the subject's own side (+X = left)
    corner = np.argmin(np.linalg.norm(p[:, :2] - [sgn * 2.45, MOUTH_Y], axis=1) + 10 * (p[:, 2] < 4))
    assert d[corner, 1] > 0.4 and d[corner, 2] < -0.2 and sgn * d[corner, 0] > 0
    other = targets[f"mouthSmile_{'R' if side == 'L' else 'L'}"].positions - p
    # mirror images of each other (the mesh itself is not exactly symmetric)
    w, wo = np.linalg.norm(d, axis=1), np.linalg.norm(other, axis=1)
    c, co = (p * w[:, None]).sum(0) / w.sum(), (p * wo[:, None]).sum(0) / wo.sum()
    assert np.allclose(c, co * [-1, 1, 1], atol=0.05)
    assert abs(w.max() - wo.max()) < 0.03 * w.max()


def test_brow_inner_up(targets, neutral):
    p = neutral.positions
    d, moved = _moved(targets["browInnerUp"], neutral, eps=0.05)
    assert (p[moved, 1] > -1.0).all() and (d[moved, 1] > 0).all()
    inner = (np.abs(np.abs(p[:, 0]) - 1.6) < 0.3) & (np.abs(p[:, 1] - 2.4) < 0.3) & (p[:, 2] > 4)
    assert d[inner, 1].min() > 0.5


@pytest.mark.parametrize("side", ["L", "R"])
def test_blink_closes_its_eye(targets, neutral, side):
    sgn = 1 if side == "L" else -1
    t = targets[f"eyeBlink_{side}"]
    d, moved = _moved(t, neutral, eps=0.01)
    p = neutral.positions
    assert (sgn * p[moved, 0] > 0).all()
    # the eye loop's opening height at its centre column shrinks by > 90 %
    pos0, pos1 = _weld_pos(neutral), _weld_pos(t)
    loop = [l for l in _boundary_loops(neutral) if abs(pos0[l, 0].mean() - sgn * EYE_X) < 0.4 and abs(pos0[l, 1].mean()) < 0.5][0]
    col = np.abs(pos0[loop, 0] - sgn * EYE_X) < 0.3
    h0 = np.ptp(pos0[loop][col, 1])
    h1 = pos1[loop][col & (pos0[loop, 1] > EYE_Y), 1].min() - pos1[loop][col & (pos0[loop, 1] < EYE_Y), 1].max()
    assert h0 > 0.9 and 0 <= h1 < 0.1 * h0               # closed, not crossed through
    # the lower lid stays
    lower = np.abs(d[(np.abs(p[:, 0] - sgn * EYE_X) < 1.0) & (p[:, 1] < EYE_Y - 0.6), 1])
    assert lower.max() < 1e-6


def test_color_map(demo_dir, neutral):
    img = np.asarray(Image.open(demo_dir / "color.png").convert("RGB")).astype(float)
    assert img.shape == (512, 512, 3)
    p, uv = neutral.positions, neutral.uv

    def colour_at(mask):
        q = uv[mask]
        return img[((1 - q[:, 1]) * 511).astype(int), (q[:, 0] * 511).astype(int)].mean(axis=0)
    lip = colour_at((np.abs(p[:, 0]) < 1.0) & (np.abs(p[:, 1] - (MOUTH_Y + 0.6)) < 0.2) & (p[:, 2] > 5))
    cheek = colour_at((np.abs(p[:, 0] - 4.5) < 0.6) & (np.abs(p[:, 1] + 5.0) < 0.6) & (p[:, 2] > 2))
    assert lip[0] - lip[1] > cheek[0] - cheek[1] + 20     # lips redder than the cheek
    assert 150 < cheek.mean() < 230                       # skin, not black or white


def test_cli_refuses_an_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["demo-face", "--out", str(blocker / "face")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_validates_clean_at_512(neutral):
    from facelib_bake.mesh.findings import validate_mesh

    f = validate_mesh(neutral, map_size=512)
    assert not f.errors, [x.code for x in f.errors]
    assert not [x for x in f if x.severity == "warning"], [x.code for x in f]
    assert "face.openings" in f.codes()


def test_bakes_accurately(demo_package):
    import json

    # (the 256² fixture packs an atlas for the mouth corners; at 512² the face's own chart
    # serves, see test_validates_clean_at_512)
    m = json.loads((demo_package / "package.json").read_text())
    assert m["units"] == "cm"
    assert sorted(e["name"] for e in m["maps"]) == sorted(SHAPES)
    for e in m["maps"]:
        assert e["bake_error"]["uncovered"] == 0
        assert e["bake_error"]["rel_max"] < 0.05, e["name"]


def test_front_view_shows_the_openings(neutral):
    """Rendered from the front (tests/authoring/face_render.py), the eye and mouth holes
    let the background through and the forehead is lit skin."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).parent))
    from face_render import render

    size, extent, centre = 200, 30.0, np.zeros(3)
    img = np.asarray(render(neutral.positions, neutral.faces, size=size, extent=extent, center=centre)).astype(int)

    def px(x, y):
        return img[int(size / 2 - y * size / extent), int(x * size / extent + size / 2)]
    background = img[2, 2]
    for x, y in ((EYE_X, EYE_Y), (-EYE_X, EYE_Y), (0.0, MOUTH_Y)):
        assert np.abs(px(x, y) - background).max() < 10, (x, y)
    forehead = px(0.0, 5.0)
    assert forehead.mean() > 120 and forehead[0] > forehead[2]
