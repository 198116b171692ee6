#!/usr/bin/env python3
"""Print, per FACS AU with an ICT-FaceKit blend shape, the cosine similarity between the muscle
field placed by `facelib-bake muscles` (template templates/facs.json, ICT's own 68 landmarks)
and the artist's blend shape, over the positions the blend shape moves (k fitted, NNLS), and
the left/right mirror error of the placed rig.

    .venv/bin/python scripts/muscle_similarity.py [--ict DIR] [--json]
"""
import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "authoring"))

from facelib_bake.mesh.load import load_mesh  # noqa: E402
from facelib_bake.muscles import compare  # noqa: E402
from facelib_bake.muscles.fields import muscle_fields, rig_skin  # noqa: E402
from facelib_bake.muscles.landmarks import read_landmarks  # noqa: E402
from facelib_bake.muscles.place import place  # noqa: E402
from facelib_bake.muscles.template import load_template  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ict", default=str(REPO.parent / "shared" / "data" / "ict-facekit"))
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    ict = Path(a.ict)
    neutral = ict / "generic_neutral_mesh.obj"
    mesh = load_mesh(neutral)
    lm = read_landmarks(ict / "vertex_indices.json", mesh)
    rig = place(mesh, load_template(), lm, "vertex_indices.json")
    skin = rig_skin(mesh, rig)
    fields = muscle_fields(skin, rig)
    rows, shapes = [], {}
    for au, muscles, shape in compare.expand():
        if shape not in shapes:
            t = load_mesh(ict / f"{shape}.obj")
            shapes[shape] = (t.positions - mesh.positions)[skin.rep]
        cos, k, n = compare.similarity([fields[m] for m in muscles], shapes[shape])
        rows.append({"au": au, "muscles": muscles, "shape": shape, "cosine": round(cos, 3), "k": [round(x, 3) for x in k],
                     "positions": n, "required": au.rstrip("RL") in compare.REQUIRED})
    mirror = compare.mirror_error(rig)
    fmirror = compare.field_mirror_error(skin, rig, fields)
    if a.json:
        print(json.dumps({"rows": rows, "mirror_error_iod": mirror, "field_mirror_rel_rms": fmirror}, indent=1))
    else:
        print(f"{'AU':7} {'cosine':>6} {'k':>14}  {'positions':>9}  blend shape <- muscles")
        for r in rows:
            mark = " *" if r["required"] else "  "
            print(f"{r['au']:7} {r['cosine']:6.3f}{mark}{','.join(f'{x:.2f}' for x in r['k']):>12}  {r['positions']:9d}  "
                  f"{r['shape']} <- {' + '.join(r['muscles'])}")
        print("* = must be >= 0.7 (issue 3)")
        worst = max(mirror, key=mirror.get)
        print(f"left/right mirror error of the placed rig: max {mirror[worst]:.4f} IOD ({worst})")
        worst = max(fmirror, key=fmirror.get)
        print(f"left/right mirror error of the fields: max {fmirror[worst]:.4f} of the peak, RMS over the zone ({worst})")
    bad = [r for r in rows if r["required"] and r["cosine"] < 0.7]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
