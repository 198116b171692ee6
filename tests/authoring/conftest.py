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
