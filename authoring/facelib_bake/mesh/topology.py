"""Topology checks on the welded mesh: NaN positions, degenerate, duplicate and
non-manifold faces, inconsistent winding, coincident vertices of different parts.

Everything here works on `mesh.weld` ids (render vertices split at UV seams welded back
within their part), so a UV seam is never mistaken for a crack or a boundary, and parts
(materials) stay apart: ICT-FaceKit's lash roots sit exactly on the skin but belong to
other parts, and must stay separate.
"""
from __future__ import annotations

import numpy as np

from ..findings import Finding
from .load import FaceMesh


def bbox_diagonal(mesh: FaceMesh) -> float:
    p = mesh.positions[np.isfinite(mesh.positions).all(axis=1)]
    return float(np.linalg.norm(p.max(0) - p.min(0))) if len(p) else 0.0


def finite_faces(mesh: FaceMesh) -> np.ndarray:
    """(F,) bool: the face's three positions are finite."""
    ok = np.isfinite(mesh.positions).all(axis=1)
    return ok[mesh.faces].all(axis=1)


def welded_edges(mesh: FaceMesh):
    """Directed welded edges of every face corner: (E, 2) ids, (E,) face id, (E,) key of
    the undirected edge (unique id per welded vertex pair)."""
    wf = mesh.weld[mesh.faces]
    e = np.stack([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]], axis=1).reshape(-1, 2)
    fid = np.repeat(np.arange(len(wf)), 3)
    lo, hi = e.min(1), e.max(1)
    key = lo * (int(mesh.weld.max()) + 1 if len(mesh.weld) else 1) + hi
    return e, fid, key


def check_nan(mesh: FaceMesh) -> list[Finding]:
    bad = np.nonzero(~np.isfinite(mesh.positions).all(axis=1))[0]
    if not len(bad):
        return []
    faces = np.nonzero(~finite_faces(mesh))[0]
    return [Finding("mesh.nan_coordinates", "error",
                    f"{len(bad)} vertices have NaN or infinite coordinates ({len(faces)} faces use them); "
                    "nothing can be baked or rendered from them",
                    "re-export the mesh; the exporter wrote invalid numbers (check for broken "
                    "modifiers or a division by zero in a script)",
                    count=len(bad), vertices=bad, faces=faces)]


def check_degenerate(mesh: FaceMesh) -> list[Finding]:
    wf = mesh.weld[mesh.faces]
    repeated = (wf[:, 0] == wf[:, 1]) | (wf[:, 1] == wf[:, 2]) | (wf[:, 2] == wf[:, 0])
    p = mesh.positions[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    diag = bbox_diagonal(mesh)
    tiny = finite_faces(mesh) & (area <= 1e-12 * diag * diag)
    bad = np.nonzero(repeated | tiny)[0]
    if not len(bad):
        return []
    return [Finding("mesh.degenerate_face", "warning",
                    f"{len(bad)} faces have no area (repeated or collinear vertices): they have no normal "
                    "or tangent frame; the baker skips them",
                    "dissolve degenerate faces (Blender: Mesh > Clean Up > Degenerate Dissolve; "
                    "MeshLab: Remove Zero Area Faces)",
                    count=len(bad), faces=bad, part=_parts_of(mesh, bad))]


def check_duplicate(mesh: FaceMesh) -> list[Finding]:
    wf = np.sort(mesh.weld[mesh.faces], axis=1)
    _, first, inverse, counts = np.unique(wf, axis=0, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    dup = np.nonzero((counts[inverse] > 1) & (np.arange(len(wf)) != first[inverse]))[0]
    if not len(dup):
        return []
    return [Finding("mesh.duplicate_face", "warning",
                    f"{len(dup)} faces repeat another face's vertices: they z-fight when rendered and "
                    "count twice in the bake",
                    "delete the duplicates (Blender: Mesh > Clean Up > Delete Loose / Merge; "
                    "MeshLab: Remove Duplicate Faces)",
                    count=len(dup), faces=dup, part=_parts_of(mesh, dup))]


def check_edges(mesh: FaceMesh) -> list[Finding]:
    """Non-manifold edges (more than two faces) and inconsistent winding (two faces
    traversing their shared edge in the same direction)."""
    e, fid, key = welded_edges(mesh)
    valid = e[:, 0] != e[:, 1]
    e, fid, key = e[valid], fid[valid], key[valid]
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    uniq, start, counts = np.unique(key_s, return_index=True, return_counts=True)
    out = []
    nm = counts > 2
    if nm.any():
        edges_idx = np.concatenate([order[s:s + c] for s, c in zip(start[nm], counts[nm])])
        faces = np.unique(fid[edges_idx])
        verts = np.unique(e[order[start[nm]]])
        out.append(Finding("mesh.non_manifold_edge", "warning",
                           f"{int(nm.sum())} edges are shared by more than two faces: normals, tangent frames "
                           "and boundary loops (eye/mouth holes) are ambiguous there",
                           "split or delete the extra faces (Blender: Select > All by Trait > Non Manifold)",
                           count=int(nm.sum()), faces=faces, vertices=_render_ids(mesh, verts),
                           part=_parts_of(mesh, faces)))
    two = counts == 2
    a, b = order[start[two]], order[start[two] + 1]
    same_dir = e[a, 0] == e[b, 0]
    if same_dir.any():
        faces = np.unique(np.concatenate([fid[a[same_dir]], fid[b[same_dir]]]))
        # On the skin every displacement along the normal and the shading go wrong: an error.
        # On a thin card part (lashes) it is drawn double-sided and deformed by others: a warning.
        from .face_region import skin_part
        on_skin = bool((mesh.face_part[faces] == skin_part(mesh)).any())
        out.append(Finding("mesh.inconsistent_winding", "error" if on_skin else "warning",
                           f"{int(same_dir.sum())} edges join faces wound in opposite directions: their normals "
                           "point to opposite sides, so shading, the tangent frame and every displacement along "
                           "the normal are wrong there" + ("" if on_skin else " (not on the skin part)"),
                           "make the normals consistent (Blender: Mesh > Normals > Recalculate Outside; "
                           "MeshLab: Re-Orient all faces coherently)",
                           count=int(same_dir.sum()), faces=faces, part=_parts_of(mesh, faces)))
    return out


def check_coincident(mesh: FaceMesh) -> list[Finding]:
    """Distinct welded vertices at the same position: different parts touching (kept apart
    on purpose), or, within a part, an unwelded crack (positions a hair apart)."""
    ok = np.isfinite(mesh.positions).all(axis=1)
    ids = np.nonzero(ok)[0]
    if not len(ids):
        return []
    w, first = np.unique(mesh.weld[ids], return_index=True)
    reps = ids[first]                       # one render vertex per welded vertex
    diag = bbox_diagonal(mesh)
    from scipy.spatial import cKDTree
    tree = cKDTree(mesh.positions[reps])
    pairs = tree.query_pairs(max(1e-7 * diag, 1e-12), output_type="ndarray")
    if not len(pairs):
        return []
    vp = mesh.vertex_part()[reps]
    out = []
    cross = vp[pairs[:, 0]] != vp[pairs[:, 1]]
    if cross.any():
        verts = np.unique(pairs[cross])
        groups = _n_groups(pairs[cross], len(reps))
        names = sorted({mesh.parts[i] for i in vp[verts]})
        out.append(Finding("mesh.coincident_vertices", "info",
                           f"{len(verts)} vertices in {groups} groups sit at the same position in different parts "
                           f"({', '.join(names)}); they are kept apart (each part deforms with its own maps)",
                           "nothing to do; do not merge vertices by distance, that would weld these parts "
                           "together (e.g. eyelashes to the skin)",
                           count=len(verts), vertices=_render_ids(mesh, w[verts]), part=",".join(names)))
    same = ~cross
    if same.any():
        verts = np.unique(pairs[same])
        names = sorted({mesh.parts[i] for i in vp[verts]})
        out.append(Finding("mesh.coincident_vertices", "warning",
                           f"{len(verts)} vertices of one part lie within {1e-7 * diag:.2g} units of another "
                           "but are not joined: the surface has a crack there that opens when it deforms",
                           "merge them (Blender: Mesh > Clean Up > Merge by Distance, on that part only)",
                           count=len(verts), vertices=_render_ids(mesh, w[verts]), part=",".join(names)))
    return out


def _n_groups(pairs: np.ndarray, n: int) -> int:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return len(np.unique(labels[np.unique(pairs)]))


def _render_ids(mesh: FaceMesh, weld_ids: np.ndarray) -> np.ndarray:
    """First render vertex of each welded id."""
    w, first = np.unique(mesh.weld, return_index=True)
    return first[np.searchsorted(w, weld_ids)]


def _parts_of(mesh: FaceMesh, faces: np.ndarray) -> str:
    return ",".join(mesh.parts[i] for i in np.unique(mesh.face_part[faces]))
