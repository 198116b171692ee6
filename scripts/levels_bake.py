#!/usr/bin/env python3
"""The four ICT-FaceKit levels of scripts/bench_levels.py, baked once and cached.

    .venv/bin/python scripts/levels_bake.py [--out build/levels] [--data ../shared/data/ict-facekit] [--ultra-size N] [LEVEL...]

Low: the coarsest of 3 LODs of a 128² bake; Medium: ICT at 256²; High: ICT at 512²; Ultra:
ICT's level 0 with every triangle split into 9 (edges in thirds, ~470k triangles) reading
the maps of ICT's own bake at Ultra's map size (1024², or --ultra-size: at 128² it reads
Low's maps): the texture-space path, no bake of its own (facelib_bake/refine.py); its bake
error is measured at its vertices against the targets' displacement interpolated linearly
(the subdivided target minus the subdivided neutral). A level whose package.json exists is
not baked again (delete the folder to redo it).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))

# name: (map size, LODs baked, LOD the level draws, refined from ICT's bake at its map size)
LEVELS = {"low": (128, 3, -1, False), "medium": (256, 1, 0, False), "high": (512, 1, 0, False),
          "ultra": (1024, 1, 0, True)}      # ultra: refined (facelib_bake/refine.py), not baked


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


def base_for(size: int) -> str:
    """The level whose level 0 is ICT at `size`² (Ultra refines it), else "base-SIZE" (ICT
    baked at that size, one LOD, for Ultra alone)."""
    return next((n for n, lv in LEVELS.items() if not lv[3] and lv[0] == size), f"base-{size}")


def bake_level(name: str, out_dir: Path, data: Path, cache: dict, ultra_size: int | None = None) -> tuple[Path, int]:
    """(the level's package, its map size), baked or refined if not there yet."""
    from facelib_bake.bake import bake_package

    if name.startswith("base-"):
        size, lods, refine = int(name[5:]), 1, False
    else:
        size, lods, _, refine = LEVELS[name]
    if refine:
        size = ultra_size or size
    pkg = out_dir / (f"ict-{name}.facepkg" if not refine or size == LEVELS[name][0] else f"ict-{name}-{size}.facepkg")
    if (pkg / "package.json").is_file():
        return pkg, size
    if "ict" not in cache:
        cache["ict"] = load_ict(data)
    mesh, sources = cache["ict"]
    t0, c0 = time.perf_counter(), time.process_time()
    if refine:
        from facelib_bake.refine import refine_package
        base, _ = bake_level(base_for(size), out_dir, data, cache)
        t0, c0 = time.perf_counter(), time.process_time()
        summary = refine_package(base, pkg, mesh, sources)
        tris, verts = summary["triangles"], summary["vertices"]
    else:
        summary = bake_package(mesh, sources, pkg, map_size=size, units="cm", lods=lods, progress=False)
        tris, verts = int(len(mesh.faces)), int(mesh.n_vertices)
    info = {"level": name, "map_size": size, "bake_wall_s": time.perf_counter() - t0,
            "bake_cpu_s": time.process_time() - c0, "triangles_baked": tris, "vertices_baked": verts,
            "refined_from": str(base) if refine else None, "map_errors": summary.get("map_errors", {})}
    pkg.with_name(pkg.name.removesuffix(".facepkg") + ".bake.json").write_text(json.dumps(info, indent=1))
    print(f"{'refined' if refine else 'baked'} {name}: {tris} triangles at {size}² in {info['bake_wall_s']:.0f} s",
          file=sys.stderr)
    return pkg, size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "build" / "levels"))
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--ultra-size", type=int, default=None, help="Ultra's map size (default 1024)")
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
        print(bake_level(name, out, data, cache, args.ultra_size)[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
