"""Texel density for a deformation map of a given size: texel conflicts.

A vertex's displacement is read back by bilinear sampling, i.e. from the 2×2 texels around
its UV. Two vertices whose 2×2 footprints share a texel cannot be given independent
displacements. That matters only when they move differently.

With blend shapes (validate --blendshapes, and every bake) "move differently" is measured:
for each shape s, |d_s(a) − d_s(b)| relative to that shape's largest displacement (the
scale report.json's bake errors are relative to); a pair conflicts when that exceeds
MOTION_THRESHOLD in some shape, and pairs are ranked by their worst shape.

Without motion data a geometric proxy stands in: the two are far apart on the surface (a
geodesic, Dijkstra over the welded mesh of their part, longer than a few local edge
lengths and a few texel footprints): upper and lower eyelids across a slit, lips across
the mouth, but also nostril interiors that in fact move together.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError
from ..findings import Finding
from ..frames import norm3
from ..mesh.load import FaceMesh

EDGE_FACTOR = 3.0       # geodesic radius, in local edge lengths, that still counts as "neighbours"
FOOTPRINT_FACTOR = 4.0  # ... and in 3D sizes of a bilinear footprint (2 texels)
# Two vertices in one footprint "move differently" when some shape moves them apart by more
# than this share of its largest displacement: the map must then err by about half of it at
# one of them, several times the bake's typical error (ICT-FaceKit: median rel max 1.6%).
MOTION_THRESHOLD = 0.10
MOVE_EPS = 1e-6         # a shape whose largest displacement is below this moves nothing (bake.MOVE_THRESHOLD)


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


def footprint_pairs(mesh: FaceMesh, map_size: int, faces: np.ndarray) -> np.ndarray:
    """(P, 2) render vertices of `faces` (one part), not welded together, whose bilinear
    footprints (the 2×2 texels around each UV) at `map_size` share a texel."""
    from scipy.spatial import cKDTree
    verts = np.unique(mesh.faces[faces])
    if len(verts) < 2:
        return np.zeros((0, 2), np.int64)
    t = mesh.uv[verts] * map_size
    pairs = cKDTree(t).query_pairs(2.0, p=np.inf, output_type="ndarray")
    if not len(pairs):
        return np.zeros((0, 2), np.int64)
    cell = np.floor(t - 0.5).astype(np.int64)
    share = (np.abs(cell[pairs[:, 0]] - cell[pairs[:, 1]]) <= 1).all(axis=1)
    pairs = verts[pairs[share]]
    return pairs[mesh.weld[pairs[:, 0]] != mesh.weld[pairs[:, 1]]]


def motion_difference(pairs: np.ndarray, disp: np.ndarray):
    """For each pair, the largest over shapes of |d_s(a) − d_s(b)| / (largest |d_s|) and
    the shape it occurs in. `disp` (S, N, 3); shapes that move nothing are skipped."""
    worst = np.zeros(len(pairs))
    shape = np.full(len(pairs), -1, np.int64)
    for s in range(len(disp)):          # one shape at a time: S×P×3 at once can be large
        peak = float(norm3(disp[s]).max()) if disp.shape[1] else 0.0
        if peak <= MOVE_EPS:
            continue
        rel = norm3(disp[s][pairs[:, 0]] - disp[s][pairs[:, 1]]) / peak
        better = rel > worst
        worst[better], shape[better] = rel[better], s
    return worst, shape


def conflict_pairs(mesh: FaceMesh, map_size: int, faces: np.ndarray):
    """Pairs of render vertices of `faces` (one part) that share a bilinear footprint at
    `map_size` but lie far apart on the surface. Returns ((P, 2) ids, (P,) geodesic or inf)."""
    from scipy.sparse.csgraph import dijkstra
    pairs = footprint_pairs(mesh, map_size, faces)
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
    vp = mesh.positions[np.unique(mesh.faces[faces])]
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


def _opening_pairs(mesh: FaceMesh, pairs: np.ndarray, region) -> tuple[np.ndarray, list]:
    """Which pairs lie (both vertices) within a tenth of the eye distance of an eye or the
    mouth opening: (P,) label index or -1, and the labels."""
    label = np.full(len(pairs), -1, np.int64)
    names = []
    if region is None or not len(pairs):
        return label, names
    loops = [("eye openings", np.concatenate(region.eyes))] if region.eyes else []
    if region.mouth is not None:
        loops.append(("mouth opening", region.mouth))
    from scipy.spatial import cKDTree
    for k, (name, loop) in enumerate(loops):
        d, _ = cKDTree(mesh.positions[loop]).query(mesh.positions[pairs.ravel()])
        at = (d.reshape(-1, 2) < 0.1 * region.eye_distance).all(axis=1) & (label < 0)
        label[at] = k
        names.append(name)
    return label, names


def check_texel_conflicts(mesh: FaceMesh, map_size: int, region=None, displacements=None) -> list[Finding]:
    """One finding for the whole mesh. `displacements` {shape name: (N, 3)} measures who
    moves differently, worst pairs first; without it the geometric proxy decides, the skin
    part first and within it the pairs at the eye and mouth openings."""
    from ..mesh.face_region import skin_part
    skin = region.skin_part if region is not None else skin_part(mesh)
    order = [skin] + [p for p in range(len(mesh.parts)) if p != skin]
    names, disp = [], None
    proxy_why = "give --blendshapes to measure it on the shapes' motion"
    if displacements:
        names = list(displacements)
        for n in names:
            d = np.asarray(displacements[n])
            if d.shape != (mesh.n_vertices, 3) or not np.isfinite(d).all():
                raise FaceLibError(f"shape {n}: displacements of shape {d.shape} (or NaN/Inf) for a mesh of "
                                   f"{mesh.n_vertices} vertices", "target.topology")
        disp = np.stack([np.asarray(displacements[n], np.float64) for n in names])
        if np.linalg.norm(disp, axis=2).max() <= MOVE_EPS:
            disp, proxy_why = None, f"the {len(names)} shapes given move no vertex"
    found = []                           # (part, pairs, score, shape, label, opening names)
    for p in order:
        faces = np.nonzero(mesh.face_part == p)[0]
        if not len(faces):
            continue
        if disp is not None:
            pairs = footprint_pairs(mesh, map_size, faces)
            score, shape = motion_difference(pairs, disp)
            keep = score > MOTION_THRESHOLD
            pairs, score, shape = pairs[keep], score[keep], shape[keep]
        else:
            pairs, _ = conflict_pairs(mesh, map_size, faces)
            score = np.zeros(len(pairs))
            shape = np.full(len(pairs), -1, np.int64)
        if not len(pairs):
            continue
        label, loops = _opening_pairs(mesh, pairs, region if p == skin else None)
        found.append((p, pairs, score, shape, label, loops))
    if not found:
        return []

    notes = []
    for p, pairs, score, shape, label, loops in found:
        if loops:
            counts = [f"{int((label == k).sum())} at the {n}" for k, n in enumerate(loops)]
            notes.append(f"{mesh.parts[p]}: {len(pairs)} ({', '.join(counts)}, {int((label < 0).sum())} elsewhere)")
        else:
            notes.append(f"{mesh.parts[p]}: {len(pairs)}")
    pairs = np.concatenate([f[1] for f in found])
    score = np.concatenate([f[2] for f in found])
    shape = np.concatenate([f[3] for f in found])
    part = np.concatenate([np.full(len(f[1]), f[0]) for f in found])
    rank = np.concatenate([np.full(len(f[1]), j) for j, f in enumerate(found)])     # skin part first
    label = np.concatenate([f[4] for f in found])
    loops = next((f[5] for f in found if f[5]), [])
    gap = np.abs(mesh.uv[pairs[:, 0]] - mesh.uv[pairs[:, 1]]).max(axis=1) * map_size
    where = [f"the {loops[k]}" if k >= 0 else mesh.parts[part[i]] for i, k in enumerate(label)]
    head = (f"{len(pairs)} pairs of vertices ({len(np.unique(pairs))} vertices) share a bilinear footprint "
            f"(2×2 texels) at {map_size}²")
    if disp is not None:
        # the skin part first (its slits are what the map is for), then the other parts by
        # their worst pair; within a part the worst motion difference first
        part_worst = np.array([f[2].max() for f in found])
        prank = np.where(np.arange(len(found)) == 0, -np.inf, -part_worst)[rank]
        k = np.lexsort((-score, prank))

        def say(i):
            return f"{pairs[i, 0]}/{pairs[i, 1]} at {where[i]}: {100 * score[i]:.0f}% in {names[shape[i]]}"
        first = k[rank[k] == 0][:3]
        worst = f"on {mesh.parts[found[0][0]]} " + "; ".join(say(i) for i in first)
        other = np.flatnonzero(rank != 0)
        if len(other):
            worst += f"; elsewhere {say(other[np.argmax(score[other])])}"
        per = np.bincount(shape, minlength=len(names))
        top = np.argsort(-per, kind="stable")[:5]
        disagree = ", ".join(f"{names[s]} ({per[s]})" for s in top if per[s])
        message = (f"{head} although the blend shapes move them differently (in some shape by more than "
                   f"{100 * MOTION_THRESHOLD:.0f}% of that shape's largest displacement) [{'; '.join(notes)}]. "
                   f"Worst: {worst}. Shapes that disagree most (pairs worst in them): {disagree}. The map cannot "
                   "move them differently, so the bake error concentrates there")
    else:
        k = np.lexsort((gap, label < 0, rank))                     # skin first, its openings first
        message = (f"{head} although they lie far apart on the surface [{'; '.join(notes)}; median UV gap "
                   f"{np.median(gap):.2f} texels]: eyelids or lips across a slit, nostrils, charts squeezed to a "
                   "few texels or packed too close. Far apart on the surface is only a proxy for moving "
                   f"differently ({proxy_why}). The map cannot move "
                   "them differently, so the bake error concentrates there")
    pairs = pairs[k]
    parts_listed = list(dict.fromkeys(mesh.parts[q] for q in part[k]))
    return [Finding("uv.texel_conflict", "warning", message,
                    f"bake with a larger --map-size than {map_size}, open the slits or space the charts in the "
                    "UVs, or let the baker's TEXCOORD_1 atlas separate them",
                    count=len(pairs), vertices=pairs.ravel(), uv=mesh.uv[pairs].mean(axis=1),
                    part=",".join(parts_listed))]
