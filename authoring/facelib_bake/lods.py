"""Levels of detail: quadric edge collapse (pymeshlab) that keeps every level on the same maps.

Every level samples the one set of deformation maps baked on level 0, so what must survive
decimation is the deformation UV. Parts are decimated with the deformation UV as the wedge
texture coordinate (pymeshlab's texture-aware quadric keeps UV seams and charts and never
moves an open-border vertex, so eye and mouth holes and chart borders stay exact); then every
new vertex is looked up on level 0 (its part's triangles, by deformation UV, 3D distance
breaking ties where UVs overlap) and BOTH UV sets are interpolated there: the deformation UV
(the collapse's own can leave a chart) and the artist's TEXCOORD_0. Each level is made from
the one before.

Parts are kept apart: each triangle keeps its part (a material per part goes through the
decimator and comes back as face colour). Parts that continue each other across a shared
border *edge* (ICT's face and back of head) are decimated as one welded piece, so their border
collapses the same on both sides and no crack opens; parts that only touch at points (lash
roots, eye occlusion strips) are decimated apart with the touching vertices locked (a
selection: vertices of unselected faces cannot collapse). In an atlas (DeformUV) the static
faces all sit on one empty texel; they are decimated with their artist UVs instead, so the
moving/static border is an ordinary seam.

Then each coarse vertex is moved onto a nearby level-0 vertex of its own chart and takes its
UVs (`_snap_to_level0`): read there, the maps give exactly level 0's displacement in level 0's
frame. Left between level-0 vertices (optimal placement), a vertex reads the map where it is
only interpolated, through frames blended from corners that disagree on curved parts, at a
UV point that may not be its nearest surface point: on ICT at 512² those three made level 1's
median rel max 24% (level 0: 4.8%); snapped, 8.6%. A snap that folds a triangle is undone
(about 8% of level 1's vertices, 15% of level 2's, mostly where the collapse merged two chart
junctions); those vertices take their UVs from their truth point.

A collapse can fold a UV triangle over. Folds are unfolded by flipping the edge to a
neighbour where that is right-way round in UV and in 3D; what remains is retried with ~15%
more triangles, and a piece that still folds is kept at the previous level (said in
`Lod.notes`): no level has a UV problem that level 0 does not.

Per level, `Lod.truth` gives a source's true displacement at the level's vertices (level 0's
field at the nearest level-0 surface point on the vertex's own chart and side of every slit,
one point for all copies of a seam vertex) and `carried_frames` level 0's tangent frames
interpolated there: the maps hold displacements in those frames, and a coarse level's own
geometric frames would turn the displacement (on ICT's skin that doubles the level's error).
`level_error` measures one map on one level as the runtime reads it.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import cKDTree

from .errors import FaceLibError
from .mesh.load import FaceMesh

RATIO = 0.25          # each level ~ a quarter of the previous one's triangles (the paper's dataset)
RETRIES = 3           # decimation attempts with ~15% more triangles while UV triangles fold
BORDER_FACES = 3      # at least this many triangles per locked open-border vertex (else slivers)
MIN_PART_FACES = 8    # parts smaller than this are copied unchanged into every level
SNAP_ROUNDS = 3       # snap attempts per vertex (the next-nearest level-0 vertex after one folded a triangle)
SNAP_RINGS = 3        # a coarse vertex moves onto a level-0 vertex this many triangle rings around its UV's face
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
        """(N,) bool: the vertex sits on a level-0 vertex, whose UVs it has (_snap_to_level0)."""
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


def make_lods(mesh: FaceMesh, deform_uv, n: int, ratio: float = RATIO) -> list[Lod]:
    """Level 0 (the input itself) and n-1 decimated levels, each ~`ratio` of the previous.

    deform_uv: (N, 2) per render vertex, or a DeformUV (its own vertex list `vmap` into the
    mesh's render vertices, its faces in the mesh's face order); every level then comes with
    a DeformUV over its own vertices and level 0 is the mesh re-indexed by `vmap`."""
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
    lods = _make_levels(mesh, dec_uv, n, ratio)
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


class _Level0:
    """What the snap asks of level 0, built once per bake (not per piece, level and retry):
    faces, an id per exact position (a seam's copies and the face/back-of-head border share
    one), vertex-face incidence, chart per vertex, one face using each vertex."""

    def __init__(self, mesh0: FaceMesh):
        self.faces = np.asarray(mesh0.faces, dtype=np.int64)
        nv0 = mesh0.n_vertices
        self.pid = np.unique(mesh0.positions, axis=0, return_inverse=True)[1].reshape(-1)
        self.inc = _incidence(self.faces, nv0)
        self.chart = _charts(self.faces, nv0)
        self.vface = np.zeros(nv0, dtype=np.int64)
        self.vface[self.faces.ravel()] = np.repeat(np.arange(len(self.faces)), 3)


def _make_levels(mesh: FaceMesh, deform_uv: np.ndarray, n: int, ratio: float) -> list[Lod]:
    lods = [Lod(mesh, deform_uv, *_identity_source(mesh))]
    l0 = _Level0(mesh)
    for level in range(1, n):
        prev = lods[-1]
        groups, vkey, locked = _groups(prev.mesh)
        pieces, notes = [], []
        for parts in groups:
            fids = np.nonzero(np.isin(prev.mesh.face_part, parts))[0]
            target = int(round(np.isin(mesh.face_part, parts).sum() * ratio ** level))
            if len(fids) < MIN_PART_FACES or target < 4 or target >= len(fids):
                pieces.append(_locate_piece(mesh, deform_uv, _copy_group(prev.mesh, prev.deform_uv, fids), l0))
                continue
            # the collapse can fold a UV triangle over; ask for a little less until none is new
            for attempt in range(RETRIES + 1):
                pc = _locate_piece(mesh, deform_uv, _decimate_group(
                    prev.mesh, prev.deform_uv, fids, parts, vkey, locked, target), l0)
                if pc["new_flips"] == 0:
                    break
                target = int(target * 1.15) + 1
            if pc["new_flips"]:
                names = ", ".join(mesh.parts[p] for p in parts)
                notes.append(f"level {level}: {names} kept at level {level - 1}'s {len(fids)} triangles "
                             f"(decimating it folded {pc['new_flips']} UV triangles)")
                pc = _locate_piece(mesh, deform_uv, _copy_group(prev.mesh, prev.deform_uv, fids), l0)
            pieces.append(pc)
        lods.append(_assemble(mesh, pieces))
        lods[-1].notes = notes
    return lods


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


def _copy_group(mesh, deform_uv, fids):
    used, inv = np.unique(mesh.faces[fids].ravel(), return_inverse=True)
    return dict(positions=mesh.positions[used], vid=np.unique(mesh.weld[used], return_inverse=True)[1],
                faces=inv.reshape(-1, 3), duv=deform_uv[used], face_part=mesh.face_part[fids],
                vpart=mesh.vertex_part()[used])


def _decimate_group(mesh, deform_uv, fids, parts, vkey, locked, target_total):
    import pymeshlab

    F = mesh.faces[fids]
    welded, inv = np.unique(vkey[F.ravel()], return_inverse=True)
    Fw = inv.reshape(-1, 3)
    V = np.zeros((len(welded), 3))
    V[inv] = mesh.positions[F.ravel()]
    lock = np.zeros(len(welded), bool)
    lock[inv[locked[F.ravel()]]] = True
    wedge = deform_uv[F.ravel()]
    local_part = np.searchsorted(parts, mesh.face_part[fids])
    n_locked_faces = int(lock[Fw].any(1).sum())
    # the texture-aware collapse never moves an open-border vertex: below ~3 triangles per
    # border vertex it could only reach the count with slivers, so stop there
    e = np.sort(np.concatenate([Fw[:, [0, 1]], Fw[:, [1, 2]], Fw[:, [2, 0]]]), axis=1)
    eu, ec = np.unique(e, axis=0, return_counts=True)
    n_border = len(np.unique(eu[ec == 1]))
    target = max(4, int(target_total), BORDER_FACES * n_border) - n_locked_faces
    with tempfile.TemporaryDirectory(prefix="facelib-lod-") as td:
        # pymeshlab's texture-aware collapse wants wedge UVs bound to a texture, which only its
        # importers set up: hand the group over as an OBJ, one material per part (its Kd
        # colour names the part and comes back as face colour); vertex colour marks locks.
        path = os.path.join(td, "group.obj")
        _write_obj(path, V, Fw, wedge, lock, local_part, len(parts))
        ms = pymeshlab.MeshSet()
        ms.load_new_mesh(path)
        if ms.current_mesh().vertex_number() != len(V):
            raise FaceLibError("LOD: pymeshlab changed the vertex list on import", "lod.decimate")
        ms.compute_selection_by_condition_per_vertex(condselect="r < 128")
        ms.compute_selection_transfer_vertex_to_face(inclusive=True)
        try:
            ms.meshing_decimation_quadric_edge_collapse_with_texture(
                targetfacenum=target, preserveboundary=True,
                preservenormal=True, planarquadric=False, optimalplacement=True,
                selected=True)
        except pymeshlab.PyMeshLabException as e:
            names = ", ".join(mesh.parts[p] for p in parts)
            raise FaceLibError(f"LOD: decimating {names} failed: {e}", "lod.decimate") from e
        out = ms.current_mesh()
        out.compact()
        Vo = out.vertex_matrix().astype(np.float64)
        Fo = out.face_matrix().astype(np.int64)
        Wo = out.wedge_tex_coord_matrix().astype(np.float64).reshape(-1, 3, 2)
        fc = np.floor(out.face_color_matrix()[:, :2] * 255.0 / 16.0).astype(int)
        fpart = np.asarray(parts)[np.clip(fc[:, 0] + 16 * fc[:, 1], 0, len(parts) - 1)]
    keep = (Fo[:, 0] != Fo[:, 1]) & (Fo[:, 1] != Fo[:, 2]) & (Fo[:, 0] != Fo[:, 2])
    Fo, Wo, fpart = Fo[keep], Wo[keep], fpart[keep]
    # render vertices: one per (vertex, part, deformation UV), as load_mesh makes them
    cpart = np.repeat(fpart, 3)
    key = np.column_stack([Fo.ravel(), cpart, np.round(Wo.reshape(-1, 2) * 2 ** 24)])
    uniq, first, rinv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    rinv = rinv.reshape(-1)
    vid = uniq[:, 0].astype(np.int64)
    weld = np.unique(uniq[:, :2], axis=0, return_inverse=True)[1].reshape(-1)
    return dict(positions=Vo[vid], vid=weld, faces=rinv.reshape(-1, 3), duv=Wo.reshape(-1, 2)[first],
                face_part=fpart.astype(np.int32), vpart=uniq[:, 1].astype(np.int32))


def _write_obj(path, V, F, wedge_uv, lock, local_part, n_parts):
    d = os.path.dirname(path)
    from PIL import Image
    Image.new("RGB", (4, 4)).save(os.path.join(d, "deform.png"))
    with open(os.path.join(d, "group.mtl"), "w") as fh:
        for k in range(n_parts):
            r, g = (k % 16) * 16 + 8, (k // 16) * 16 + 8        # 16 levels per channel: survives 8-bit rounding
            fh.write(f"newmtl p{k}\nKd {r / 255.0:.6f} {g / 255.0:.6f} 0\nmap_Kd deform.png\n")
    c = lock.astype(np.float64)
    with open(path, "w") as fh:
        fh.write("mtllib group.mtl\n")
        np.savetxt(fh, np.column_stack([V, c, c, c]), fmt="v %.17g %.17g %.17g %g %g %g")
        np.savetxt(fh, wedge_uv, fmt="vt %.17g %.17g")
        t = np.arange(len(wedge_uv)).reshape(-1, 3) + 1
        for k in range(n_parts):
            sel = local_part == k
            fh.write(f"usemtl p{k}\n")
            np.savetxt(fh, np.stack([F[sel] + 1, t[sel]], axis=2).reshape(-1, 6), fmt="f %d/%d %d/%d %d/%d")


def _locate_piece(mesh0: FaceMesh, duv0: np.ndarray, pc: dict, l0: "_Level0") -> dict:
    """Find each vertex of a decimated piece on level 0 (within its part), take both UV sets
    from there (the collapse's own wedge UVs can leave a chart at its border: optimal
    placement trades UV for position error), and count UV triangles folded the other way
    than the level-0 surface under them."""
    n = len(pc["positions"])
    f = np.zeros(n, dtype=np.int64)
    b = np.zeros((n, 3))
    for pi in np.unique(pc["vpart"]):
        sel = pc["vpart"] == pi
        fids0 = np.nonzero(mesh0.face_part == pi)[0]
        fi, bi = locate(pc["duv"][sel], pc["positions"][sel], duv0, mesh0.positions, mesh0.faces[fids0])
        f[sel] = fids0[fi]
        b[sel] = bi
    pc = dict(pc, source_face=f, source_bary=b)
    corner = duv0[mesh0.faces[f]]
    pc["duv"] = (corner * b[:, :, None]).sum(1)
    pc = _snap_to_level0(mesh0, duv0, pc, l0)
    s_new = _uv_area(pc["duv"], pc["faces"])
    # orientation of level 0 under each face: the level-0 face under its centroid (inside the
    # face, so overlapping mirrored sheets that share a rim, like ICT's irises, do not mix)
    fpart = pc["face_part"]
    under = np.zeros(len(pc["faces"]), dtype=np.int64)
    for pi in np.unique(fpart):
        sel = fpart == pi
        fids0 = np.nonzero(mesh0.face_part == pi)[0]
        cf = pc["faces"][sel]
        fi, _ = locate(pc["duv"][cf].mean(1), pc["positions"][cf].mean(1), duv0, mesh0.positions, mesh0.faces[fids0])
        under[sel] = fids0[fi]
    s_old = _uv_area(duv0, mesh0.faces[under])
    # static faces sit on one texel (zero UV area) in an atlas: only faces over real UV area
    # count; so do only faces over a level-0 region of one orientation (where level 0 is
    # already mirrored or degenerate, as in Lee Perry-Smith's neck cap, validate reports it
    # on level 0 too)
    want = np.sign(s_old)
    s_corner = np.sign(_uv_area(duv0, mesh0.faces[f[pc["faces"]].ravel()])).reshape(-1, 3)
    want[(s_corner != want[:, None]).any(1)] = 0
    # a sliver (UV area under a hundredth of the typical one) folded the other way is a zero-area
    # triangle in effect: its vertices still read the right texels, it covers none
    real = np.abs(s_new) > 1e-2 * (np.median(np.abs(s_new[want != 0])) if (want != 0).any() else 0.0)
    bad = (np.sign(s_new) != want) & (want != 0) & real
    if bad.any():
        pc["faces"] = _flip_folds(pc["faces"], pc["duv"], pc["positions"], want, bad)
        s_new = _uv_area(pc["duv"], pc["faces"])
        bad = (np.sign(s_new) != want) & (want != 0) & real
    # and validate's own rule (uv.flipped: against the net orientation of the UV chart): no
    # more such faces than level 0 has in these parts
    parts = np.unique(pc["face_part"])
    f0 = mesh0.faces[np.isin(mesh0.face_part, parts)]
    pc["new_flips"] = int(bad.sum()) + max(0, _against_chart(pc["duv"], pc["faces"]) - _against_chart(duv0, f0))
    return pc


def _snap_to_level0(mesh0: FaceMesh, duv0: np.ndarray, pc: dict, l0: "_Level0", rings: int = SNAP_RINGS) -> dict:
    """Move each vertex of a piece onto a nearby level-0 vertex, taking that vertex's UVs and
    making it its source point. A coarse vertex then reads the maps exactly where level 0's
    vertex does, in level 0's frame, and its truth is that vertex's own displacement: optimal
    placement leaves it between level-0 vertices, where the map is only interpolated, the
    frames of curved parts (teeth, gums, lips) disagree, and the nearest surface point can
    differ from the one its UV names (ICT level 1: each of the three as large as level 0's
    whole bake error).

    The render copies of one position (a UV seam, the face/back-of-head border) move together
    to one level-0 position, no two positions to the same one. Candidates are the level-0
    vertices within `rings` triangle rings of the point its best-placed copy's UV names (the
    copy nearest its position: on a seam the collapse drags the other copies' UVs along the
    seam, up to a centimetre on ICT's eye occlusion), so a vertex stays on its own chart and
    side of every slit; each other copy takes that position's level-0 copy in its own chart
    (the one most corners of its triangles lie in) nearest its UV. A snap that folds a
    triangle in UV or 3D, or squeezes it to a sliver, is undone, and the vertex tries the
    next-nearest level-0 vertex. What cannot snap (where the collapse merged two chart
    junctions, no level-0 vertex has all its copies' charts) keeps its place but takes its
    UVs from its truth point."""
    import scipy.sparse as sp

    P, n = pc["positions"], len(pc["positions"])
    if not n:
        return pc
    F0, pid0, inc, chart0, vface = l0.faces, l0.pid, l0.inc, l0.chart, l0.vface
    nf = len(F0)
    f_src, b_src = pc["source_face"], pc["source_bary"]
    _, gid = np.unique(P, axis=0, return_inverse=True)
    gid = gid.reshape(-1)
    ng = int(gid.max()) + 1
    at_uv = (mesh0.positions[F0[f_src]] * b_src[:, :, None]).sum(1)
    off = np.linalg.norm(at_uv - P, axis=1)
    order = np.lexsort((off, gid))
    anchor = order[np.r_[True, gid[order][1:] != gid[order][:-1]]]        # one copy per position
    near = sp.csr_matrix((np.ones(ng, bool), (gid[anchor], f_src[anchor])), shape=(ng, nf))
    for _ in range(rings - 1):
        near = (near @ inc) @ inc.T
    g_c, r_c = (near @ inc).nonzero()                  # candidate level-0 render vertices per position
    dist = np.linalg.norm(mesh0.positions[r_c] - P[anchor[g_c]], axis=1)
    # level-0 render vertices by (position, chart), for the other copies of a position
    by_pos: dict = {}
    multi = np.bincount(gid, minlength=ng) > 1
    need = set(np.unique(pid0[r_c[multi[g_c]]]).tolist())
    for r in np.flatnonzero(np.isin(pid0, list(need))) if need else []:
        by_pos.setdefault((int(pid0[r]), int(chart0[r])), []).append(int(r))
    # each copy's chart: the one most of its triangles' corners' UVs lie in (its own UV may
    # have been dragged across a seam into another chart)
    faces = pc["faces"]
    own = chart0[F0[f_src, 0]]
    ci = np.repeat(faces, 3, axis=1).ravel()               # corner c, paired with every corner of its face
    cj = np.tile(faces, (1, 3)).ravel()
    pairs, cnt = np.unique(np.c_[ci, own[cj]], axis=0, return_counts=True)
    best = np.lexsort((-cnt, pairs[:, 0]))
    first_row = best[np.r_[True, pairs[best, 0][1:] != pairs[best, 0][:-1]]]
    chart_c = own.copy()
    chart_c[pairs[first_row, 0]] = pairs[first_row, 1]
    by_gid = np.argsort(gid, kind="stable")
    copies = dict(zip(range(ng), np.split(by_gid, np.cumsum(np.bincount(gid, minlength=ng))[:-1])))

    def assign(done, taken, tried):
        """Greedy, nearest pairs first, one to one: each position not done -> a level-0 render
        vertex per copy (-1: none)."""
        r_of = np.full(n, -1)
        w_of = np.full(ng, -1)
        taken = taken.copy()
        for k in np.argsort(dist, kind="stable"):
            g, r = int(g_c[k]), int(r_c[k])
            w = int(pid0[r])
            if done[g] or w_of[g] >= 0 or taken[w] or (g, w) in tried:
                continue
            a = int(anchor[g])
            pick = {a: r}
            if multi[g]:
                for c in copies[g]:
                    if c == a:
                        continue
                    pool = [x for x in by_pos.get((w, int(chart_c[c])), []) if x not in pick.values()]
                    if not pool:
                        break
                    pick[int(c)] = pool[int(np.argmin(np.linalg.norm(duv0[pool] - pc["duv"][c], axis=1)))]
                if len(pick) != len(copies[g]):
                    continue
            for c, x in pick.items():
                r_of[c] = x
            w_of[g], taken[w] = w, True
        return r_of, w_of

    # the winding each triangle should have: level 0's under its corners where they agree
    s_src = np.sign(_uv_area(duv0, F0[f_src[faces].ravel()])).reshape(-1, 3)
    s_old = _uv_area(pc["duv"], faces)
    want = np.where((s_src == s_src[:, :1]).all(1) & (s_src[:, 0] != 0), s_src[:, 0], np.sign(s_old))
    pos, uv = P.copy(), pc["duv"].copy()
    f, b = f_src.copy(), b_src.copy()
    on = np.zeros(n, bool)
    done = np.zeros(ng, bool)
    taken = np.zeros(int(pid0.max()) + 1, bool)
    tried: set = set()
    # a snap undone for folding a triangle may still go to the next-nearest level-0 vertex
    for _ in range(SNAP_ROUNDS):
        r_of, w_of = assign(done, taken, tried)
        prop = r_of >= 0
        if not prop.any():
            break
        rr = np.maximum(r_of, 0)
        ok = _accept(faces, pos, uv, mesh0.positions[rr], duv0[rr], prop, gid, want)
        pos[ok], uv[ok] = mesh0.positions[rr[ok]], duv0[rr[ok]]
        f[ok] = vface[r_of[ok]]
        b[ok] = (F0[f[ok]] == r_of[ok][:, None]).astype(np.float64)
        on |= ok
        g_ok = np.unique(gid[ok])
        done[g_ok], taken[w_of[g_ok]] = True, True
        g_no = np.setdiff1d(np.unique(gid[prop]), g_ok)
        tried.update(zip(g_no.tolist(), w_of[g_no].tolist()))
    # what cannot snap keeps its place but reads the maps at its truth: the nearest level-0
    # point near where its best-placed copy's UV lies, and for the other copies the point
    # of their own chart nearest that one
    rest = ~on
    if rest.any():
        a = anchor[np.unique(gid[rest])]
        fa, ba = _ring_nearest(F0, mesh0.positions, inc, f_src[a], P[a], RINGS)
        tp = np.zeros((ng, 3))
        tp[gid[a]] = (mesh0.positions[F0[fa]] * ba[:, :, None]).sum(1)
        f2, b2 = f.copy(), b.copy()
        f2[a], b2[a] = fa, ba
        others = np.flatnonzero(rest & ~np.isin(np.arange(n), a))
        if len(others):
            f2[others], b2[others] = _seam_side(mesh0.positions, duv0, F0, chart0, tp[gid[others]], chart_c[others],
                                                _neighbour_uv(faces, uv)[others], f2[others], b2[others])
        uv2 = (duv0[F0[f2]] * b2[:, :, None]).sum(1)
        moved2 = rest & (f2 != f_src) | rest & (np.abs(b2 - b_src).max(1) > 0)
        ok = _accept(faces, pos, uv, pos, uv2, moved2, gid, want)
        f[ok], b[ok], uv[ok] = f2[ok], b2[ok], uv2[ok]
    return dict(pc, positions=pos, duv=uv, source_face=f, source_bary=b)


def _neighbour_uv(faces, uv):
    """Mean UV of each vertex's neighbours (the other corners of its triangles)."""
    acc = np.zeros_like(uv)
    cnt = np.zeros(len(uv))
    for k in range(3):
        for j in (1, 2):
            np.add.at(acc, faces[:, k], uv[faces[:, (k + j) % 3]])
            np.add.at(cnt, faces[:, k], 1.0)
    return acc / np.maximum(cnt, 1.0)[:, None]


def _seam_side(V0, uv0, F0, chart0, points, charts, near_uv, f_old, b_old, k: int = 24):
    """For seam copies: the level-0 point of their own chart at `points` (the position's truth
    point); where the chart meets itself across a cut (two sides at the same 3D point), the
    side whose UV lies nearest `near_uv` (the copy's neighbours). (face, bary) per point;
    f_old/b_old where no triangle of the chart is near."""
    import trimesh
    from scipy.spatial import cKDTree

    k = min(k, len(F0))
    _, cand = cKDTree(V0[F0].mean(1)).query(points, k=k)
    cand = np.asarray(cand).reshape(len(points), -1)
    rows, cols = np.nonzero(chart0[F0[cand, 0]] == charts[:, None])
    f, b = f_old.copy(), b_old.copy()
    if not len(rows):
        return f, b
    fc = cand[rows, cols]
    tri = V0[F0[fc]]
    c = trimesh.triangles.closest_point(tri, points[rows])
    bc = np.clip(trimesh.triangles.points_to_barycentric(tri, c), 0.0, 1.0)
    bc /= bc.sum(1, keepdims=True)
    d3 = np.linalg.norm(c - points[rows], axis=1) / (float(np.ptp(V0, axis=0).max()) or 1.0)
    duv = np.linalg.norm((uv0[F0[fc]] * bc[:, :, None]).sum(1) - near_uv[rows], axis=1)
    order = np.lexsort((d3 + 1e-3 * duv, rows))
    first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
    f[rows[first]], b[rows[first]] = fc[first], bc[first]
    return f, b


def _accept(faces, pos, uv, new_pos, new_uv, on, gid, want, rounds: int = 40):
    """Which proposed moves (vertex -> new_pos / new_uv where `on`) to keep: none that folds a
    triangle against `want` in UV, turns it over in 3D, or squeezes it to a tenth of its UV
    or 3D area. Per bad triangle the corner that moves furthest is undone, every copy of its
    position (`gid`) alike, until none is bad."""
    on = on.copy()
    s_old = _uv_area(uv, faces)
    n_old = _normals(pos, faces)
    a_old = np.linalg.norm(n_old, axis=1)
    moved = np.where(on, np.linalg.norm(new_pos - pos, axis=1) + np.linalg.norm(new_uv - uv, axis=1), 0.0)
    # a sliver: under a tenth of what it was and of a twentieth of the piece's typical triangle
    tiny_uv = 0.05 * float(np.median(np.abs(s_old))) if len(s_old) else 0.0
    tiny_3d = 0.05 * float(np.median(a_old)) if len(a_old) else 0.0
    for _ in range(rounds):
        p = np.where(on[:, None], new_pos, pos)
        q = np.where(on[:, None], new_uv, uv)
        s_new, n_new = _uv_area(q, faces), _normals(p, faces)
        bad = ((np.sign(s_new) != want) | (np.abs(s_new) < np.minimum(0.1 * np.abs(s_old), tiny_uv))
               | ((n_new * n_old).sum(1) <= 0.0)
               | (np.linalg.norm(n_new, axis=1) < np.minimum(0.1 * a_old, tiny_3d))) & on[faces].any(1)
        if not bad.any():
            return on
        fb = faces[bad]
        worst = fb[np.arange(len(fb)), np.argmax(np.where(on[fb], moved[fb], -1.0), axis=1)]
        on &= ~np.isin(gid, gid[worst])
    return np.zeros_like(on)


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


def _charts(faces, n):
    """Chart id per vertex: triangles joined through shared (render) vertices."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(2 * len(faces), dtype=np.int8),
                    (np.r_[faces[:, 0], faces[:, 1]], np.r_[faces[:, 1], faces[:, 2]])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _normals(pos, faces):
    return np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])


def _against_chart(uv, faces) -> int:
    """Faces wound against their UV chart (faces joined through shared vertices), as
    `validate` counts uv.flipped (uv/overlap.py)."""
    from .uv.overlap import ZERO_AREA

    if not len(faces):
        return 0
    chart = _charts(faces, int(faces.max()) + 1)[faces[:, 0]]
    area = 0.5 * _uv_area(uv, faces)
    sign = np.sign(np.bincount(chart, weights=area))[chart]
    return int(((np.abs(area) >= ZERO_AREA) & (np.sign(area) != sign) & (sign != 0)).sum())


def _flip_folds(faces, uv, pos, want, bad, rounds: int = 3):
    """Unfold UV triangles the collapse turned over by flipping an edge to a neighbour: the
    folds are slivers next to a well-shaped triangle, and the other diagonal of the pair is
    usually right-way round in UV and in 3D."""
    faces = faces.copy()
    for _ in range(rounds):
        todo = np.nonzero(bad)[0]
        if not len(todo):
            break
        edge_face = {}
        for fi, (a, b, c) in enumerate(faces):
            edge_face[(a, b)] = fi
            edge_face[(b, c)] = fi
            edge_face[(c, a)] = fi
        edges = set(edge_face)
        for fi in todo:
            f = faces[fi]
            for k in range(3):
                a, b, c = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
                g = edge_face.get((b, a))
                if g is None or g == fi or bad[g] and g < fi:
                    continue
                d = [x for x in faces[g] if x != a and x != b]
                if len(d) != 1 or (c, d[0]) in edges or (d[0], c) in edges:
                    continue
                d = d[0]
                n1, n2 = np.array([c, a, d]), np.array([d, b, c])
                s1, s2 = _uv_area(uv, n1[None])[0], _uv_area(uv, n2[None])[0]
                w = want[fi] if want[fi] != 0 else want[g]
                if np.sign(s1) != w or np.sign(s2) != w:
                    continue
                n_old = np.cross(pos[b] - pos[a], pos[c] - pos[a]) + np.cross(pos[a] - pos[b], pos[d] - pos[b])
                if any(np.dot(np.cross(pos[q[1]] - pos[q[0]], pos[q[2]] - pos[q[0]]), n_old) <= 0 for q in (n1, n2)):
                    continue
                faces[fi], faces[g] = n1, n2
                bad[fi] = bad[g] = False
                for e in ((a, b), (b, a)):
                    edges.discard(e)
                edges.update({(c, a), (a, d), (d, c), (d, b), (b, c), (c, d)})
                edge_face.update({(c, a): fi, (a, d): fi, (d, c): fi, (d, b): g, (b, c): g, (c, d): g})
                break
    return faces


def _uv_area(uv, faces):
    q = uv[faces]
    return (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 1, 1] - q[:, 0, 1]) * (q[:, 2, 0] - q[:, 0, 0])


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
