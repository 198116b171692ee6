"""The Khronos glTF-Validator on a glb the baker wrote: 0 errors, 0 warnings.

The validator (npm `gltf-validator`) is installed into build/gltf-validator on first use.
Without node/npm or a reachable registry the test skips, except in CI, where it fails."""
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest


REPO = Path(__file__).resolve().parents[2]
PREFIX = REPO / "build" / "gltf-validator"
VERSION = "2.0.0-dev.3.10"
SCRIPT = """
const v = require(process.argv[1] + '/node_modules/gltf-validator');
const bytes = new Uint8Array(require('fs').readFileSync(process.argv[2]));
v.validateBytes(bytes).then(r => console.log(JSON.stringify(r.issues)))
  .catch(e => { console.error(String(e)); process.exit(3); });
"""


def _unavailable(why: str):
    if os.environ.get("CI"):
        pytest.fail(f"glTF-Validator unavailable in CI: {why}")
    pytest.skip(f"glTF-Validator unavailable: {why}")


@pytest.fixture(scope="session")
def validator() -> Path:
    if not shutil.which("node") or not shutil.which("npm"):
        _unavailable("node/npm not installed")
    if not (PREFIX / "node_modules" / "gltf-validator").is_dir():
        PREFIX.mkdir(parents=True, exist_ok=True)
        try:
            r = subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--prefix", str(PREFIX),
                                f"gltf-validator@{VERSION}"], capture_output=True, text=True, timeout=180)
        except subprocess.TimeoutExpired:
            _unavailable("npm install timed out (registry unreachable?)")
        if r.returncode != 0:
            _unavailable(f"npm install failed: {r.stderr.strip()[-300:]}")
    return PREFIX


def test_baked_glb_passes_the_khronos_validator(validator, demo_package_128):
    pkg = demo_package_128     # conftest.py: the default face's blend shapes at 128²
    r = subprocess.run(["node", "-e", SCRIPT, str(validator), str(pkg / "geometry" / "lod0.glb")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    issues = json.loads(r.stdout)
    errors = [m for m in issues["messages"] if m["severity"] <= 1]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, errors
