#!/usr/bin/env python3
"""The four ICT-FaceKit levels of scripts/bench_levels.py, baked once and cached.

    .venv/bin/python scripts/levels_bake.py [--out build/levels] [--data ../shared/data/ict-facekit] [LEVEL...]

Low: the coarsest of 3 LODs of a 128² bake; Medium: ICT at 256²; High: ICT at 512²; Ultra:
ICT with every triangle split into 9 (edges in thirds, ~470k triangles) — the neutral and
every target alike, so a target's displacement is interpolated linearly like the
positions — baked at 1024² through the same texture-space path. A level whose
package.json exists is not baked again (delete the folder to redo it).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))

# name: (map size, LODs baked, LOD the level draws, subdivide)
LEVELS = {"low": (128, 3, -1, False), "medium": (256, 1, 0, False), "high": (512, 1, 0, False),
          "ultra": (1024, 1, 0, True)}


def subdivide3(n_vertices: int, faces: np.ndarray):
    """Split each triangle into 9 (edge points at 1/3 and 2/3, one centre point), sharing the
    edge points between the triangles that share an edge. Returns (S, faces'): S is the
    sparse (N', N) matrix that gives any per-vertex attribute of the new mesh (S @ A)."""
    from scipy import sparse

    F = len(faces)
    a, b, c = faces[:, 0], faces[:, 1], faces[:, 2]
    # point ids on the 10-point barycentric grid (i toward b, j toward c), i + j <= 3
    grid = {}
    grid[(0, 0)], grid[(3, 0)], grid[(0, 3)] = a, b, c
    rows, cols, vals = [np.arange(n_vertices)], [np.arange(n_vertices)], [np.ones(n_vertices)]
    next_id = n_vertices
    # edge points: key (min, max, k) with the point at k/3 from min toward max
    keys, spots = [], []
    for (u, v, pts) in ((a, b, [(1, 0, 1), (2, 0, 2)]), (b, c, [(2, 1, 1), (1, 2, 2)]), (c, a, [(0, 2, 1), (0, 1, 2)])):
        lo, hi = np.minimum(u, v), np.maximum(u, v)
        for i, j, k in pts:   # k/3 of the way from u to v
            kk = np.where(u < v, k, 3 - k)
            keys.append((lo.astype(np.int64) * n_vertices + hi) * 3 + kk)
            spots.append((i, j))
    allkeys = np.concatenate(keys)
    uniq, inv = np.unique(allkeys, return_inverse=True)
    ids = next_id + inv
    next_id += len(uniq)
    lo = uniq // 3 // n_vertices
    hi = uniq // 3 % n_vertices
    kk = uniq % 3
    rows += [np.arange(len(uniq)) + n_vertices] * 2
    cols += [lo, hi]
    vals += [(3 - kk) / 3.0, kk / 3.0]
    for s, (i, j) in enumerate(spots):
        grid[(i, j)] = ids[s * F:(s + 1) * F]
    centre = next_id + np.arange(F)
    next_id += F
    grid[(1, 1)] = centre
    for col in (a, b, c):
        rows.append(centre)
        cols.append(col)
        vals.append(np.full(F, 1.0 / 3.0))
    tris = []
    for i in range(3):
        for j in range(3 - i):
            tris.append(np.stack([grid[(i, j)], grid[(i + 1, j)], grid[(i, j + 1)]], 1))
            if i + j <= 1:
                tris.append(np.stack([grid[(i + 1, j)], grid[(i + 1, j + 1)], grid[(i, j + 1)]], 1))
    new_faces = np.stack(tris, 1).reshape(-1, 3)   # the 9 pieces of face f stay together
    S = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(next_id, n_vertices))
    return S, new_faces


def load_ict(data: Path):
    from facelib_bake.commands.bake import _ObjTargets, _shape_files
    from facelib_bake.mesh.load import load_mesh, load_target

    neutral_path = data / "generic_neutral_mesh.obj"
    mesh = load_mesh(neutral_path)
    fast = _ObjTargets(neutral_path)
    fast.bind(mesh)
    sources = []
    for f in _shape_files((str(data),), neutral_path):
        d = fast.displacement(f)
        if d is None:
            d = load_target(f, mesh).positions - mesh.positions
        sources.append((f.stem, d, {"source": "blendshape", "arkit": f.stem}))
    return mesh, sources


def subdivided(mesh, sources):
    from facelib_bake.mesh.load import _weld

    S, faces = subdivide3(mesh.n_vertices, mesh.faces)
    pos = S @ mesh.positions
    sub = replace(mesh, positions=pos, faces=faces, uv=None if mesh.uv is None else S @ mesh.uv,
                  face_part=np.repeat(mesh.face_part, 9))
    sub = replace(sub, weld=_weld(pos, sub.vertex_part()))
    return sub, [(n, S @ d, m) for n, d, m in sources]


def bake_level(name: str, out_dir: Path, data: Path, cache: dict) -> Path:
    from facelib_bake.bake import bake_package

    size, lods, _, subdiv = LEVELS[name]
    pkg = out_dir / f"ict-{name}.facepkg"
    if (pkg / "package.json").is_file():
        return pkg
    if "ict" not in cache:
        cache["ict"] = load_ict(data)
    mesh, sources = cache["ict"]
    if subdiv:
        mesh, sources = subdivided(mesh, sources)
    t0, c0 = time.perf_counter(), time.process_time()
    summary = bake_package(mesh, sources, pkg, map_size=size, units="cm", lods=lods, progress=False)
    info = {"level": name, "bake_wall_s": time.perf_counter() - t0, "bake_cpu_s": time.process_time() - c0,
            "triangles_baked": int(len(mesh.faces)), "vertices_baked": int(mesh.n_vertices),
            "map_errors": summary.get("map_errors", {})}
    (out_dir / f"ict-{name}.bake.json").write_text(json.dumps(info, indent=1))
    print(f"baked {name}: {len(mesh.faces)} triangles at {size}² in {info['bake_wall_s']:.0f} s", file=sys.stderr)
    return pkg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "build" / "levels"))
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("levels", nargs="*", default=list(LEVELS))
    args = ap.parse_args()
    data = Path(args.data)
    if not (data / "generic_neutral_mesh.obj").is_file():
        print(f"no ICT-FaceKit at {data}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache: dict = {}
    for name in args.levels:
        print(bake_level(name, out, data, cache))
    return 0


if __name__ == "__main__":
    sys.exit(main())
