#!/usr/bin/env python3
"""Do the muscles hold on faces the template was not tuned on? ICT-FaceKit's neutral and
identity-like variants of it (smooth warps of face width, jaw width and depth, nose and lip
size by 10-15%, facelib_bake/muscles/variants.py), each with ICT's own expression deltas as the
truth: per AU, the cosine between the placed muscle's displacement and the blend shape over
the vertices the shape moves > 10% of its largest displacement (every part), and the gap left
between the lid margins at a full blink.

    .venv/bin/python scripts/muscle_variants.py [--variants N] [--seed S] [--package SIZE] [--json]

--package SIZE also bakes each face's muscles into a package at SIZE² and measures the maps
read back from it (glb vertices, tangent frames, EXR texels), as a user's runtime sees them.
"""
import argparse
import json
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))

from facelib_bake.muscles import holds  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ict", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--variants", type=int, default=4)
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--package", type=int, default=0, help="also measure maps read back from a package baked at this size")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        results = holds.evaluate(Path(a.ict), a.variants, a.seed, package_size=a.package, workdir=Path(tmp))
    if a.json:
        print(json.dumps([{k: v for k, v in r.items() if k != "rigid_positions"} for r in results], indent=1))
    else:
        print(holds.table(results))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
