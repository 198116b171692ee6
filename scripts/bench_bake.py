#!/usr/bin/env python3
"""Benchmark (not a test): bake ICT-FaceKit's 57 shapes and print the time and the errors.

    .venv/bin/python scripts/bench_bake.py [--sizes 256 512 1024] [--data ../shared/data/ict-facekit]

For each map size: wall and CPU time of the bake (loading excluded, timed once; the CPU
time is the figure to compare on a shared machine), then per shape
the relative RMS and max error over the vertices it moves, and the summary line the
issue's bounds are about (every shape rel RMS <= 1 %, rel max <= 25 %, median rel max
<= 5 %, no moving vertex uncovered).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    ap.add_argument("--per-shape", action="store_true", help="print every shape's errors (default: at 512 only)")
    args = ap.parse_args()

    from facelib_bake.bake import bake_package
    sys.path.insert(0, str(REPO / "scripts"))
    from levels_bake import load_ict

    data = Path(args.data)
    neutral_path = data / "generic_neutral_mesh.obj"
    if not neutral_path.is_file():
        print(f"no ICT-FaceKit at {data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    mesh, sources = load_ict(data)
    t_load = time.perf_counter() - t0
    print(f"ICT-FaceKit: {mesh.n_vertices} render vertices, {len(mesh.faces)} triangles, "
          f"{len(sources)} shapes loaded in {t_load:.1f} s")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-bake-") as tmp:
        for size in args.sizes:
            t0, c0 = time.perf_counter(), time.process_time()
            s = bake_package(mesh, sources, Path(tmp) / f"ict{size}.facepkg", map_size=size, units="cm",
                             progress=False)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            errs = s["map_errors"]
            if args.per_shape or size == 512:
                print(f"\n{size}²  per shape: rel RMS, rel max (over moving vertices), moving vertices")
                for name, e in errs.items():
                    print(f"  {name:18s} {e['rel_rms'] * 100:7.3f} % {e['rel_max'] * 100:7.2f} %  {e['vertices']:6d}")
            worst_rms = max(errs, key=lambda n: errs[n]["rel_rms"])
            worst_max = max(errs, key=lambda n: errs[n]["rel_max"])
            med_rms = statistics.median(e["rel_rms"] for e in errs.values())
            med_max = statistics.median(e["rel_max"] for e in errs.values())
            ok = (errs[worst_rms]["rel_rms"] <= 0.01 and errs[worst_max]["rel_max"] <= 0.25 and med_max <= 0.05
                  and s["uncovered"] == 0)
            rows.append((size, wall, cpu, s["timings_s"], med_rms, med_max, worst_rms, errs[worst_rms]["rel_rms"],
                         worst_max, errs[worst_max]["rel_max"], s["uncovered"], ok))
    print("\nsize  wall s   CPU s  (maps s)  median relRMS  median relMax  worst relRMS           worst relMax           uncovered  bounds")
    for size, wall, cpu, t, mr, mm, wr, wrv, wm, wmv, unc, ok in rows:
        print(f"{size:5d} {wall:7.1f} {cpu:7.1f} ({t.get('maps', 0):6.1f})  {mr * 100:10.3f} %  {mm * 100:10.2f} %  "
              f"{wrv * 100:6.3f} % {wr:14s} {wmv * 100:6.2f} % {wm:14s} {unc:6d}    {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
