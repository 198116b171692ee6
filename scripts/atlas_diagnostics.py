#!/usr/bin/env python3
"""Diagnostics (not a test): where and why ICT-FaceKit's maps miss their vertices.

    .venv/bin/python scripts/atlas_diagnostics.py [--size 256] [--out build/atlas-diag] [--maps jawOpen ...]

Runs the bake's atlas, frames and texel fit in-process (no package, no wrinkles, no
parts), reads every map back at its vertices as the runtime does (half floats, A·RGB) and
writes, under --out:

- errors.npz: per map the per-vertex error relative to the shape's largest displacement;
- atlas.png: the atlas's triangles coloured by chart, with the texel grid where it is coarse;
- err_<map>.png: each vertex's relative error over the atlas (black 0, yellow >= 25%);
- a table (stdout): per map rel RMS / rel max, the worst vertices' part and chart, how many
  welded vertices share their bilinear footprint, how many of those move differently, and
  the UV distance (in texels) to the nearest vertex across a slit (same 3D place class,
  different motion).

The mesh and targets are cached in --out/ict.pkl (loading ICT's 57 OBJ targets ~15 s).
"""
from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))
sys.path.insert(0, str(REPO / "scripts"))


def load(data: Path, cache: Path):
    if cache.is_file():
        with open(cache, "rb") as fh:
            return pickle.load(fh)
    from levels_bake import load_ict
    mesh, sources = load_ict(data)
    with open(cache, "wb") as fh:
        pickle.dump((mesh, sources), fh, protocol=pickle.HIGHEST_PROTOCOL)
    return mesh, sources


def colour(x: np.ndarray) -> np.ndarray:
    """0..1 -> black, red, yellow (uint8 RGB)."""
    x = np.clip(x, 0, 1)[:, None]
    return (np.concatenate([np.minimum(1, 2 * x), np.clip(2 * x - 1, 0, 1), 0 * x], 1) * 255).astype(np.uint8)


def draw(path: Path, uv, faces, vals, size, scale: int, tri_rgb=None, title: str = ""):
    from PIL import Image, ImageDraw
    W = size[0] * scale
    img = Image.new("RGB", (W, W), (40, 40, 60))
    d = ImageDraw.Draw(img)
    P = np.stack([uv[:, 0] * W, (1 - uv[:, 1]) * W], 1)
    for k, f in enumerate(faces):
        pts = [tuple(P[i]) for i in f]
        if tri_rgb is not None:
            d.polygon(pts, fill=tuple(int(c) for c in tri_rgb[k]))
        else:
            d.polygon(pts, outline=(90, 90, 110))
    if vals is not None:
        order = np.argsort(vals)
        rgb = colour(vals / 0.25)
        r = max(1, scale // 3)
        for i in order:
            if vals[i] <= 0.005:
                continue
            x, y = P[i]
            d.ellipse([x - r, y - r, x + r, y + r], fill=tuple(int(c) for c in rgb[i]))
    if title:
        d.text((4, 4), title, fill=(255, 255, 255))
    img.save(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--out", default=str(REPO / "build" / "atlas-diag"))
    ap.add_argument("--maps", nargs="*", default=None, help="maps to draw (default: the 6 worst by rel max)")
    ap.add_argument("--scale", type=int, default=4, help="PNG pixels per texel")
    ap.add_argument("--no-png", action="store_true")
    args = ap.parse_args()

    from facelib_bake.bake import (BETWEEN, INTERIOR, MOVE_THRESHOLD, _finish_map, _sample_rgb,
                                   deformation_frames, displacement_frames, measure_between)
    from facelib_bake.frames import from_tangent, to_tangent
    from facelib_bake.raster import TexelFit, bilinear_weights, fit_domain
    from facelib_bake.uv.deform_atlas import _uv_area as _uv_area_of
    from facelib_bake.uv.deform_atlas import chart_ids, deformation_uv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mesh, sources = load(Path(args.data), out / "ict.pkl")
    names = [s[0] for s in sources]
    D = np.stack([s[1] for s in sources])
    size = (args.size, args.size)
    moving_any = (np.linalg.norm(D, axis=2) > MOVE_THRESHOLD).any(0)
    vpart = mesh.vertex_part()
    skin = [p for i, p in enumerate(mesh.parts) if moving_any[vpart == i].any()]
    t0 = time.perf_counter()
    duv = deformation_uv(mesh, skin, size, D)
    t_atlas = time.perf_counter() - t0
    fr, _ = deformation_frames(mesh, duv)
    dv = duv.deform
    vm = duv.vmap
    uv_d = duv.uv[dv]
    dfaces = duv.faces[np.all(dv[duv.faces], axis=1)]
    fit_faces = (np.cumsum(dv) - 1)[dfaces]
    domain, charts = fit_domain(uv_d, fit_faces, size, charts=True)
    fr, _ = displacement_frames(mesh, duv, fr)
    fr_d = tuple(a[dv] for a in fr)
    fit = TexelFit(uv_d, size, domain, labels=charts, faces=fit_faces, between=BETWEEN, interior=INTERIOR)
    print(f"atlas {t_atlas:.1f} s; {len(vm)} package vertices, {int(dv.sum())} deforming, "
          f"domain {int(domain.sum())} texels of {size[0] * size[1]}")

    chart = chart_ids(duv.faces, len(vm))
    # bilinear footprints (vertices and centroids) of two different charts must never share a texel
    fp_ids = np.concatenate([bilinear_weights(uv_d, size)[0], bilinear_weights(uv_d[fit_faces].mean(1), size)[0]])
    fp_chart = np.concatenate([chart[dv], chart[dv][fit_faces[:, 0]]])
    t, c = fp_ids.ravel(), np.repeat(fp_chart, 4)
    pairs = np.unique(np.stack([t, c], 1), axis=0)
    shared = int((np.bincount(pairs[:, 0], minlength=size[0] * size[1]) > 1).sum())
    fill = float(np.abs(_uv_area_of(duv.uv, dfaces)).sum())
    print(f"charts {chart[dv].max() + 1 - chart[dv].min()}, UV fill {100 * fill:.1f}%, "
          f"texels in the footprints of two charts: {shared}")
    part = np.asarray(mesh.parts)[vpart[vm]]
    weld = mesh.weld[vm]
    ids, _ = bilinear_weights(duv.uv, size)
    # welded vertices per texel of each vertex's footprint
    tex_of = ids[dv].ravel()
    who = np.repeat(np.flatnonzero(dv), 4)
    rel, cen, raw_max = {}, {}, {}
    for si, nm in enumerate(names):
        d = D[si][vm]
        dmax = float(np.linalg.norm(d, axis=1).max())
        moving = np.linalg.norm(d, axis=1) > MOVE_THRESHOLD
        img = np.zeros((size[1], size[0], 4))
        img[:, :, :3] = fit.solve(to_tangent(d[dv], fr_d))
        raw = np.linalg.norm(from_tangent(_sample_rgb(np.concatenate([img[:, :, :3], np.ones_like(img[:, :, :1])], 2),
                                                      duv.uv), fr) - d, axis=1) / dmax
        raw_max[nm] = float(raw[moving & dv].max())
        mag = np.linalg.norm(d[dv], axis=1)
        rgba = _finish_map(img, fit, uv_d, mag > max(MOVE_THRESHOLD, 1e-4 * mag.max()), mag.max()).astype(np.float16)
        got = from_tangent(_sample_rgb(rgba, duv.uv), fr)
        e = np.linalg.norm(got - d, axis=1) / dmax
        e[~moving] = 0
        rel[nm] = e
        cen[nm] = measure_between(rgba, duv.uv, dfaces, fr, d, moving)
    np.savez_compressed(out / "errors.npz", uv=duv.uv, faces=duv.faces, vmap=vm, chart=chart, part=part,
                        **{f"err_{k}": v for k, v in rel.items()})

    rows = sorted(names, key=lambda k: -rel[k].max())
    rms = {k: float(np.sqrt(np.mean(rel[k][np.linalg.norm(D[names.index(k)][vm], axis=1) > MOVE_THRESHOLD] ** 2)))
           for k in names}
    wr, wc, wm = max(rms, key=rms.get), max(cen, key=lambda k: cen[k]["rel_rms"]), max(cen, key=lambda k: cen[k]["rel_max"])
    print(f"fit before finishing (float64, no overshoot cap): median rel max {100 * np.median(list(raw_max.values())):.2f}%, "
          f"worst {100 * max(raw_max.values()):.2f}% ({max(raw_max, key=raw_max.get)})")
    print(f"SUMMARY {size[0]}²: median rel max {100 * np.median([rel[k].max() for k in names]):.2f}%, worst rel max "
          f"{100 * rel[rows[0]].max():.2f}% ({rows[0]}), worst rel RMS {100 * rms[wr]:.3f}% ({wr}); centroids worst "
          f"rel RMS {100 * cen[wc]['rel_rms']:.2f}% ({wc}), worst rel max {100 * cen[wm]['rel_max']:.1f}% ({wm})")
    print(f"\n{'map':18s} relRMS  relMax  median over maps rel max {100 * np.median([rel[k].max() for k in names]):.1f}%")
    for nm in rows[:12]:
        e = rel[nm]
        d = D[names.index(nm)][vm]
        dmax = float(np.linalg.norm(d, axis=1).max())
        print(f"{nm:18s} {100 * rms[nm]:5.2f}% {100 * e.max():6.1f}%")
        for v in np.argsort(-e)[:4]:
            tx = ids[v]
            share = np.isin(tex_of, tx)
            others = np.unique(who[share])
            ow = np.unique(weld[others])
            diff = others[np.linalg.norm(d[others] - d[v], axis=1) > 0.05 * dmax]
            # nearest vertex in UV (any chart) that moves differently: the other side of a slit
            far = np.flatnonzero(dv & (np.linalg.norm(d - d[v], axis=1) > 0.2 * dmax))
            duvs = np.linalg.norm(duv.uv[far] - duv.uv[v], axis=1) * size[0]
            k = int(np.argmin(duvs)) if len(far) else -1
            print(f"    v{v:6d} {100 * e[v]:5.1f}% {part[v]:14s} chart {chart[v]:4d} "
                  f"({int((chart == chart[v]).sum()):5d} v)  footprint: {len(ow):2d} welded v, {len(diff):2d} move "
                  f"differently; nearest differently-moving v {duvs[k] if k >= 0 else np.nan:5.2f} texels away "
                  f"(chart {chart[far[k]] if k >= 0 else -1}, same chart: {chart[far[k]] == chart[v] if k >= 0 else '-'})")
    # per part, worst rel max over maps
    print("\nper part: rel max over all maps (vertices)")
    allmax = np.max(np.stack([rel[k] for k in names]), 0)
    for p in np.unique(part[dv]):
        sel = dv & (part == p)
        print(f"  {p:16s} {int(sel.sum()):6d} v  worst {100 * allmax[sel].max():5.1f}%  "
              f"95th pct {100 * np.percentile(allmax[sel], 95):5.1f}%  > 25%: {int((allmax[sel] > 0.25).sum())}  "
              f"> 5%: {int((allmax[sel] > 0.05).sum())}")
    if args.no_png:
        return 0
    rng = np.random.default_rng(0)
    pal = rng.integers(60, 230, (chart.max() + 1, 3))
    fc = duv.faces[np.all(dv[duv.faces], 1)]
    draw(out / "atlas.png", duv.uv, fc, None, size, args.scale, tri_rgb=pal[chart[fc[:, 0]]], title="charts")
    draw(out / "err_all.png", duv.uv, fc, allmax, size, args.scale, title="worst rel error over all maps (yellow >= 25%)")
    for nm in (args.maps or rows[:6]):
        draw(out / f"err_{nm}.png", duv.uv, fc, rel[nm], size, args.scale, title=f"{nm} rel error (yellow >= 25%)")
    print(f"\nPNGs in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
