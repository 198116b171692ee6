"""Shared fixtures: where the real data lives, and the rule for when it is missing.

Tests that read ../shared/data must run in CI (CI=1 makes a missing folder a failure);
elsewhere they skip with a message naming the folder.
"""
from __future__ import annotations

import fcntl
import os
import shutil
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


# --- the order the xdist workers take the files in ---------------------------------------
# Heaviest first (pytest --durations summed per file, fresh clone of 94095de): `make test`
# runs `--dist loadfile --no-loadscope-reorder`, so each worker takes the next file in this
# order and the run does not end on one worker alone with a heavy file (xdist's own order is
# by test count: test_install's 3 tests, 6% of the time, came last). Files not named keep their
# order after these. Only the order changes, never what runs.
HEAVY_FIRST = ["test_muscles_faces.py", "test_lods.py", "test_talking_head.py", "test_install.py", "test_bake.py",
               "test_bake_workers.py", "test_sources.py", "test_parts.py", "test_preview.py", "test_muscles_real.py",
               "test_check.py", "test_muscles.py", "test_speech.py", "test_names.py", "test_validate_real.py",
               "test_bake_targets.py", "test_rigid_frames.py", "test_validate.py", "test_validate_motion_real.py"]


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))     # stable: files stay whole


# --- built once per run: pytest-xdist's workers share one copy ------------------------------
def once_per_run(tmp_path_factory, name: str, build) -> Path:
    """build(folder) run once per pytest run, not once per xdist worker (a session fixture is
    per worker): the first worker to ask builds into a folder all workers share (the parent of
    their base temps), under a lock; the others wait for it and take the same folder. Nothing
    outlives the run. A build that raises leaves no marker: the next worker to ask builds
    again (and fails the same way)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out, done = root / "once" / name, root / "once" / f"{name}.done"
    out.parent.mkdir(exist_ok=True)
    with open(root / "once" / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            build(out)
            done.touch()
    return out


# --- the default face and packages baked from it (once per run, see once_per_run) ---------
@pytest.fixture(scope="session")
def demo_face_dir(tmp_path_factory) -> Path:
    """`facelib-bake demo-face` output: neutral.obj, color.png, targets/NAME.obj."""
    from facelib_bake.cli import main

    def build(out):
        assert main(["demo-face", "--out", str(out)]) == 0
    return once_per_run(tmp_path_factory, "demo_face", build)


@pytest.fixture(scope="session")
def demo_package(demo_face_dir, tmp_path_factory) -> Path:
    """The default face baked at 256² (read-only for tests: copy it before changing it)."""
    from facelib_bake.cli import main

    def build(out):
        assert main(["bake", str(demo_face_dir / "neutral.obj"), "--blendshapes", str(demo_face_dir / "targets"),
                     "--out", str(out / "demo.facepkg"), "--map-size", "256", "--units", "cm", "-q"]) == 0
    return once_per_run(tmp_path_factory, "demo_pkg", build) / "demo.facepkg"


@pytest.fixture(scope="session")
def demo_package_128(demo_face_dir, tmp_path_factory) -> Path:
    """The default face's blend shapes baked at 128², no options (read-only for tests)."""
    from facelib_bake.cli import main

    def build(out):
        assert main(["bake", str(demo_face_dir / "neutral.obj"), "-b", str(demo_face_dir / "targets"),
                     "--out", str(out / "demo.facepkg"), "--map-size", "128", "-q"]) == 0
    return once_per_run(tmp_path_factory, "demo_pkg_128", build) / "demo.facepkg"


@pytest.fixture(scope="session")
def demo_muscle_package(demo_face_dir, tmp_path_factory) -> Path:
    """The default face with its blend shapes AND its placed muscles, baked at 128² (a
    mixed package, as `make demo` bakes it; read-only for tests)."""
    from facelib_bake.cli import main

    def build(root):
        rig = root / "muscles.json"
        assert main(["muscles", str(demo_face_dir / "neutral.obj"), "--out", str(rig)]) == 0
        pkg = root / "demo.facepkg"
        assert main(["bake", str(demo_face_dir / "neutral.obj"), "--blendshapes", str(demo_face_dir / "targets"),
                     "--muscles", str(rig), "--out", str(pkg), "--map-size", "128", "--units", "cm", "-q"]) in (0, 1)
        assert (pkg / "package.json").exists()
    return once_per_run(tmp_path_factory, "demo_mixed", build) / "demo.facepkg"


def made_package(env: str) -> Path | None:
    """A package `make test` baked already for the runtime tests with the same command a
    fixture would run, named in the environment variable ENV (FACELIB_TEST_ICT_PKG,
    FACELIB_TEST_LPS_PKG): taken once `check` passes on it, so a real face is baked once per
    `make test`, not twice. None when ENV is unset (pytest run by hand bakes its own)."""
    from facelib_bake.cli import main

    made = os.environ.get(env)
    if not made:
        return None
    pkg = Path(made)
    assert (pkg / "package.json").is_file(), f"{env}={made} has no package.json"
    assert main(["check", str(pkg)]) == 0, f"check failed on {pkg}"
    return pkg


@pytest.fixture(scope="session")
def ict_pkg(ict_dir, tmp_path_factory):
    """ICT-FaceKit's 57 shapes baked at 512² (one bake per run, shared by test_bake_ict and
    the talking-head tests; read-only for tests)."""
    from facelib_bake.cli import main

    made = os.environ.get("FACELIB_TEST_ICT_PKG")

    def build(out):
        if made:
            made_package("FACELIB_TEST_ICT_PKG")      # checked once per run
        else:
            assert main(["bake", str(ict_dir / "generic_neutral_mesh.obj"), "-b", str(ict_dir),
                         "--out", str(out / "ict.facepkg"), "-q"]) == 0
    out = once_per_run(tmp_path_factory, "ict_pkg", build)
    return Path(made) if made else out / "ict.facepkg"
