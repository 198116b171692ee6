"""The measurement of issue 2 on ICT-FaceKit: all 57 shapes at 512², every moving vertex.

Issue 2's bounds are every shape relative RMS ≤ 1% and relative max ≤ 25%, the median shape's
relative max ≤ 5%, no moving vertex uncovered; between vertices (issue 10) every shape's
centroid error ≤ 2.5% RMS and ≤ 100% max. The motion-aware atlas (issue 10) meets them with
room (measured: worst rel RMS 0.32%, worst rel max 7.3%, median rel max 0.88%; centroids 0.84%
RMS, 15% max), so the tests hold it to about 1.5x what it measures. One bake per session."""
import json

import numpy as np
import pytest

from facelib_bake.cli import main
from facelib_bake.package.schema import schema_errors


def test_ict_bake_error_bounds(ict_pkg):
    man = json.loads((ict_pkg / "package.json").read_text())
    errs = {m["name"]: m["bake_error"] for m in man["maps"]}
    assert len(errs) == 57
    worst_rms = max(errs, key=lambda n: errs[n]["rel_rms"])
    worst_max = max(errs, key=lambda n: errs[n]["rel_max"])
    assert errs[worst_rms]["rel_rms"] <= 0.005, (worst_rms, errs[worst_rms])
    assert errs[worst_max]["rel_max"] <= 0.12, (worst_max, errs[worst_max])
    assert np.median([e["rel_max"] for e in errs.values()]) <= 0.015
    assert sum(e["uncovered"] for e in errs.values()) == 0
    # jawOpen moves about 18,000 of the mesh's vertices (more render vertices: seams)
    assert errs["jawOpen"]["vertices"] > 18000


def test_ict_maps_are_smooth_between_vertices(ict_pkg):
    """Issue 10: at every triangle centroid the map stays within 2.5% RMS and 100% max of the
    shape's largest displacement of the linear interpolation of its corners, every shape."""
    rep = json.loads((ict_pkg / "report.json").read_text())
    cen = {m["name"]: m["centroid_error"] for m in rep["maps"]}
    assert len(cen) == 57
    worst_rms = max(cen, key=lambda n: cen[n]["rel_rms"])
    worst_max = max(cen, key=lambda n: cen[n]["rel_max"])
    assert cen[worst_rms]["rel_rms"] <= 0.0125, (worst_rms, cen[worst_rms])
    assert cen[worst_max]["rel_max"] <= 0.3, (worst_max, cen[worst_max])
    assert cen["jawOpen"]["triangles"] > 20000


def test_ict_package_is_well_formed(ict_pkg):
    man = json.loads((ict_pkg / "package.json").read_text())
    assert schema_errors(man, "package") == []
    assert man["units"] == "cm"
    assert man["geometry"]["deformation_uv"] == "TEXCOORD_1"       # UDIM tiles, overlapping eyeballs
    rep = json.loads((ict_pkg / "report.json").read_text())
    assert schema_errors(rep, "report") == []
    assert "tiles" in rep["deformation_uv"]["reason"] and "TEXCOORD_1" in rep["deformation_uv"]["reason"]
    jaw = next(m for m in man["maps"] if m["name"] == "jawOpen")
    assert jaw["max_displacement"] == pytest.approx(4.20, abs=0.01)   # SOURCE.md: jawOpen max 4.20 cm
