"""refine.refine_package: a package's level 0 split 1→9 reads the same maps, is a valid
package, and its bake error is measured against the linearly interpolated truth."""
from __future__ import annotations

import json

import numpy as np

from facelib_bake.commands.bake import load_blendshapes
from facelib_bake.mesh.load import load_mesh
from facelib_bake.package.check import check_package
from facelib_bake.package.glb import read_glb
from facelib_bake.refine import refine_package, subdivide3


def test_subdivide3_shares_edge_points():
    faces = np.array([[0, 1, 2], [2, 1, 3]])
    S, f = subdivide3(4, faces)
    # 4 corners + 5 edges x 2 points + 2 centres; 9 triangles each
    assert S.shape == (4 + 10 + 2, 4) and f.shape == (18, 3)
    assert np.allclose(S.sum(1), 1.0)
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    p = S @ pos
    area = 0.5 * np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])[:, 2]
    assert np.allclose(area, 1.0 / 18)            # every piece 1/9 of its triangle, none flipped


def test_refined_package_reads_the_same_maps(demo_face_dir, demo_package, tmp_path):
    mesh = load_mesh(demo_face_dir / "neutral.obj")
    sources = load_blendshapes([str(demo_face_dir / "targets")], demo_face_dir / "neutral.obj", mesh)
    out = tmp_path / "fine.facepkg"
    s = refine_package(demo_package, out, mesh, sources)
    base = json.loads((demo_package / "package.json").read_text())
    fine = json.loads((out / "package.json").read_text())
    a0, f0, _ = read_glb(demo_package / "geometry" / "lod0.glb")
    a1, f1, _ = read_glb(out / "geometry" / "lod0.glb")
    assert len(f1) == 9 * len(f0) == fine["geometry"]["triangle_counts"][0] == s["triangles"]
    assert fine["geometry"]["lods"] == ["geometry/lod0.glb"] and len(a1["POSITION"]) == s["vertices"]
    # the corners are the base's vertices, their attributes unchanged
    for k in a0:
        assert np.allclose(a1[k][:len(a0[k])], a0[k], atol=1e-6), k
    for e in base["maps"]:
        assert (out / e["file"]).read_bytes() == (demo_package / e["file"]).read_bytes()
    # measured at ~9x the vertices: the corners' own error is in it, so it is no smaller
    for e0, e1 in zip(base["maps"], fine["maps"]):
        assert e1["bake_error"]["vertices"] > 4 * e0["bake_error"]["vertices"]
        assert e1["bake_error"]["max"] >= e0["bake_error"]["max"] * (1 - 1e-6)
        assert e1["bake_error"]["uncovered"] == 0
    findings = check_package(out)
    assert not [f for f in findings if f.severity == "error"], [f.human() for f in findings if f.severity == "error"]
    report = json.loads((out / "report.json").read_text())
    assert report["tool"] == "facelib-bake refine" and report["notes"][0].startswith("refined:")
