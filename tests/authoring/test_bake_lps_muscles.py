"""Lee Perry-Smith baked with its muscles (what runtime/runtime.mk builds): every muscle map
within issue 2's bounds. The closed mouth folds the inner lip back by ~140° within half a
millimetre; the atlas cuts a chart there, and a frame welded across that cut once put the
left mouth-corner muscles at 56% rel max (fold_weld). One bake per session (~15 s)."""
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import made_package
from facelib_bake.cli import main
from facelib_bake.frames import fold_weld

REPO = Path(__file__).resolve().parents[2]
LANDMARKS = REPO / "tests" / "data" / "lee-perry-smith.landmarks.json"


@pytest.fixture(scope="session")
def lps_muscle_pkg(lps_dir, tmp_path_factory):
    made = made_package("FACELIB_TEST_LPS_PKG")      # the same bake, plus its colour and normal maps
    if made:
        return 0, made
    tmp = tmp_path_factory.mktemp("lps_muscles")
    glb = lps_dir / "LeePerrySmith.glb"
    rig = tmp / "lps-muscles.json"
    assert main(["muscles", str(glb), "--landmarks", str(LANDMARKS), "--uv-convention", "obj",
                 "--out", str(rig)]) == 0
    out = tmp / "lps.facepkg"
    rc = main(["bake", str(glb), "--uv-convention", "obj", "--muscles", str(rig), "--out", str(out), "-q"])
    return rc, out


def test_lps_muscle_maps_meet_bounds(lps_muscle_pkg):
    rc, out = lps_muscle_pkg
    man = json.loads((out / "package.json").read_text())
    errs = {m["name"]: m["bake_error"] for m in man["maps"]}
    assert len(errs) >= 40 and all(m["source"] == "muscle" for m in man["maps"]), len(errs)
    worst_rms = max(errs, key=lambda n: errs[n]["rel_rms"])
    worst_max = max(errs, key=lambda n: errs[n]["rel_max"])
    assert errs[worst_rms]["rel_rms"] <= 0.01, (worst_rms, errs[worst_rms])
    assert errs[worst_max]["rel_max"] <= 0.25, (worst_max, errs[worst_max])
    # both mouth corners, not just the side whose chart happened not to cut along the fold
    for side in "LR":
        assert errs[f"zygomaticus_major_{side}"]["rel_max"] <= 0.05, errs[f"zygomaticus_major_{side}"]
    assert sum(e["uncovered"] for e in errs.values()) == 0
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert any("fold" in n for n in rep["notes"])


def test_fold_weld_splits_only_across_a_fold():
    # two quads sharing an edge, given as two charts (the shared edge's vertices copied),
    # welded; folded by 140° the copies split, flat they stay welded
    def mesh(angle_deg):
        a = np.radians(angle_deg)
        q0 = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
        # the second quad turns about the y axis through the shared edge x = 1
        q1 = [[1, 0, 0], [1 + np.cos(a), 0, np.sin(a)], [1, 1, 0], [1 + np.cos(a), 1, np.sin(a)]]
        pos = np.array(q0 + q1, float)
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 5, 7], [4, 7, 6]])
        weld = np.array([0, 1, 2, 3, 1, 4, 3, 5])       # copies 4, 6 = vertices 1, 3
        return pos, faces, weld

    pos, faces, weld = mesh(0.0)
    assert np.array_equal(fold_weld(pos, faces, weld), weld)
    pos, faces, weld = mesh(140.0)
    fw = fold_weld(pos, faces, weld)
    assert fw[1] != fw[4] and fw[3] != fw[6]
    assert fw[4] != fw[6]                  # distinct welded vertices stay distinct ids
    assert len(np.unique(fw[[0, 2, 5, 7]])) == 4 and np.array_equal(fw[[0, 2, 5, 7]], weld[[0, 2, 5, 7]])
