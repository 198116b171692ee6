"""Two packages of one small model that carries a tangent-space normal map, for
test_surface.c: the same bulged face grid (tests/authoring/meshkit.py) baked once on its own
UVs (TEXCOORD_0 package) and once with --atlas (TEXCOORD_1 package, TANGENT follows the
atlas, the normal map's frame travels in _TANGENT0). A normal map must shade the same in both.

    make_normal_map_packages.py OUT_DIR   ->  OUT_DIR/nm-uv0.facepkg, OUT_DIR/nm-atlas.facepkg
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "authoring"))
from meshkit import face_grid, write_obj  # noqa: E402

from facelib_bake.cli import main as bake_main  # noqa: E402


def normal_map(n: int = 256) -> np.ndarray:
    """Diagonal ridges (height sin along u + 0.5 v): a pattern whose shading depends on the
    frame's orientation, so a frame turned in the tangent plane shows."""
    y, x = np.mgrid[0:n, 0:n] / n
    u, v = x, 1.0 - y
    phase = 2 * np.pi * 6 * (u + 0.5 * v)
    dhdu, dhdv = 0.6 * np.cos(phase), 0.3 * np.cos(phase)
    nrm = np.stack([-dhdu, -dhdv, np.ones_like(u)], axis=2)
    nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
    return np.round((nrm * 0.5 + 0.5) * 255).astype(np.uint8)


def main(out: Path) -> int:
    src = out / "nm-src"
    (src / "targets").mkdir(parents=True, exist_ok=True)
    pos, faces, uv = face_grid(n=24, holes=False)
    write_obj(src / "neutral.obj", pos, faces, uv)
    bulge = pos.copy()
    bulge[:, 2] += 1.5 * np.exp(-((pos[:, 0] - 2) ** 2 + pos[:, 1] ** 2) / 20.0)
    write_obj(src / "targets" / "bulge.obj", bulge, faces, uv)
    Image.fromarray(normal_map()).save(src / "normal.png")
    for name, extra in (("nm-uv0", []), ("nm-atlas", ["--atlas"])):
        rc = bake_main(["bake", str(src / "neutral.obj"), "-b", str(src / "targets"), "--map-size", "64",
                        "--units", "cm", "--normal-map", str(src / "normal.png"), "--wrinkles", "none", "-q",
                        "--out", str(out / f"{name}.facepkg"), *extra])
        if rc not in (0, 1):
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
