#!/usr/bin/env python3
"""Derive tests/data/lee-perry-smith.landmarks.json: iBUG landmarks for the Lee Perry-Smith head
(shared/data/lee-perry-smith; "Infinite, 3D Head Scan by Lee Perry-Smith", based on a work at
www.triplegangers.com, (c) Infinite Realities, CC BY 3.0 -- these derived positions carry the
same attribution).

The scan has no eye or mouth holes, so `facelib-bake muscles` cannot find its landmarks. How
they were picked, reproducibly:
1. Seven points were read off a front orthographic render of the textured mesh (x, y in model
   units on a 0.1 grid, accuracy about 0.03 = 2% of the inter-ocular distance): the four eye
   corners, the two mouth corners and the middle of the lip contact line (PICKED below).
2. Each is projected onto the surface along -z (the face looks along +z).
3. Lid points 37, 38, 40, 41 (43, 44, 46, 47) lie at 1/3 and 2/3 between the corners,
   0.06 IOD above / 0.055 IOD below the corner line (ICT-FaceKit's proportions), projected.
   The mouth is closed, so the inner lip points coincide: 60 = 48, 64 = 54, 61/67 and 63/65 at
   1/4 and 3/4 of the contact line, 62 = 66.
4. Nose tip, chin and brows come from the surface exactly as for a face with holes
   (facelib_bake.muscles.auto_landmarks.complete_from_surface).
Points not derived are null. Run: .venv/bin/python tests/data/lee_perry_smith_landmarks.py
"""
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "authoring"))
from facelib_bake.mesh.load import load_mesh  # noqa: E402
from facelib_bake.muscles.auto_landmarks import complete_from_surface  # noqa: E402
from facelib_bake.muscles.frame import fit_frame  # noqa: E402
from facelib_bake.muscles.skin import build_skin  # noqa: E402

PICKED = {36: (-0.98, 1.60), 39: (-0.40, 1.57), 42: (0.33, 1.57), 45: (0.92, 1.60),
          48: (-0.50, 0.40), 54: (0.35, 0.40), 62: (-0.07, 0.45)}


def main():
    mesh = load_mesh(REPO.parent / "shared" / "data" / "lee-perry-smith" / "LeePerrySmith.glb", uv_convention="obj")
    skin = build_skin(mesh, mesh.positions[:1], skin_parts=mesh.parts)
    z = np.array([0.0, 0.0, 1.0])

    def surf(x, y):
        return skin.project(np.array([x, y, 2.0]), z, 10.0)[0]

    lm = {i: surf(*xy) for i, xy in PICKED.items()}
    lm[60], lm[64], lm[66] = lm[48], lm[54], lm[62]
    lm[61] = lm[67] = surf(*(0.5 * (np.array(PICKED[48]) + np.array(PICKED[62]))))
    lm[63] = lm[65] = surf(*(0.5 * (np.array(PICKED[62]) + np.array(PICKED[54]))))
    iod = np.linalg.norm(0.5 * (lm[42] + lm[45]) - 0.5 * (lm[36] + lm[39]))
    for (c0, c1), ids in {(36, 39): ((37, 38), (41, 40)), (42, 45): ((43, 44), (47, 46))}.items():
        a, b = np.array(PICKED[c0]), np.array(PICKED[c1])
        for (up, down), t in zip(zip(*ids), (1 / 3, 2 / 3)):
            p = a + t * (b - a)
            lm[up] = surf(p[0], p[1] + 0.06 * iod)
            lm[down] = surf(p[0], p[1] - 0.055 * iod)
    fit_frame(lm)   # sanity: the frame fits
    lm = complete_from_surface(mesh, lm, mesh.parts)
    out = [np.round(lm[i], 5).tolist() if i in lm else None for i in range(68)]
    doc = {"about": __doc__.split("\n\n")[0].replace("\n", " "), "landmarks": out}
    (Path(__file__).parent / "lee-perry-smith.landmarks.json").write_text(json.dumps(doc, indent=1))
    print(f"{sum(x is not None for x in out)} of 68 landmarks written")


if __name__ == "__main__":
    main()
