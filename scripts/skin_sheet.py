#!/usr/bin/env python3
"""Contact sheet of the skin render passes: one package at quality 0-3 (and optionally the
debug views), neutral and with an expression, rendered by build/bin/facelib-render.

    scripts/skin_sheet.py PACKAGE --out sheet.png [--weights jawOpen=0.6,...] [--size 384]
                          [--light X,Y,Z] [--camera YAW,PITCH,DIST] [--debug] [--keep DIR]

Rows: neutral, then the expression (when --weights is given); columns: quality 0, 1, 2, 3
(+ the shadow, irradiance, normals and wrinkles views with --debug). Each tile is labelled."""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image, ImageDraw

RENDER = Path(__file__).resolve().parents[1] / "build" / "bin" / "facelib-render"


def render(pkg: str, out: Path, weights: str, size: int, extra: list[str]) -> None:
    cmd = [str(RENDER), pkg, "--weights", weights, "--size", f"{size}x{size}", "--out", str(out), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, env={"MESA_SHADER_CACHE_DISABLE": "true"})
    if r.returncode:
        sys.exit(f"skin_sheet: {' '.join(cmd)} failed: {r.stderr.strip()}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("package")
    ap.add_argument("--out", required=True)
    ap.add_argument("--weights", default="")
    ap.add_argument("--size", type=int, default=384)
    ap.add_argument("--light")
    ap.add_argument("--camera")
    ap.add_argument("--debug", action="store_true")
    ap.add_argument("--keep", help="keep the single renders in this folder")
    a = ap.parse_args()
    view = (["--light", a.light] if a.light else []) + (["--camera", a.camera] if a.camera else [])
    cols = [(f"quality {q}", ["--quality", str(q)]) for q in range(4)]
    if a.debug:
        cols += [(d, ["--debug", d]) for d in ("shadow", "irradiance", "normals", "wrinkles")]
    rows = [("neutral", "")] + ([(a.weights, a.weights)] if a.weights else [])
    tmp = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="skin_sheet"))
    tmp.mkdir(parents=True, exist_ok=True)
    sheet = Image.new("RGB", (a.size * len(cols), (a.size + 18) * len(rows)), (20, 20, 22))
    draw = ImageDraw.Draw(sheet)
    for r, (rname, w) in enumerate(rows):
        for c, (cname, opt) in enumerate(cols):
            f = tmp / f"r{r}-{cname.replace(' ', '')}.png"
            render(a.package, f, w, a.size, view + opt)
            sheet.paste(Image.open(f).convert("RGB"), (c * a.size, r * (a.size + 18) + 18))
            draw.text((c * a.size + 4, r * (a.size + 18) + 3), f"{cname} · {rname[:40]}", fill=(230, 230, 230))
    sheet.save(a.out)
    print(f"{a.out}: {len(rows)} x {len(cols)} renders of {a.package}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
