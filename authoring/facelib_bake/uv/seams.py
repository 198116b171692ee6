"""UV seams: edges where the welded surface continues but its UVs jump to another place.

The skin simulation runs on the map's texels, and its springs stop at chart borders; a
seam through the face region is therefore a line along which the animated skin tears or
creases. Seams belong behind the head, under the chin or inside the mouth.
"""
from __future__ import annotations

import numpy as np

from ..findings import Finding
from ..mesh.load import FaceMesh


def seam_edges(mesh: FaceMesh, faces: np.ndarray | None = None) -> np.ndarray:
    """(S, 2) render-vertex pairs (one side of each seam edge) among `faces` (default all)."""
    fi = np.arange(len(mesh.faces)) if faces is None else np.asarray(faces)
    f = mesh.faces[fi]
    r = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1).reshape(-1, 2)
    w = mesh.weld[r]
    n = int(mesh.weld.max()) + 1
    wkey = w.min(1) * n + w.max(1)
    # the render pair of each corner, oriented by weld id so both sides compare equal when joined
    swap = w[:, 0] > w[:, 1]
    rr = np.where(swap[:, None], r[:, ::-1], r)
    order = np.argsort(wkey, kind="stable")
    wk, rr_s = wkey[order], rr[order]
    _, start, counts = np.unique(wk, return_index=True, return_counts=True)
    two = start[counts == 2]
    differ = (rr_s[two] != rr_s[two + 1]).any(axis=1)
    return rr_s[two[differ]]


def check_seams_in_face(mesh: FaceMesh, region) -> list[Finding]:
    skin_faces = np.nonzero(mesh.face_part == region.skin_part)[0]
    seams = seam_edges(mesh, skin_faces)
    if not len(seams):
        return []
    inside = region.vertex_mask[seams].all(axis=1)
    if not inside.any():
        return []
    e = seams[inside]
    verts = np.unique(e)
    uv = mesh.uv[e].mean(axis=1)
    skin = mesh.parts[region.skin_part]
    est = "from its eye and mouth openings" if region.how == "openings" else "estimated from the nose tip"
    return [Finding("uv.seam_in_face", "warning",
                    f"{len(e)} UV seam edges cross the face region of {skin} ({est}): the skin simulation's "
                    "springs stop at seams, so the animated skin can tear or crease along them, and "
                    "bilinear sampling blends across the seam's two sides",
                    "move the seams behind the head, under the chin or into the mouth (re-cut the UVs there), "
                    "or accept a visible line when the skin simulation is on",
                    count=len(e), vertices=verts, uv=uv, part=skin)]
