"""Texel density for a deformation map of a given size: texel conflicts.

A vertex's displacement is read back by bilinear sampling, i.e. from the 2×2 texels around
its UV. Two vertices whose 2×2 footprints share a texel cannot be given independent
displacements. That is harmless when they are neighbours on the surface (they move
alike), and a real loss when they are far apart on the surface although close in UV:
the upper and lower eyelids across a slit, the lips across the mouth, two charts packed
too tightly. "Far on the surface" is a geodesic (Dijkstra over the welded mesh of their
part) longer than a few local edge lengths and a few texel footprints.
"""
from __future__ import annotations

import numpy as np

from ..findings import Finding
from ..mesh.load import FaceMesh

EDGE_FACTOR = 3.0       # geodesic radius, in local edge lengths, that still counts as "neighbours"
FOOTPRINT_FACTOR = 4.0  # ... and in 3D sizes of a bilinear footprint (2 texels)


def _part_graph(mesh: FaceMesh, faces: np.ndarray):
    from scipy.sparse import coo_matrix
    f = mesh.faces[faces]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    w = mesh.weld[e]
    ids, local = np.unique(w, return_inverse=True)
    local = local.reshape(-1, 2)
    length = np.linalg.norm(mesh.positions[e[:, 0]] - mesh.positions[e[:, 1]], axis=1)
    n = len(ids)
    g = coo_matrix((np.concatenate([length, length]),
                    (np.concatenate([local[:, 0], local[:, 1]]), np.concatenate([local[:, 1], local[:, 0]]))),
                   shape=(n, n)).tocsr()
    g.sum_duplicates()
    return ids, g, e, length


def conflict_pairs(mesh: FaceMesh, map_size: int, faces: np.ndarray):
    """Pairs of render vertices of `faces` (one part) that share a bilinear footprint at
    `map_size` but lie far apart on the surface. Returns ((P, 2) ids, (P,) geodesic or inf)."""
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree
    verts = np.unique(mesh.faces[faces])
    if len(verts) < 2:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    t = mesh.uv[verts] * map_size
    pairs = cKDTree(t).query_pairs(2.0, p=np.inf, output_type="ndarray")
    if not len(pairs):
        return np.zeros((0, 2), np.int64), np.zeros(0)
    cell = np.floor(t - 0.5).astype(np.int64)
    share = (np.abs(cell[pairs[:, 0]] - cell[pairs[:, 1]]) <= 1).all(axis=1)
    pairs = verts[pairs[share]]
    pairs = pairs[mesh.weld[pairs[:, 0]] != mesh.weld[pairs[:, 1]]]
    if not len(pairs):
        return np.zeros((0, 2), np.int64), np.zeros(0)

    ids, g, e, length = _part_graph(mesh, faces)
    # local scales per render vertex: mean edge length, and 3D size of one UV unit
    duv = np.linalg.norm(mesh.uv[e[:, 0]] - mesh.uv[e[:, 1]], axis=1)
    n = mesh.n_vertices
    cnt = np.bincount(e.ravel(), minlength=n)
    edge_len = np.bincount(e.ravel(), weights=np.repeat(length, 2), minlength=n) / np.maximum(cnt, 1)
    ratio = np.where(duv > 1e-12, length / np.maximum(duv, 1e-12), 0.0)
    stretch = np.bincount(e.ravel(), weights=np.repeat(ratio, 2), minlength=n) / np.maximum(cnt, 1)
    radius = np.maximum(EDGE_FACTOR * edge_len, FOOTPRINT_FACTOR * stretch * 2.0 / map_size)
    # Beyond 5% of the part's size two vertices move differently whatever the UV stretch;
    # the cap also keeps Dijkstra local where UVs are squeezed (a neck cap in a thin strip).
    vp = mesh.positions[verts]
    radius = np.minimum(radius, 0.05 * float(np.linalg.norm(vp.max(0) - vp.min(0))))
    limit = float(np.maximum(radius[pairs[:, 0]], radius[pairs[:, 1]]).max())

    a = np.searchsorted(ids, mesh.weld[pairs[:, 0]])
    b = np.searchsorted(ids, mesh.weld[pairs[:, 1]])
    src = np.unique(a)
    geo = np.full(len(pairs), np.inf)
    for s in range(0, len(src), 256):
        batch = src[s:s + 256]
        d = dijkstra(g, directed=False, indices=batch, limit=limit)
        rows = np.searchsorted(batch, a)
        sel = np.isin(a, batch)
        geo[sel] = d[rows[sel], b[sel]]
    far = geo > np.maximum(radius[pairs[:, 0]], radius[pairs[:, 1]])
    return pairs[far], geo[far]


def check_texel_conflicts(mesh: FaceMesh, map_size: int, region=None) -> list[Finding]:
    """One finding for the whole mesh; the skin part listed first, and within it the pairs
    at the eye and mouth openings (lids and lips move the most, so they matter most)."""
    from ..mesh.face_region import skin_part
    skin = region.skin_part if region is not None else skin_part(mesh)
    order = [skin] + [p for p in range(len(mesh.parts)) if p != skin]
    openings = []
    if region is not None:
        openings = [("eye openings", np.concatenate(region.eyes))] if region.eyes else []
        if region.mouth is not None:
            openings.append(("mouth opening", region.mouth))
    found, notes = [], []
    for p in order:
        faces = np.nonzero(mesh.face_part == p)[0]
        if not len(faces):
            continue
        pairs, _ = conflict_pairs(mesh, map_size, faces)
        if not len(pairs):
            continue
        gap = np.abs(mesh.uv[pairs[:, 0]] - mesh.uv[pairs[:, 1]]).max(axis=1) * map_size
        near = np.zeros(len(pairs), bool)
        if p == skin and openings:
            counts = []
            for name, loop in openings:
                d = np.linalg.norm(mesh.positions[pairs.ravel()][:, None] - mesh.positions[loop][None], axis=2)
                at = (d.min(axis=1).reshape(-1, 2) < 0.1 * region.eye_distance).all(axis=1)
                counts.append(f"{int((at & ~near).sum())} at the {name}")
                near |= at
            notes.append(f"{mesh.parts[p]}: {len(pairs)} ({', '.join(counts)}, {int((~near).sum())} elsewhere)")
        else:
            notes.append(f"{mesh.parts[p]}: {len(pairs)}")
        k = np.lexsort((gap, ~near))
        found.append((mesh.parts[p], pairs[k], gap[k]))
    if not found:
        return []
    pairs = np.concatenate([f[1] for f in found])
    gap = np.concatenate([f[2] for f in found])
    return [Finding("uv.texel_conflict", "warning",
                    f"{len(pairs)} pairs of vertices ({len(np.unique(pairs))} vertices) share a bilinear "
                    f"footprint (2×2 texels) at {map_size}² although they lie far apart on the surface "
                    f"[{'; '.join(notes)}; median UV gap {np.median(gap):.2f} texels]: eyelids or lips across "
                    "a slit, nostrils, charts squeezed to a few texels or packed too close. The map cannot "
                    "move them differently, so the bake error concentrates there",
                    f"bake with a larger --map-size than {map_size}, open the slits or space the charts in the "
                    "UVs, or let the baker's TEXCOORD_1 atlas separate them",
                    count=len(pairs), vertices=pairs.ravel(), uv=mesh.uv[pairs].mean(axis=1),
                    part=",".join(f[0] for f in found))]
