"""The bake on both cores (facelib_bake/workers.py): the same bytes as on one, and a failure
anywhere (a map worker raising, dying, Ctrl-C in the parent) leaves an earlier package
untouched and no worker behind."""
import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import pytest

from facelib_bake import workers
from facelib_bake.cli import main
from facelib_bake.errors import FaceLibError


def _digest(root: Path) -> dict:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.name == "report.json":          # wall-clock timings differ run to run
                doc = json.loads(data)
                doc.pop("timings_s")
                data = json.dumps(doc).encode()
            out[str(p.relative_to(root))] = hashlib.sha256(data).hexdigest()
    return out


def _bake(demo_dir, out, targets=("jawOpen", "eyeBlink_L", "mouthSmile_R")):
    shapes = [a for t in targets for a in ("-b", str(demo_dir / "targets" / f"{t}.obj"))]
    return main(["bake", str(demo_dir / "neutral.obj"), *shapes, "--out", str(out), "--map-size", "64", "-q"])


def test_two_jobs_write_the_same_package_as_one(demo_face_dir, tmp_path, monkeypatch):
    # the default face without its colour map: the bake paints the default albedo (in a worker)
    face = tmp_path / "face"
    shutil.copytree(demo_face_dir, face)
    mtl = face / "neutral.mtl"
    mtl.write_text("".join(ln for ln in mtl.read_text().splitlines(True) if not ln.startswith("map_Kd")))
    monkeypatch.setenv("FACELIB_BAKE_JOBS", "1")
    rc = _bake(face, tmp_path / "one" / "x.facepkg")
    monkeypatch.setenv("FACELIB_BAKE_JOBS", "2")
    assert _bake(face, tmp_path / "two" / "x.facepkg") == rc and rc in (0, 1)   # 1: 64² misses a bound
    one, two = _digest(tmp_path / "one" / "x.facepkg"), _digest(tmp_path / "two" / "x.facepkg")
    assert any(k.startswith("maps/") for k in one) and "textures/wrinkle_compress.png" in one
    notes = json.loads((tmp_path / "two" / "x.facepkg" / "report.json").read_text())["notes"]
    assert any("default skin albedo" in n for n in notes)
    assert one == two


@pytest.mark.parametrize("how", ["raise", "die"])
def test_a_failing_map_worker_leaves_the_old_package(demo_face_dir, demo_package_128, tmp_path, monkeypatch,
                                                     capsys, how):
    import facelib_bake.bake as bake_mod

    pkg = tmp_path / "keep.facepkg"
    shutil.copytree(demo_package_128, pkg)
    before = _digest(pkg)
    real = bake_mod.write_map

    def failing(path, rgba, precision="half"):
        real(path, rgba, precision)                 # half-written package: a map is there
        if Path(path).stem == "jawOpen":
            if how == "die":
                os._exit(3)                         # a worker killed (out of memory)
            raise FaceLibError("map jawOpen: simulated", "bake.half_overflow", exit_code=7)

    monkeypatch.setattr(bake_mod, "write_map", failing)   # the forked workers inherit it
    monkeypatch.setenv("FACELIB_BAKE_JOBS", "2")
    if how == "raise":      # the worker's FaceLibError reaches the CLI whole: message, code, exit code
        assert _bake(demo_face_dir, pkg, ("eyeBlink_L", "jawOpen")) == 7
        assert "map jawOpen: simulated" in capsys.readouterr().err
    else:
        with pytest.raises(workers.WorkerError, match="exit code 3"):
            _bake(demo_face_dir, pkg, ("eyeBlink_L", "jawOpen"))
    assert _digest(pkg) == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.facepkg"]


def test_workers_stop_their_children_when_the_parent_fails():
    def slow(i):
        if i:
            time.sleep(60)
        return i

    pids = []
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with workers.Workers(2) as ws:
            ws.start(lambda: time.sleep(60), "bg")
            it = ws.map(slow, range(4))
            assert next(it) == (0, 0)             # the map's children are running now
            pids = [j.proc.pid for j in ws._jobs]
            raise KeyboardInterrupt               # Ctrl-C in the parent while the children work
    assert len(pids) == 3 and time.monotonic() - t0 < 30
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)                        # stopped and reaped


def test_workers_map_and_task_results():
    with workers.Workers(2) as ws:
        t = ws.start(lambda: {"x": 41 + 1}, "task")
        got = dict(ws.map(lambda i: i * i, range(7)))
        assert got == {i: i * i for i in range(7)}
        assert t.result() == {"x": 42}
    with workers.Workers(1) as ws:            # one job: in the caller, same answers
        assert dict(ws.map(lambda i: -i, range(3))) == {0: 0, 1: -1, 2: -2}
        assert ws.start(lambda: 7).result() == 7


def test_a_worker_runs_its_blas_on_one_thread():
    import numpy  # noqa: F401 - its OpenBLAS is what the child must limit
    from threadpoolctl import threadpool_info

    def blas_threads():
        return sorted({i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"})

    with workers.Workers(2) as ws:
        got = ws.start(blas_threads, "blas").result()
    assert got == [1], f"a bake worker's BLAS threads: {got}"
