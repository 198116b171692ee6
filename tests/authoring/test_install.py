"""The authoring CLI as a pipeline installs it: a wheel (not editable) in a venv of its own,
run from outside the source tree. Every command must find its schemas and templates inside
the installed package, and `check` must fail closed when a schema cannot be read."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.slow


def run(cmd, cwd, ok=(0,)):
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=600,
                       env={k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")})
    assert p.returncode in ok, f"{cmd}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"
    return p


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv holding only the wheel built from this checkout. Its third-party
    dependencies are this test venv's (a .pth line; .pth files inside that folder, such as the
    editable install's finder, are not processed), so no download is needed; facelib_bake
    itself comes from the wheel alone."""
    tmp = tmp_path_factory.mktemp("wheel")
    run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", tmp / "dist", REPO], tmp)
    wheels = list((tmp / "dist").glob("facelib_bake-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp / "v"
    run([sys.executable, "-m", "venv", "--without-pip", venv], tmp)
    py = venv / "bin" / "python"
    site = Path(run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp).stdout.strip())
    (site / "_facelib_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([sys.executable, "-m", "pip", "--python", py, "install", "-q", "--no-deps", "--no-index", wheels[0]], tmp)
    where = run([py, "-c", "import facelib_bake; print(facelib_bake.__file__)"], tmp).stdout.strip()
    assert where.startswith(str(venv)), f"facelib_bake imported from {where}, not from the installed wheel"
    return venv / "bin" / "facelib-bake"


def test_wheel_ships_schemas_and_templates(installed):
    import zipfile
    whl = next((installed.parents[2] / "dist").glob("*.whl"))
    names = set(zipfile.ZipFile(whl).namelist())
    for rel in ["schemas/package.schema.json", "schemas/expressions.schema.json", "schemas/report.schema.json",
                "schemas/muscles.schema.json", "schemas/muscle-template.schema.json", "templates/facs.json"]:
        assert f"facelib_bake/{rel}" in names, rel


def errors(doc):
    return [f for f in doc["findings"] if f["severity"] == "error"]


@pytest.fixture(scope="module")
def baked(installed, tmp_path_factory) -> Path:
    """validate, muscles and bake of the default face, all through the installed CLI."""
    tmp = tmp_path_factory.mktemp("installed_bake")
    run([installed, "demo-face", "--out", "face"], tmp)
    run([installed, "validate", "face/neutral.obj", "--map-size", "256", "-b", "face/targets"], tmp)
    run([installed, "muscles", "face/neutral.obj", "--out", "muscles.json"], tmp)
    run([installed, "bake", "face/neutral.obj", "-b", "face/targets", "--muscles", "muscles.json",
         "--map-size", "128", "--units", "cm", "-q", "--out", "demo.facepkg"], tmp)
    return tmp / "demo.facepkg"


def test_installed_cli_validates_bakes_and_checks(installed, baked, tmp_path):
    out = run([installed, "check", baked, "--json"], tmp_path).stdout
    assert errors(json.loads(out)) == []

    # A broken manifest is caught by the installed CLI too (issue 8: it passed with exit 0).
    bad = tmp_path / "bad.facepkg"
    shutil.copytree(baked, bad)
    m = json.loads((bad / "package.json").read_text())
    m.update(format="nonsense", map_precision="quad", not_a_field=1)
    (bad / "package.json").write_text(json.dumps(m))
    doc = json.loads(run([installed, "check", bad, "--json"], tmp_path, ok=(1,)).stdout)
    msgs = " ".join(f["message"] for f in doc["findings"] if f["code"] == "pkg.schema")
    for word in ("format", "map_precision", "not_a_field"):
        assert word in msgs, (word, msgs)


def test_check_fails_closed_without_schemas(installed, baked, tmp_path):
    """A broken install (schemas deleted) is an error finding, never `0 error(s)`."""
    py = installed.parent / "python"
    pkgdir = Path(run([py, "-c", "import facelib_bake, os; print(os.path.dirname(facelib_bake.__file__))"],
                      tmp_path).stdout.strip())
    shutil.move(pkgdir / "schemas", tmp_path / "schemas-away")
    try:
        doc = json.loads(run([installed, "check", baked, "--json"], tmp_path, ok=(1,)).stdout)
        assert "pkg.schema_missing" in {f["code"] for f in errors(doc)}, doc["findings"]
    finally:
        shutil.move(tmp_path / "schemas-away", pkgdir / "schemas")
