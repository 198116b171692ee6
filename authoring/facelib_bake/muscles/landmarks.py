"""The 68 iBUG/Multi-PIE landmarks a template is placed by: read from a file, or found on a
mesh that has eye and mouth holes.

File (JSON): a list of 68 entries, each an OBJ vertex index (0-based, the file's `v` order;
for other formats the loaded mesh's vertex order), an [x, y, z] position, or null (not
given); or an object holding that list as "landmarks" or "idx_to_landmark_verts"
(ICT-FaceKit's vertex_indices.json).

Automatic (holes): eye corners and lid points (36-47) from the two eye boundary loops, mouth
corners and lip midpoints (48, 54, 60-67) from the mouth loop; then in the face frame the nose
tip (30, the most forward midline point between eyes and mouth), the chin (8, the midline
point furthest down-and-forward below the mouth) and the brows (17-26, above the eye corners
at ICT-measured heights, projected onto the surface).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..errors import FaceLibError
from ..mesh.load import FaceMesh, obj_positions
from ..package.schema import read_json

N_LANDMARKS = 68


def read_landmarks(path, mesh: FaceMesh) -> dict[int, np.ndarray]:
    path = Path(path)
    doc = read_json(path, "landmarks file", "landmarks.unreadable")
    if isinstance(doc, dict):
        doc = doc.get("landmarks", doc.get("idx_to_landmark_verts"))
    if not isinstance(doc, list):
        raise FaceLibError(f"{path}: expected a list of 68 landmarks (or an object with 'landmarks')", "landmarks.format")
    if len(doc) != N_LANDMARKS:
        raise FaceLibError(f"{path}: {len(doc)} landmarks, expected the {N_LANDMARKS} of the iBUG scheme", "landmarks.count")
    verts = None
    out = {}
    for i, e in enumerate(doc):
        if e is None:
            continue
        if isinstance(e, bool):
            raise FaceLibError(f"{path}: landmark {i} is {e!r}, not a vertex index or [x, y, z]", "landmarks.format")
        if isinstance(e, int):
            if verts is None:
                verts = obj_positions(mesh.source) if str(mesh.source).lower().endswith(".obj") else mesh.positions
            if not 0 <= e < len(verts):
                raise FaceLibError(f"{path}: landmark {i} is vertex {e}, outside 0..{len(verts) - 1}", "landmarks.index")
            out[i] = verts[e].astype(np.float64)
        elif isinstance(e, list) and len(e) == 3 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in e):
            p = np.asarray(e, dtype=np.float64)
            if not np.isfinite(p).all():
                raise FaceLibError(f"{path}: landmark {i} is not finite", "landmarks.format")
            out[i] = p
        else:
            raise FaceLibError(f"{path}: landmark {i} is {e!r}, not a vertex index or [x, y, z]", "landmarks.format")
    _check_on_mesh(out, mesh, str(path))
    return out


def _check_on_mesh(lm, mesh, where):
    if not lm:
        raise FaceLibError(f"{where}: gives no landmark", "landmarks.count")
    diag = float(np.linalg.norm(mesh.positions.max(0) - mesh.positions.min(0)))
    d, _ = cKDTree(mesh.positions).query(np.array(list(lm.values())))
    far = [i for i, x in zip(lm, d) if x > 0.02 * diag]
    if far:
        raise FaceLibError(f"{where}: landmarks {far} lie off the mesh (more than 2% of its size from any vertex); "
                           "are they in this mesh's units and vertex order?", "landmarks.off_mesh")


def find_landmarks(mesh: FaceMesh, units: str | None = None) -> dict[int, np.ndarray]:
    """Landmarks from the face's openings; units (mm, cm, m, in; default: what the file
    declares) make the search require a human face's size."""
    from ..mesh.load import declared_units
    from .auto_landmarks import landmarks_from_holes
    if units is None and mesh.source:
        units = declared_units(mesh.source)
    return landmarks_from_holes(mesh, None if units == "unit" else units)
