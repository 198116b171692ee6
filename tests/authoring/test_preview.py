"""`facelib-bake preview`: a contact sheet of a real baked package, and the composition
behind its expression tiles."""
from __future__ import annotations

import json
import shutil

import numpy as np
from PIL import Image

from facelib_bake.cli import main
from facelib_bake.package.exr import read_map
from facelib_bake.preview import _active_box, diverging, package_tiles


def _blue_red(img):
    a = np.asarray(img.convert("RGB")).astype(int)
    blue = (a[..., 2] - a[..., 0] > 60).sum()
    red = (a[..., 0] - a[..., 2] > 60).sum()
    return blue, red


def test_sheet_of_the_default_face(demo_package, tmp_path):
    out = tmp_path / "sheet.png"
    assert main(["preview", str(demo_package), "--out", str(out), "--columns", "3"]) == 0
    img = Image.open(out)
    m = json.loads((demo_package / "package.json").read_text())
    n_maps = len(m["maps"])
    assert n_maps == 6
    # 6 maps + 6 expressions in rows of 3: 4 rows of tiles, about (2*112+2+8) px per column
    assert img.size[0] == 3 * (2 * 112 + 2 + 8) + 8
    assert img.size[1] > 4 * (2 * 112 + 34)
    blue, red = _blue_red(img)
    assert blue > 2000 and red > 2000          # signed displacements show on both sides of 0


def test_expression_tiles_compose_the_maps(demo_package, tmp_path):
    pkg = tmp_path / "p.facepkg"
    shutil.copytree(demo_package, pkg)
    expr = {"version": 1, "expressions": [
        {"name": "mix", "kind": "emotion", "weights": {"jawOpen": 0.5, "mouthSmile_L": -1.0}}]}
    (pkg / "expressions.json").write_text(json.dumps(expr))
    m = json.loads((pkg / "package.json").read_text())
    maps, exprs, errors = package_tiles(pkg, m, expr, read_map)
    assert not errors and len(maps) == 6 and [e.title for e in exprs] == ["mix"]
    # every tile shows the same crop: compose by hand over the whole map, crop, compare
    loaded = {e["name"]: read_map(pkg / e["file"])[0] for e in m["maps"]}
    y0, y1, x0, x1 = _active_box(loaded)
    j, s = loaded["jawOpen"], loaded["mouthSmile_L"]
    full = (0.5 * j[..., 3:4] * j[..., :3] - s[..., 3:4] * s[..., :3])[y0:y1, x0:x1]
    got = exprs[0].d
    assert got.shape == full.shape
    assert np.allclose(got, full, atol=1e-6)
    assert abs(np.linalg.norm(got, axis=2).max() - np.linalg.norm(full, axis=2).max()) < 1e-6


def test_diverging_scale():
    x = np.array([[-1.0, 0.0, 1.0, 0.5]])
    c = diverging(x, 1.0, np.array([[True, True, True, False]]))
    assert c[0, 0, 2] > c[0, 0, 0]             # negative: blue
    assert c[0, 2, 0] > c[0, 2, 2]             # positive: red
    assert np.allclose(c[0, 1], c[0, 1, 0])    # zero: grey
    assert c[0, 3].max() < 0.2                 # undefined: dark


def test_unreadable_map_still_writes_a_sheet(demo_package, tmp_path, capsys):
    pkg = tmp_path / "p.facepkg"
    shutil.copytree(demo_package, pkg)
    (pkg / "maps/jawOpen.exr").write_bytes(b"not an exr")
    out = tmp_path / "s.png"
    assert main(["preview", str(pkg), "--out", str(out)]) == 1
    assert out.is_file() and "jawOpen" in capsys.readouterr().err


def test_not_a_package(tmp_path):
    assert main(["preview", str(tmp_path / "none"), "--out", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()
