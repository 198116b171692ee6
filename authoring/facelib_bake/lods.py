"""Levels of detail: half-edge collapse (lod_collapse.py) that keeps every level on the same maps.

Every level samples the one set of deformation maps baked on level 0, so what must survive
decimation is the deformation UV. A half-edge collapse only ever removes vertices: every
vertex of every level is one of level 0's, with both its UV sets and its tangent frame, so the
maps read there give exactly level 0's displacement and a level's bake error at each of its
vertices is level 0's. (Optimal placement, pymeshlab's texture-aware quadric used until
session 4, left vertices between level-0 vertices: the map only interpolated there, frames
blended from corners that disagree, UV seams dragged; snapping them back onto level-0
vertices failed where the collapse had merged two chart junctions: ICT level 1 median rel
max 13.7%, 14 maps over their bound.) The collapse keeps UV seams, chart borders, part
borders and open borders (eye and mouth holes, lip and lid slits) as curves it may only
shorten along, never folds a UV triangle, and keeps every triangle in its part. Each level
is made from the one before.

Parts are kept apart. Parts that continue each other across a shared border *edge* (ICT's
face and back of head) are decimated as one welded piece, so their border collapses the same
on both sides and no crack opens; parts that only touch at points (lash roots, eye occlusion
strips) are decimated apart with the touching vertices locked. In an atlas (DeformUV) the
static faces all sit on one empty texel; they are decimated with their artist UVs instead, so
the moving/static border is an ordinary seam.

Per level, `Lod.truth` gives a source's true displacement at the level's vertices (level 0's
field at the nearest level-0 surface point on the vertex's own chart and side of every slit,
one point for all copies of a seam vertex: with the collapse, the vertex itself) and
`carried_frames` level 0's tangent frames there: the maps hold displacements in those frames.
`level_error` measures one map on one level as the runtime reads it.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from .errors import FaceLibError
from .lod_collapse import collapse
from .mesh.load import FaceMesh

RATIO = 0.25          # each level ~ a quarter of the previous one's triangles (the paper's dataset)
MIN_PART_FACES = 8    # parts smaller than this are copied unchanged into every level
POSES = 6             # sources whose deformed surface a level follows beside the neutral (make_lods(motion=))
SHORT = 1.5           # a group left with more than this times the triangles asked is said in Lod.notes
RINGS = 3             # a level's truth is looked for this many triangle rings around the point its UV names


@dataclass
class Lod:
    """One level: its mesh (TEXCOORD_0 in `mesh.uv`), its deformation UVs, and where each of
    its vertices sits on level 0 (a level-0 face and barycentric weights).

    Unpacks as `(mesh, deform_uv)`; when make_lods was given a DeformUV (uv/deform_atlas.py)
    the second item is a DeformUV over this level's vertices (vmap = identity)."""
    mesh: FaceMesh
    deform_uv: np.ndarray          # (N, 2), v up
    source_face: np.ndarray        # (N,) level-0 face index
    source_bary: np.ndarray        # (N, 3) barycentric weights in that face
    notes: list = field(default_factory=list)   # what this level could not do, for the report
    duv: object = None             # DeformUV of this level, when the input was one
    faces0: np.ndarray | None = None   # level 0's triangles (over level-0 vertices)
    vmap0: np.ndarray | None = None    # level-0 vertex -> input mesh render vertex
    positions0: np.ndarray | None = None
    _near: tuple | None = None

    def _nearest(self):
        """The level-0 surface point each vertex stands for: the nearest in 3D among the
        level-0 triangles within RINGS rings of the one its deformation UV names. Rings run
        over render vertices, so they stay on that chart and on that side of every slit (the
        lips and lids meet only at their corners): the nearest point over the whole mesh is,
        near a slit, often the other lip, whose motion is not this vertex's. The render
        copies of one position of one part (a UV seam) stand for one point: the one found
        from the copy whose UV names the point nearest to it (a collapse can drag the other
        copies' UVs along the seam; that shows as their error, not as another truth)."""
        F0 = np.asarray(self.faces0, dtype=np.int64)
        V0 = self.positions0
        P = self.mesh.positions
        inc = _incidence(F0, len(V0))
        at_uv = (V0[F0[self.source_face]] * self.source_bary[:, :, None]).sum(1)
        part = self.mesh.vertex_part() if hasattr(self.mesh, "vertex_part") else np.zeros(len(P), dtype=np.int64)
        # an atlas's static copy of a vertex on the moving/static border is not moved by the
        # maps: it stands for its static side
        moves = np.asarray(self.duv.deform, bool) if self.duv is not None else np.ones(len(P), bool)
        _, gid = np.unique(np.c_[P, part, moves], axis=0, return_inverse=True)
        gid = gid.reshape(-1)
        order = np.lexsort((np.linalg.norm(at_uv - P, axis=1), gid))
        anchor = order[np.r_[True, gid[order][1:] != gid[order][:-1]]]
        f, b = _ring_nearest(F0, V0, inc, self.source_face[anchor], P[anchor], RINGS)
        slot = np.zeros(int(gid.max()) + 1, dtype=np.int64)
        slot[gid[anchor]] = np.arange(len(anchor))
        return f[slot[gid]], b[slot[gid]]

    def __iter__(self):
        return iter((self.mesh, self.duv if self.duv is not None else self.deform_uv))

    def on_level0(self) -> np.ndarray:
        """(N,) bool: the vertex sits on a level-0 vertex, whose UVs it has (all of them: half-edge collapse)."""
        corner = np.asarray(self.faces0)[self.source_face, np.argmax(self.source_bary, axis=1)]
        return (self.source_bary.max(1) > 1 - 1e-12) & (self.positions0[corner] == self.mesh.positions).all(1)

    def carry(self, values0: np.ndarray, faces0: np.ndarray | None = None) -> np.ndarray:
        """Per-vertex values of level 0 (N0, C) -> this level's vertices, interpolated."""
        v = np.asarray(values0, dtype=np.float64)
        faces0 = self.faces0 if faces0 is None else faces0
        corner = v[np.asarray(faces0)[self.source_face]]            # (N, 3, C) or (N, 3)
        if corner.ndim == 2:
            return (corner * self.source_bary).sum(1)
        return (corner * self.source_bary[:, :, None]).sum(1)

    def pick(self, labels: np.ndarray) -> np.ndarray:
        """Per-vertex labels on the input mesh's render vertices (a material index) -> this
        level's: the label of the level-0 corner its source point sits nearest to (labels are
        not interpolated)."""
        v = np.asarray(labels)
        v = v if self.vmap0 is None else v[self.vmap0]
        return v[np.asarray(self.faces0)[self.source_face, np.argmax(self.source_bary, axis=1)]]

    def truth(self, disp: np.ndarray) -> np.ndarray:
        """A source's displacement on the input mesh's render vertices (N_mesh, 3) -> its true
        displacement at this level's vertices: interpolated at the level-0 surface point it
        stands for (`_nearest`: nearest in 3D on its own chart and side of the slits, not
        the point the UV names, so a vertex whose UV drifted shows up as bake error). What
        the level's bake error is measured against."""
        d = np.asarray(disp, dtype=np.float64)
        d = d if self.vmap0 is None else d[self.vmap0]
        if self._near is None:
            self._near = self._nearest()
        f, b = self._near
        return (d[self.faces0[f]] * b[:, :, None]).sum(1)


def make_lods(mesh: FaceMesh, deform_uv, n: int, ratio: float = RATIO, motion=None) -> list[Lod]:
    """Level 0 (the input itself) and n-1 decimated levels, each ~`ratio` of the previous.

    deform_uv: (N, 2) per render vertex, or a DeformUV (its own vertex list `vmap` into the
    mesh's render vertices, its faces in the mesh's face order); every level then comes with
    a DeformUV over its own vertices and level 0 is the mesh re-indexed by `vmap`.
    motion: (S, N, 3) the sources' displacements on the mesh's render vertices; the levels
    then follow the face deformed by those that span most of it too (`principal_poses`)."""
    n = int(n)
    if n < 1:
        raise FaceLibError(f"--lods must be at least 1 (got {n})", "usage")
    src = None
    if hasattr(deform_uv, "vmap"):
        src = deform_uv
        vm = np.asarray(src.vmap, dtype=np.int64)
        mesh = replace(mesh, positions=mesh.positions[vm], faces=np.asarray(src.faces, dtype=np.int64),
                       uv=None if mesh.uv is None else mesh.uv[vm], weld=mesh.weld[vm])
        deform_uv = np.asarray(src.uv, dtype=np.float64)
        if motion is not None:
            motion = np.asarray(motion)[:, vm]
    deform_uv = np.asarray(deform_uv, dtype=np.float64)
    if deform_uv.shape != (mesh.n_vertices, 2) or not np.isfinite(deform_uv).all():
        raise FaceLibError("LODs need finite deformation UVs, one per render vertex", "lod.no_uv")
    dec_uv = deform_uv
    if src is not None and mesh.uv is not None and not np.all(src.deform):
        # An atlas puts every static vertex on one empty texel: decimate those faces with their
        # artist UVs instead (moved clear of the atlas), so the static/moving border is an
        # ordinary UV seam and not a chart of zero area that the collapse folds into.
        static = ~np.asarray(src.deform, bool)
        dec_uv = deform_uv.copy()
        dec_uv[static] = mesh.uv[static] + [np.ceil(np.abs(mesh.uv).max()) + np.ceil(np.abs(deform_uv).max()) + 2.0, 0.0]
    poses = None if motion is None or not len(motion) else principal_poses(motion)
    lods = _make_levels(mesh, dec_uv, n, ratio, poses)
    for lod in lods:
        lod.faces0 = mesh.faces
        lod.positions0 = mesh.positions
        if dec_uv is not deform_uv:
            lod.deform_uv = lod.carry(deform_uv)
        if src is not None:
            lod.vmap0 = vm
            deform = np.asarray(src.deform, dtype=np.float64)
            lod.duv = replace(src, vmap=np.arange(lod.mesh.n_vertices), faces=lod.mesh.faces, uv=lod.deform_uv,
                              deform=lod.carry(deform) > 0.5)
    return lods


def principal_poses(motion, k: int = POSES) -> np.ndarray:
    """(≤k, N, 3): the sources (S, N, 3) that span most of the motion, each scaled to the
    largest source's peak (every map's error is relative to its own peak, so a blink counts
    as much as the jaw): the largest first, then each time the one least explained by those
    chosen (pivoted Gram-Schmidt), until k or nothing is left unexplained."""
    D = np.asarray(motion, dtype=np.float64)
    peak = np.linalg.norm(D, axis=2).max(1) if len(D) else np.zeros(0)
    live = peak > 0
    D = D[live] * (peak.max() / peak[live])[:, None, None] if live.any() else D[:0]
    R = D.reshape(len(D), -1).copy()
    energy0 = float((R ** 2).sum(1).max()) if len(R) else 0.0
    chosen = []
    for _ in range(min(k, len(R))):
        res = (R ** 2).sum(1)
        best = int(np.argmax(res))
        if res[best] <= 1e-12 * energy0:
            break
        chosen.append(best)
        q = R[best] / np.sqrt(res[best])
        R -= np.outer(R @ q, q)
    return D[chosen]


def _make_levels(mesh: FaceMesh, deform_uv: np.ndarray, n: int, ratio: float, poses=None) -> list[Lod]:
    lods = [Lod(mesh, deform_uv, *_identity_source(mesh))]
    for level in range(1, n):
        prev = lods[-1]
        r0 = mesh.faces[prev.source_face, np.argmax(prev.source_bary, axis=1)]     # prev's vertices on level 0
        groups, vkey, locked = _groups(prev.mesh)
        pieces, notes = [], []
        for parts in groups:
            fids = np.nonzero(np.isin(prev.mesh.face_part, parts))[0]
            F = prev.mesh.faces[fids]
            target = int(round(np.isin(mesh.face_part, parts).sum() * ratio ** level))
            if len(fids) >= MIN_PART_FACES and 4 <= target < len(fids):
                used, inv = np.unique(F.ravel(), return_inverse=True)
                Fl, kept = collapse(prev.mesh.positions[used], inv.reshape(-1, 3), prev.deform_uv[used], vkey[used],
                                    locked[used], target, prev.mesh.face_part[fids],
                                    None if poses is None else poses[:, r0[used]])
                fids, F = fids[kept], used[Fl]
                if len(fids) > SHORT * target:
                    names = ", ".join(mesh.parts[p] for p in parts)
                    notes.append(f"level {level}: {names} stopped at {len(fids)} triangles (asked {target}): its "
                                 "UV seams, borders and locked vertices allow no further collapse")
            pieces.append(_piece(prev, fids, F))
        lods.append(_assemble(mesh, pieces))
        lods[-1].notes = notes
    return lods


def _piece(prev: Lod, fids, F):
    """The triangles `fids` of level `prev`, with corners F (over prev's vertices, a subset
    of its own after a collapse): its vertices keep their level-0 source point."""
    used, inv = np.unique(F.ravel(), return_inverse=True)
    return dict(positions=prev.mesh.positions[used], vid=np.unique(prev.mesh.weld[used], return_inverse=True)[1],
                faces=inv.reshape(-1, 3), duv=prev.deform_uv[used], face_part=prev.mesh.face_part[fids],
                source_face=prev.source_face[used], source_bary=prev.source_bary[used])


def _identity_source(mesh: FaceMesh):
    """Level 0's own lookup: each vertex at a corner of a face that uses it."""
    face = np.zeros(mesh.n_vertices, dtype=np.int64)
    bary = np.zeros((mesh.n_vertices, 3))
    for k in (2, 1, 0):
        face[mesh.faces[:, k]] = np.arange(len(mesh.faces))
    for k in range(3):
        hit = mesh.faces[face, k] == np.arange(mesh.n_vertices)
        bary[hit & (bary.sum(1) == 0), k] = 1.0
    return face, bary


def _groups(mesh: FaceMesh):
    """Which parts are decimated together, how vertices are welded, which are locked.

    Parts that continue each other across a shared border *edge* (ICT's face and back of
    head) form one group, welded along that border, so the border collapses consistently on
    both sides. Parts that only touch at points (lash roots, eye occlusion strips) are
    decimated apart, and the touching vertices are locked so they stay attached.
    Returns (list of part-index lists, (N,) vertex key within a group, (N,) locked)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    nv = mesh.n_vertices
    scale = float(np.ptp(mesh.positions, axis=0).max()) or 1.0
    pairs = cKDTree(mesh.positions).query_pairs(1e-7 * scale, output_type="ndarray")
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv)) if len(pairs) else \
        coo_matrix((nv, nv))
    _, gid = connected_components(adj, directed=False)          # one id per 3D position
    vp = mesh.vertex_part()
    # boundary edges of each part, in position ids
    edge_parts: dict[tuple, set] = {}
    for pi in range(len(mesh.parts)):
        F = gid[mesh.faces[mesh.face_part == pi]]
        e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        u, c = np.unique(e, axis=0, return_counts=True)
        for a, b in u[c == 1]:
            edge_parts.setdefault((int(a), int(b)), set()).add(pi)
    P = len(mesh.parts)
    link = np.zeros((P, P))
    on_shared = np.zeros(int(gid.max()) + 1, bool)
    for (a, b), ps in edge_parts.items():
        if len(ps) > 1:
            ps = sorted(ps)
            for x in ps[1:]:
                link[ps[0], x] = 1
            on_shared[[a, b]] = True
    _, part_group = connected_components(link, directed=False)
    groups = [[p for p in range(P) if part_group[p] == g and (mesh.face_part == p).any()]
              for g in range(int(part_group.max()) + 1)]
    groups = [g for g in groups if g]
    # weld across parts only along shared border edges; elsewhere the part's own weld
    vkey = np.where(on_shared[gid], gid, int(gid.max()) + 1 + mesh.weld)
    # positions used by more than one group: locked
    vgroup = np.where(vp >= 0, part_group[np.maximum(vp, 0)], -1)
    first = np.full(int(gid.max()) + 1, -1)
    first[gid[vp >= 0]] = vgroup[vp >= 0]
    multi = np.zeros(int(gid.max()) + 1, bool)
    multi[gid[(vp >= 0) & (vgroup != first[gid])]] = True
    return groups, vkey, multi[gid]


def _incidence(F0, nv):
    """Face x vertex incidence (sparse, bool) of triangles F0 over nv vertices."""
    import scipy.sparse as sp

    return sp.csr_matrix((np.ones(F0.size, bool), (np.repeat(np.arange(len(F0)), 3), F0.ravel())), shape=(len(F0), nv))


def _ring_nearest(F0, V0, inc, face, points, rings):
    """(face, bary) of the nearest point to each point among the level-0 triangles within
    `rings` rings of its `face` (inc: face x vertex incidence)."""
    import scipy.sparse as sp

    n = len(points)
    near = sp.csr_matrix((np.ones(n, bool), (np.arange(n), face)), shape=(n, len(F0)))
    for _ in range(rings):
        near = (near @ inc) @ inc.T
    rows, cand = near.nonzero()
    return _closest_among(V0, F0, points, rows, cand)


def _assemble(mesh: FaceMesh, pieces) -> Lod:
    positions, faces, duv, face_part, weld, src_f, src_b = [], [], [], [], [], [], []
    v_off = w_off = 0
    for pc in pieces:
        src_f.append(pc["source_face"])
        src_b.append(pc["source_bary"])
        positions.append(pc["positions"])
        faces.append(pc["faces"] + v_off)
        duv.append(pc["duv"])
        face_part.append(pc["face_part"])
        weld.append(pc["vid"] + w_off)
        v_off += len(pc["positions"])
        w_off += int(pc["vid"].max()) + 1 if len(pc["vid"]) else 0
    lod = Lod(None, np.concatenate(duv), np.concatenate(src_f), np.concatenate(src_b))
    uv = None if mesh.uv is None else lod.carry(mesh.uv, mesh.faces)
    lod.mesh = replace(mesh, positions=np.concatenate(positions), faces=np.concatenate(faces), uv=uv,
                       face_part=np.concatenate(face_part).astype(np.int32), weld=np.concatenate(weld))
    return lod


def locate(q_uv, q_xyz, uv0, xyz0, faces0, k: int = 8):
    """Where points (deformation UV + position) sit on level-0 triangles `faces0`.

    The deformation UV decides (it is one-to-one where the maps deform); the 3D distance
    breaks ties where UVs overlap or collapse (static parts). Candidates: the k nearest
    triangles by UV centroid and by 3D centroid. Returns (index into faces0, bary (M, 3))."""
    faces0 = np.asarray(faces0, dtype=np.int64)
    T2 = uv0[faces0]
    T3 = xyz0[faces0]
    k = min(k, len(faces0))
    _, c_uv = cKDTree(T2.mean(1)).query(q_uv, k=k)
    _, c_3d = cKDTree(T3.mean(1)).query(q_xyz, k=k)
    cand = np.concatenate([np.asarray(c_uv).reshape(len(q_uv), -1), np.asarray(c_3d).reshape(len(q_uv), -1)], 1)
    M, C = cand.shape
    bary = _closest_bary_2d(np.repeat(q_uv, C, axis=0), T2[cand.ravel()]).reshape(M, C, 3)
    p_uv = (bary[..., None] * T2[cand]).sum(2)
    p_3d = (bary[..., None] * T3[cand]).sum(2)
    e_uv = np.linalg.norm(p_uv - q_uv[:, None], axis=2)
    e_3d = np.linalg.norm(p_3d - q_xyz[:, None], axis=2)
    scale3 = float(np.ptp(xyz0, axis=0).max()) or 1.0
    cost = e_3d / scale3 + 1e4 * e_uv
    best = np.argmin(cost, axis=1)
    rows = np.arange(M)
    return cand[rows, best], bary[rows, best]


def _closest_among(V, F, points, rows, cand):
    """For each point, the nearest point of the triangles F[cand[rows == i]] given for it
    as (rows, cand) pairs: (face, bary) per point."""
    import trimesh

    tri = V[F[cand]]
    c = trimesh.triangles.closest_point(tri, points[rows])
    dist = np.linalg.norm(c - points[rows], axis=1)
    order = np.lexsort((dist, rows))
    first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
    face = np.zeros(len(points), dtype=np.int64)
    bary = np.zeros((len(points), 3))
    face[rows[first]] = cand[first]
    bary[rows[first]] = np.clip(trimesh.triangles.points_to_barycentric(tri[first], c[first]), 0.0, 1.0)
    return face, bary


def _closest_bary_2d(p, tri):
    """Barycentric weights of the point of each 2D triangle closest to p (inside: exact)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00 = (v0 * v0).sum(1)
    d01 = (v0 * v1).sum(1)
    d11 = (v1 * v1).sum(1)
    d20 = (v2 * v0).sum(1)
    d21 = (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    ok = np.abs(den) > 1e-30
    den = np.where(ok, den, 1.0)
    l1 = (d11 * d20 - d01 * d21) / den
    l2 = (d00 * d21 - d01 * d20) / den
    out = np.stack([1 - l1 - l2, l1, l2], axis=1)
    outside = ~ok | (out < -1e-12).any(1)
    if outside.any():
        # nearest point on the three edges
        best_d = np.full(outside.sum(), np.inf)
        best = np.zeros((outside.sum(), 3))
        P = p[outside]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            A, B = tri[outside, i], tri[outside, j]
            AB = B - A
            L = (AB * AB).sum(1)
            t = np.clip(((P - A) * AB).sum(1) / np.where(L > 0, L, 1.0), 0.0, 1.0)
            d = np.linalg.norm(A + t[:, None] * AB - P, axis=1)
            better = d < best_d
            w = np.zeros((len(P), 3))
            w[:, i] = 1 - t
            w[:, j] = t
            best[better] = w[better]
            best_d[better] = d[better]
        out[outside] = best
    return out


def carried_frames(lod: Lod, frames0):
    """Level-0 tangent frames interpolated to this level's vertices and made orthonormal
    again, (T, B, N, w). The maps hold displacements in level 0's frames; a coarse level's
    own geometric frames turn away from them where the surface was simplified (on ICT's skin
    a third of the bake error of level 1 comes from that), so a level's glb should carry
    these frames, which also shade like level 0's smooth normals."""
    T0, B0, N0 = (np.asarray(a, dtype=np.float64) for a in frames0[:3])
    N = lod.carry(N0)
    T = lod.carry(T0)
    Bc = lod.carry(B0)
    # where the corners' frames disagree (a crease, a fold of the gums) their blend means
    # nothing: take the frame of the corner the vertex is closest to
    split = np.linalg.norm(N, axis=1) < 0.9
    if split.any():
        corner = np.asarray(lod.faces0)[lod.source_face[split], np.argmax(lod.source_bary[split], axis=1)]
        N[split], T[split], Bc[split] = N0[corner], T0[corner], B0[corner]
    N /= np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-12)
    T -= (T * N).sum(1, keepdims=True) * N
    bad = np.linalg.norm(T, axis=1) < 1e-9
    if bad.any():
        from .frames import _fallback_tangent
        T[bad] = _fallback_tangent(N[bad])
    T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-12)
    w = np.where((np.cross(N, T) * Bc).sum(1) < 0.0, -1.0, 1.0)
    B = w[:, None] * np.cross(N, T)
    return T, B, N, w


def level_error(lod: Lod, lod0: FaceMesh, disp0: np.ndarray, map_rgba: np.ndarray, frames,
                moving_eps: float = 1e-6) -> dict:
    """Bake error of one map on one level: bilinear sample of A·RGB at the level's deformation
    UVs, back to model space through `frames` (the ones the level's glb stores: the runtime
    uses exactly those), against the level's true displacement (`Lod.truth`). Over the
    vertices that move; relative to the source's largest displacement."""
    from .frames import from_tangent
    from .raster import sample_bilinear

    truth = lod.truth(disp0)
    rgba = np.asarray(map_rgba, dtype=np.float64)
    pre = rgba[..., :3] * rgba[..., 3:4]
    got = from_tangent(sample_bilinear(pre, lod.deform_uv), frames)
    mag = np.linalg.norm(truth, axis=1)
    peak = float(np.linalg.norm(disp0, axis=1).max()) if len(disp0) else 0.0
    moving = mag > moving_eps
    if not moving.any() or peak == 0.0:
        return {"rms": 0.0, "max": 0.0, "rel_rms": 0.0, "rel_max": 0.0, "vertices": 0}
    err = np.linalg.norm(got - truth, axis=1)[moving]
    rms = float(np.sqrt((err ** 2).mean()))
    mx = float(err.max())
    return {"rms": rms, "max": mx, "rel_rms": rms / peak, "rel_max": mx / peak, "vertices": int(moving.sum())}
