"""`validate --blendshapes` on ICT-FaceKit: texel conflicts at 512² measured on its 57 shapes.

The geometric proxy finds 8,016 conflicting pairs on M_Face, 7,990 of them nostril interiors
and 12 in the eyelid slits; measured on the shapes' motion the eyelids and mouth corners
come out on top."""
from __future__ import annotations

import numpy as np
import pytest

from facelib_bake.commands.bake import load_blendshapes
from facelib_bake.mesh.face_region import find_face_region
from facelib_bake.mesh.findings import validate_mesh
from facelib_bake.mesh.load import load_mesh

pytestmark = pytest.mark.shared_data


@pytest.fixture(scope="session")
def ict_motion(ict_dir):
    neutral = ict_dir / "generic_neutral_mesh.obj"
    mesh = load_mesh(neutral)
    shapes = {name: d for name, d, _ in load_blendshapes([str(ict_dir)], neutral, mesh)}
    (tc,) = [f for f in validate_mesh(mesh, map_size=512, displacements=shapes) if f.code == "uv.texel_conflict"]
    return mesh, shapes, tc


def test_ict_eyelids_and_mouth_corners_come_first(ict_motion):
    mesh, shapes, tc = ict_motion
    assert len(shapes) == 57
    region = find_face_region(mesh)
    assert tc.part.split(",")[0] == "M_Face" and "proxy" not in tc.message
    pairs = np.array(tc.vertices).reshape(-1, 2)         # the worst 25 pairs (where lists 50 ids)
    P = mesh.positions
    lim = 0.1 * region.eye_distance

    def near(loop):
        d = np.linalg.norm(P[pairs.ravel()][:, None] - P[loop][None], axis=2).min(axis=1)
        return (d.reshape(-1, 2) < lim).all(axis=1)
    eyes = np.concatenate(region.eyes)
    assert (near(eyes) | near(region.mouth)).all()       # every listed pair is at an eye or the mouth
    # both lids, both eyes: pairs on either side of the eye's centre line, left and right
    lids = pairs[near(eyes)]
    above = P[lids, 1] > P[eyes, 1].mean()
    assert (above[:, 0] != above[:, 1]).any()
    assert (P[lids, 0] < 0).any() and (P[lids, 0] > 0).any()
    # the message names the shapes that disagree: the eye shapes at the top
    worst = tc.message.split("Worst: ")[1].split(". Shapes")[0]
    assert worst.startswith("on M_Face") and worst.count("at the eye openings") == 3
    assert any(s in worst for s in ("eyeLook", "eyeBlink", "eyeSquint"))
    # far more of the face's conflicts sit at the openings than the proxy's 26 of 8,016
    counts = tc.message.split("M_Face: ")[1].split(")")[0]
    at_eyes = int(counts.split(" at the eye openings")[0].split("(")[1])
    at_mouth = int(counts.split(" at the mouth opening")[0].rsplit(" ", 1)[1])
    assert at_eyes > 300 and at_mouth > 30


def test_ict_mouth_corners_rank_high(ict_motion):
    """The mouth's conflicting pairs lie at the corners (lips meet), not mid-lip."""
    from facelib_bake.uv.density import footprint_pairs, motion_difference
    mesh, shapes, _ = ict_motion
    region = find_face_region(mesh)
    face = np.nonzero(mesh.face_part == mesh.parts.index("M_Face"))[0]
    pairs = footprint_pairs(mesh, 512, face)
    score, _ = motion_difference(pairs, np.stack(list(shapes.values())))
    P = mesh.positions
    mouth = P[region.mouth]
    d = np.linalg.norm(P[pairs.ravel()][:, None] - mouth[None], axis=2).min(axis=1).reshape(-1, 2)
    at_mouth = (d < 0.1 * region.eye_distance).all(axis=1) & (score > 0.1)
    assert at_mouth.sum() > 30
    width = np.abs(mouth[:, 0]).max()
    x = np.abs(P[pairs[at_mouth]][:, :, 0]).mean(axis=1)
    assert np.median(x) > 0.6 * width                    # toward the corners
