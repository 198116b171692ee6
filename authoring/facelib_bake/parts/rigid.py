"""The mouth's rigid parts (teeth, gums, tongue: the skull carries the upper, the jaw the lower)
at each render vertex, which the bake displaces in the model axes (bake.displacement_frames).

By part name first (materials.RIGID_KINDS). A mesh that names none (an OBJ without `usemtl`
lines, parts called material_0, …) has them found the way the muscles find them: the small
connected pieces whose centre lies behind the lips (muscles/skin.pieces_behind_lips), placed
by the face's landmarks. Without landmarks nothing is found and every vertex keeps its
surface frame.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from .materials import RIGID_KINDS, kind_of


def named_rigid(mesh) -> np.ndarray:
    """(N,) True on the render vertices of parts whose names say teeth, gums or tongue."""
    kinds = np.array([kind_of(p) for p in mesh.parts] + ["skin"])[mesh.vertex_part()]
    return np.isin(kinds, RIGID_KINDS)


def _position_keys(mesh) -> np.ndarray:
    """(N,) one key per distinct position: render vertices split at UV seams share theirs."""
    _, pk = np.unique(mesh.positions, axis=0, return_inverse=True)
    return pk.ravel()


def _pieces(mesh) -> np.ndarray:
    """(N,) connected piece per render vertex, joined by position."""
    from ..muscles.skin import position_pieces

    return position_pieces(_position_keys(mesh), np.asarray(mesh.faces, dtype=np.int64))


def has_loose_pieces(mesh) -> bool:
    """Whether any connected piece is small beside the largest (what pieces_behind_lips looks at):
    a mesh of one surface has no teeth to find, and needs no landmarks for it."""
    from ..muscles.skin import LOOSE_PIECE

    if not len(mesh.faces):
        return False
    piece = _pieces(mesh)
    sizes = np.bincount(piece)
    sizes = sizes[sizes > 0]
    return bool((sizes < LOOSE_PIECE * sizes.max()).any())


def rigid_vertices(mesh, landmarks: dict | None = None) -> tuple[np.ndarray, str]:
    """((N,) True on the teeth, gums and tongue; how they were found: "names", "pieces behind
    the lips" or "" when none)."""
    rigid = named_rigid(mesh)
    if rigid.any():
        return rigid, "names"
    if not landmarks:
        return rigid, ""
    from ..muscles.frame import fit_frame
    from ..muscles.place import mouth_centre
    from ..muscles.skin import pieces_behind_lips

    try:
        frame = fit_frame(landmarks)
    except FaceLibError:          # no eyes or no mouth among the landmarks: nothing to place by
        return rigid, ""
    inner, _ = pieces_behind_lips(mesh.positions, _position_keys(mesh), np.asarray(mesh.faces, dtype=np.int64),
                                  mouth_centre(landmarks), frame)
    return inner, "pieces behind the lips" if inner.any() else ""
