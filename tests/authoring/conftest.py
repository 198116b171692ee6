"""Shared fixtures: where the real data lives, and the rule for when it is missing.

Tests that read ../shared/data must run in CI (CI=1 makes a missing folder a failure);
elsewhere they skip with a message naming the folder.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED_DATA = Path(os.environ.get("FACELIB_SHARED_DATA", REPO.parent / "shared" / "data"))
ICT = SHARED_DATA / "ict-facekit"
LPS = SHARED_DATA / "lee-perry-smith"


def _need(folder: Path) -> Path:
    if not folder.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"shared data folder {folder} is missing (required in CI)")
        pytest.skip(f"shared data folder {folder} is missing")
    return folder


@pytest.fixture(scope="session")
def ict_dir() -> Path:
    return _need(ICT)


@pytest.fixture(scope="session")
def lps_dir() -> Path:
    return _need(LPS)


# --- the default face and a package baked from it (generated once per session) ---------
@pytest.fixture(scope="session")
def demo_face_dir(tmp_path_factory) -> Path:
    """`facelib-bake demo-face` output: neutral.obj, color.png, targets/NAME.obj."""
    from facelib_bake.cli import main

    out = tmp_path_factory.mktemp("demo_face")
    assert main(["demo-face", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def demo_package(demo_face_dir, tmp_path_factory) -> Path:
    """The default face baked at 256² (read-only for tests: copy it before changing it)."""
    from facelib_bake.cli import main

    pkg = tmp_path_factory.mktemp("demo_pkg") / "demo.facepkg"
    assert main(["bake", str(demo_face_dir / "neutral.obj"), "--blendshapes", str(demo_face_dir / "targets"),
                 "--out", str(pkg), "--map-size", "256", "--units", "cm", "-q"]) == 0
    return pkg
