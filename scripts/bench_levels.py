#!/usr/bin/env python3
"""Benchmark (not a test): the paper's table 1 on ICT-FaceKit at four levels, beside the
per-vertex peer measured in the same run on the same vertices.

    .venv/bin/python scripts/bench_levels.py [--frames 60] [--threads 0] [--size 512x512] [--levels low medium high ultra] [--ultra-size N]

Bakes (once, cached in build/levels/, scripts/levels_bake.py) Low (coarsest of 3 LODs, 128²),
Medium (256²), High (512²) and Ultra (ICT split 1→9, ~470k triangles, reading the maps of ICT's
1024² bake: the texture-space path; --ultra-size 128 reads Low's); then per level
runs build/bin/facelib-bench --json on the CPU path (drawing through OSMesa/llvmpipe) in
three scenarios — live (60 Hz stream, every weight changes every frame), held (key
expressions, interpolation only: the paper's case) and rest (a held expression, the skin
asleep) — and the per-vertex peer: facelib-bench's plain C blend loop and numpy/BLAS
(weights @ shapes) over the maps' own per-vertex shapes. Also at each level: polygons, map
size, ms per stage, frames per second, CPU/GPU memory, bake error (report.json, LOD 0).
Writes build/levels/levels.json and build/levels/levels.png (time per stage against
polygons). On a shared machine compare ratios within one run; run it twice.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))
from levels_bake import LEVELS, bake_level  # noqa: E402

STAGES = ["compose", "interp", "sim", "displace", "draw"]   # then the render passes, as facelib-bench reports them
KEY = "proc_ms_per_frame"   # process CPU time (--clock wall: the wall clock)


def numpy_peer(shapes_file: Path, n: int, nv: int, frames: int) -> tuple[float, float]:
    """ms per frame (wall, process CPU) of rest + weights @ shapes (one BLAS matrix-vector product)."""
    S = np.fromfile(shapes_file, dtype=np.float32).reshape(n, nv * 3)
    rest = np.zeros(nv * 3, np.float32)
    out = np.empty_like(rest)
    times, cpu = [], []
    for f in range(frames + 2):
        w = (0.5 + 0.45 * np.sin(0.21 * f + 1.7 * np.arange(n))).astype(np.float32)
        t0, c0 = time.perf_counter(), time.process_time()
        np.add(rest, w @ S, out=out)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.mean(times[2:]) * 1e3), float(np.mean(cpu[2:]) * 1e3)


def bake_error(pkg: Path) -> dict:
    rep = json.loads((pkg / "report.json").read_text())
    rel = [m["bake_error"]["rel_rms"] for m in rep["maps"] if m.get("bake_error")]
    mx = [m["bake_error"]["rel_max"] for m in rep["maps"] if m.get("bake_error")]
    return {"median_rel_rms": float(np.median(rel)), "worst_rel_rms": float(np.max(rel)),
            "median_rel_max": float(np.median(mx)), "of": "LOD 0 vertices (report.json)"}


def plot(rows: list, path: Path) -> None:
    """Log-log: ms per frame of each stage (live scenario, CPU path) and of the peers,
    against triangles. Drawn with Pillow (no plotting library in the venv)."""
    from PIL import Image, ImageDraw

    W, H, L, R, T, B = 900, 560, 80, 190, 40, 60
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    xs = [r["triangles"] for r in rows]
    series = {s: [r["live"]["stages"].get(s, {}).get(KEY, 0) for r in rows] for s in STAGES if s != "interp"}
    series["interp (held)"] = [r["held"]["stages"].get("interp", {}).get(KEY, 0) for r in rows]
    series["render passes"] = [sum(v.get(KEY, 0) for k, v in r["live"]["stages"].items() if k not in STAGES) for r in rows]
    series["peer C loop"] = [r["peer_c_proc_ms" if KEY.startswith("proc") else "peer_c_ms"] for r in rows]
    series["peer numpy"] = [r["peer_numpy_proc_ms" if KEY.startswith("proc") else "peer_numpy_ms"] for r in rows]
    series = {k: v for k, v in series.items() if any(x > 0 for x in v)}
    vals = [v for s in series.values() for v in s if v > 0]
    lo, hi = np.log10(min(vals)) - 0.2, np.log10(max(vals)) + 0.2
    # one column per level, in the order run (Medium and High share ICT's mesh: 52k triangles)
    order = {id(r): i for i, r in enumerate(rows)}
    X = lambda i: L + (i + 0.5) / len(rows) * (W - L - R)
    Y = lambda y: H - B - (np.log10(y) - lo) / (hi - lo) * (H - T - B)
    d.rectangle([L, T, W - R, H - B], outline="black")
    for e in range(int(np.floor(lo)), int(np.ceil(hi)) + 1):
        for m in (1, 2, 5):
            v = m * 10.0 ** e
            if lo <= np.log10(v) <= hi:
                d.line([L, Y(v), W - R, Y(v)], fill=(225, 225, 225))
                d.text((L - 50, Y(v) - 6), f"{v:g}", fill="black")
    for i, r in enumerate(rows):
        d.line([X(i), T, X(i), H - B], fill=(235, 235, 235))
        d.text((X(i) - 30, H - B + 6), f"{r['level']} {r['triangles'] // 1000}k tris", fill="black")
        d.text((X(i) - 30, H - B + 20), f"map {r['map_size']}^2", fill="black")
    d.text((L, 12), f"ICT-FaceKit, CPU path, live 60 Hz stream: ms per frame per stage by level (log scale, "
                    f"{'process CPU time' if KEY.startswith('proc') else 'wall clock'})", fill="black")
    d.text((L + 250, H - 22), "level: triangles drawn, map size", fill="black")
    colours = [(200, 30, 30), (30, 120, 200), (20, 150, 60), (150, 60, 180), (120, 120, 120), (30, 200, 200),
               (0, 0, 0), (230, 140, 0)]
    for k, (name, ys) in enumerate(series.items()):
        c = colours[k % len(colours)]
        pts = [(X(i), Y(y)) for i, y in enumerate(ys) if y > 0]
        if len(pts) > 1:
            d.line(pts, fill=c, width=3 if name.startswith("peer") else 2)
        for p in pts:
            d.ellipse([p[0] - 3, p[1] - 3, p[0] + 3, p[1] + 3], fill=c)
        d.line([W - R + 15, T + 20 + 18 * k, W - R + 40, T + 20 + 18 * k], fill=c, width=3)
        d.text((W - R + 45, T + 14 + 18 * k), name, fill="black")
    img.save(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "build" / "levels"))
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--threads", type=int, default=0, help="CPU stages' threads (0 = all cores)")
    ap.add_argument("--size", default="512x512", help="viewport of the headless frame")
    ap.add_argument("--levels", nargs="+", default=list(LEVELS), choices=list(LEVELS))
    ap.add_argument("--ultra-size", type=int, default=None,
                    help="Ultra's map size (default 1024; 128 = Low's: the same maps under 45x the triangles)")
    ap.add_argument("--quality", type=int, default=0, choices=[0, 1, 2, 3],
                    help="render quality of the drawn frame (0: colour + normals, the frame the issue measured; 3: all passes)")
    ap.add_argument("--quantised", action="store_true",
                    help="the CPU path's maps quantised (fl_face_options.compose_quantised: fewer bytes, not fl_compose_cpu's bits)")
    ap.add_argument("--bench", default=str(REPO / "build" / "bin" / "facelib-bench"))
    ap.add_argument("--clock", choices=["proc", "wall"], default="proc",
                    help="figures in the table and plot: process CPU time (default: the work, on a shared machine) or wall")
    args = ap.parse_args()
    blas = str(args.threads) if args.threads > 0 else ""
    if os.environ.get("OPENBLAS_NUM_THREADS", "") != blas and blas:
        # numpy read its BLAS thread count at import: run again with the peer on as many threads as the
        # CPU stages (with its default, OpenBLAS's idle workers spin on a busy machine and their time counts)
        env = dict(os.environ, OPENBLAS_NUM_THREADS=blas, OMP_NUM_THREADS=blas, MKL_NUM_THREADS=blas)
        os.execve(sys.executable, [sys.executable, *sys.argv], env)
    global KEY
    KEY = "proc_ms_per_frame" if args.clock == "proc" else "ms_per_frame"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = Path(args.data)
    if not (data / "generic_neutral_mesh.obj").is_file():
        print(f"no ICT-FaceKit at {data}", file=sys.stderr)
        return 2
    if not Path(args.bench).is_file():
        print(f"{args.bench} is missing: run `make runtime` first", file=sys.stderr)
        return 2
    cache: dict = {}
    rows = []
    runs = [(n, LEVELS[n][2]) for n in args.levels]
    if "low" in args.levels:   # Low's 128² maps under its finest LOD: the same texture-space work, 6x the triangles
        runs.insert(args.levels.index("low") + 1, ("low", 0))
    for name, lod in runs:
        pkg, size = bake_level(name, out, data, cache, args.ultra_size)
        label = name if lod == LEVELS[name][2] else f"{name}@lod{lod}"
        js = out / f"{label}.bench.json"
        cmd = [args.bench, str(pkg), "--json", str(js), "--cpu-only", "--frames", str(args.frames), "--size", args.size,
               "--lod", str(lod), "--threads", str(args.threads), "--quality", str(args.quality),
               # each frame ends with its pixels read back, so llvmpipe's threads finish it inside
               # the frame: with frames overlapping (facelib-bench's default) the next frame's
               # stages would count llvmpipe's CPU as theirs (process CPU time)
               "--readback-sync"] + \
              (["--quantised"] if args.quantised else [])
        print("$", " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, check=True)
        b = json.loads(js.read_text())
        cpu = b["paths"]["cpu"]
        peer = b["peer"]
        np_ms, np_proc = numpy_peer(Path(peer["shapes_file"]), peer["shapes"], peer["vertices"], max(args.frames, 50))
        Path(peer["shapes_file"]).unlink()
        row = {"level": label, "triangles": b["triangles"], "vertices": b["vertices"], "map_size": size,
               "maps": b["maps"], "threads": b["threads"], "quality": b["quality"], "viewport": b["viewport"], "context": b["context"],
               "live": cpu["live"], "held": cpu["held"], "rest": cpu["rest"], "peer_c_ms": peer["c_loop_ms"],
               "peer_c_proc_ms": peer["c_loop_proc_ms"],
               "peer_numpy_ms": np_ms, "peer_numpy_proc_ms": np_proc, "peer_numpy_blas_threads": blas or "default", "peak_rss_mb": b["peak_rss_mb"], "package_pixels_mb": b["package_cpu_mb"],
               "kernels": b.get("kernels"),
               "bake_error": bake_error(pkg)}
        bj = pkg.with_name(pkg.name.removesuffix(".facepkg") + ".bake.json")
        if bj.is_file():
            row["bake_s"] = json.loads(bj.read_text())["bake_wall_s"]
        rows.append(row)
    (out / "levels.json").write_text(json.dumps(rows, indent=1))
    plot(rows, out / "levels.png")
    ms = lambda r, sc, s: r[sc]["stages"].get(s, {}).get(KEY, 0.0)
    passes = lambda r, sc: sum(v.get(KEY, 0) for k, v in r[sc]["stages"].items() if k not in STAGES)
    frame = lambda r, sc: r[sc]["frame_proc_ms" if KEY.startswith("proc") else "frame_ms"]
    pc = "peer_c_proc_ms" if KEY.startswith("proc") else "peer_c_ms"
    pn = "peer_numpy_proc_ms" if KEY.startswith("proc") else "peer_numpy_ms"
    print(f"\nICT-FaceKit levels, CPU path ({rows[0]['threads']} threads), draw: {rows[0]['context']}, "
          f"viewport {args.size}, render quality {args.quality}, {args.frames} frames per scenario; ms per frame of "
          f"{'process CPU time' if KEY.startswith('proc') else 'wall clock'}; numpy on {blas or 'its default'} BLAS thread(s)")
    print(f"{'level':9s} {'tris':>7s} {'map':>5s} | {'live: compose':>13s} {'sim':>6s} {'displ':>6s} {'draw':>6s} "
          f"{'passes':>6s} {'frame':>7s} {'fps':>5s} | {'held: interp':>12s} {'sim':>6s} {'displ':>6s} | {'rest: sim':>9s} | "
          f"{'peer C':>6s} {'numpy':>6s} | {'live/peer':>9s} {'held/peer':>9s} | {'CPU MB':>6s} {'GPU MB':>6s} "
          f"{'RSS MB':>6s} | {'bake relRMS':>11s}")
    for r in rows:
        peer = min(r[pc], r[pn])
        live = ms(r, "live", "compose") + ms(r, "live", "sim") + ms(r, "live", "displace")
        held = ms(r, "held", "interp") + ms(r, "held", "sim") + ms(r, "held", "displace")
        print(f"{r['level']:9s} {r['triangles']:7d} {r['map_size']:5d} | {ms(r, 'live', 'compose'):13.3f} "
              f"{ms(r, 'live', 'sim'):6.3f} {ms(r, 'live', 'displace'):6.3f} {ms(r, 'live', 'draw'):6.2f} "
              f"{passes(r, 'live'):6.2f} {frame(r, 'live'):7.2f} {1000.0 / frame(r, 'live'):5.1f} | "
              f"{ms(r, 'held', 'interp'):12.3f} {ms(r, 'held', 'sim'):6.3f} {ms(r, 'held', 'displace'):6.3f} | {ms(r, 'rest', 'sim'):9.3f} | "
              f"{r[pc]:6.3f} {r[pn]:6.3f} | {live / peer:9.1f} {held / peer:9.1f} | "
              f"{r['live']['cpu_mb'] - r['package_pixels_mb']:6.1f} {r['live']['gpu_mb']:6.1f} {r['peak_rss_mb']:6.1f} | "
              f"{r['bake_error']['median_rel_rms'] * 100:10.2f}%")
    # the paper's point: texture-space stages cost the same under any mesh reading the same maps
    same = [(r, q) for r in rows for q in rows if r is not q and r["level"] == "low" and q["map_size"] == r["map_size"]]
    if same:
        print(f"\ntexture-space stages against Low at the same map size (ms per frame of "
              f"{'process CPU time' if KEY.startswith('proc') else 'wall clock'}; ratio = level / Low):")
        for r, q in same:
            tex = {"live compose": ("live", "compose"), "held interp": ("held", "interp"), "live sim": ("live", "sim"),
                   "held sim": ("held", "sim")}
            parts = [f"{k} {ms(q, *v):.3f}/{ms(r, *v):.3f} = {ms(q, *v) / max(ms(r, *v), 1e-9):.2f}x" for k, v in tex.items()]
            lt = ms(q, "live", "compose") + ms(q, "live", "sim")
            lr = ms(r, "live", "compose") + ms(r, "live", "sim")
            ht = ms(q, "held", "interp") + ms(q, "held", "sim")
            hr = ms(r, "held", "interp") + ms(r, "held", "sim")
            print(f"{q['level']:9s} ({q['triangles']} triangles) vs low ({r['triangles']}) at {r['map_size']}²: "
                  + "; ".join(parts) + f"; live compose+sim {lt / max(lr, 1e-9):.2f}x, held interp+sim "
                  f"{ht / max(hr, 1e-9):.2f}x")
            q["texture_space_vs_low"] = {"live": lt / max(lr, 1e-9), "held": ht / max(hr, 1e-9)}
        (out / "levels.json").write_text(json.dumps(rows, indent=1))
    print("\nkernels against their dense references (thread CPU time, 1 thread, per call):")
    for r in rows:
        k = r.get("kernels")
        if k:
            print(f"{r['level']:9s} {r['map_size']:5d}: compose dense {k['compose_dense_ms']:8.3f} sparse {k['compose_sparse_ms']:7.3f} "
                  f"({k['compose_dense_ms'] / k['compose_sparse_ms']:4.1f}x, {k['map_tiles'] / k['map_tiles_dense'] * 100:.0f}% of "
                  f"tiles, {k['sparse_mb']:.1f} MB"
                  + (f", its bytes read alone {k['compose_sparse_read_ms']:.3f}; {k['pool_threads']} threads wall median "
                     f"{k['compose_sparse_pool_ms']:.3f} best {k['compose_sparse_pool_min_ms']:.3f}" if "compose_sparse_read_ms" in k else "")
                  + f"); sim sub-step dense {k['sim_substep_dense_ms']:8.3f} tiles "
                  f"{k['sim_substep_tiles_ms']:7.3f} ({k['sim_substep_dense_ms'] / k['sim_substep_tiles_ms']:4.1f}x), "
                  f"{k['substeps_60hz']} sub-steps at 60 Hz"
                  + (f"; displace plain C {k['displace_c_ms']:6.3f} {k['displace_kernel']} {k['displace_fast_ms']:6.3f} "
                     f"({k['displace_c_ms'] / k['displace_fast_ms']:4.1f}x)" if "displace_c_ms" in k else ""))
    print("(live/peer, held/peer: compose+sim+displace and interp+sim+displace over the faster peer; process_time "
          "has a coarse tick on some systems; CPU MB: the face's own (the package pixels the bench keeps for its peer left out); RSS: the whole bench process; "
          f"JSON {out / 'levels.json'}, plot {out / 'levels.png'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
