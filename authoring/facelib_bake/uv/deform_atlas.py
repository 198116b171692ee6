"""Deformation UVs: can TEXCOORD_0 address the maps, and if not, a TEXCOORD_1 atlas.

The artist's UVs serve only when, over the deforming triangles, they lie in one tile,
no two triangles overlap, none has zero UV area and no two vertices that move differently
share a bilinear footprint (docs/DESIGN.md §2.7, §3.3). Real meshes fail this (ICT-FaceKit: UDIM tiles,
eyeballs on the face tile, mirrored teeth, eyelid slits one texel wide), so the faces that
move are then packed into a dedicated atlas (TEXCOORD_1):

- the largest deforming part keeps the artist's layout when it is valid on its own tile
  (artists give lips and lids room); the other parts get new xatlas charts, one part per
  group so no chart spans two materials;
- crowded patches (triangles under a tenth of the median area, grown by two rings: eye
  corners, lid slits, a bump on the gums) are cut out as charts of their own;
- every chart is scaled to a common vertex density (a bilinear map has one degree of
  freedom per texel, so texels must follow the vertices, not the 3D area), times a motion
  factor: how much and how differently its vertices' neighbours move (`motion_activity`),
  so lid and lip slits get room and the still scalp and the rigidly moving teeth little; the charts are
  laid apart (xatlas fuses UV-coincident vertices of a UV mesh) and xatlas packs them with
  a 2-texel padding, so bilinear footprints of different charts never meet.

Chart seams split vertices, so the result is a new vertex list `vmap` into the mesh's
render vertices; every per-vertex array of the package (positions, frames, TEXCOORD_0,
displacements) is the mesh's indexed by `vmap`. Faces no shape moves are static
(`deform` False, sampled at an empty texel, `_DEFORM = 0` in the glb).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import os

import numpy as np

from ..parts.materials import RIGID_KINDS, kind_of
from ..raster import bilinear_weights, coverage_count

DENSITY_FLOOR = 0.25        # a chart's unit triangle is at least this x its median one (a sliver cannot blow it up)
AREA_PER_TRIANGLE = 8.0     # ... and at least 1/this of its mean one (a fan cannot blow it up)
MOTION_RANGE = (0.15, 4.0)  # a chart's texel area, x its vertex-density share, follows its motion within this
# crowded patches: a triangle is cut out (with two rings) when its area is under 0.1 x the
# median, that ratio raised by ACTIVE_GAIN x its activity over the atlas's median vertex's,
# up to ACTIVE_RATIO x the median (the lips' outer rings, the lids)
ACTIVE_GAIN = 0.5
ACTIVE_RATIO = 1.0
TIGHTER = 1                 # texels less padding than asked, the charts then pulled apart where footprints meet
RELOCATE_AFTER, RELOCATE_EXT = 10, 8.0   # _pull_apart: rounds before a chart this small (texels) that still meets moves
# slits of the kept layout (_slit_gaps): room asked for, the largest growth, the fill assumed
# to turn area into texels, the rings apart and the motion difference that make two vertices
# a slit's sides; new charts whose motion changes faster than STEEP_NEW of the peak per texel
# grow (at most STEEP_MAX x)
SLIT_TEXELS, SLIT_MAX, SLIT_FILL, SLIT_RINGS, SLIT_MOTION = 3.0, 2.0, 0.55, 4, 0.25
STEEP_NEW, STEEP_MAX = 0.3, 2.0
GROW_BUDGET = 0.1           # the steep charts' growth, and the slits', add at most this share of the atlas's area
# a second layout (need=): the charts a first bake's worst vertices lie on grow, pieces of at
# most NEED_PART of the atlas's vertices, adding at most NEED_BUDGET of its area
NEED_PART, NEED_BUDGET = 0.05, 0.15


@dataclass
class DeformUV:
    attribute: str                 # "TEXCOORD_0" or "TEXCOORD_1"
    vmap: np.ndarray               # (M,) index into the mesh's render vertices
    faces: np.ndarray              # (F, 3) triangles over the M vertices, the mesh's face order
    uv: np.ndarray                 # (M, 2) deformation UV, v up
    deform: np.ndarray             # (M,) bool: the maps move this vertex
    reason: str                    # why this attribute, for report.json
    problems: list[str] = field(default_factory=list)
    grown: int = 0                 # charts grown for `need` (deformation_uv)


def _uv_area(uv, faces):
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def texel_conflicts(uv: np.ndarray, weld: np.ndarray, disp: np.ndarray | None, size, rel: float = 0.05) -> int:
    """Vertices that share a bilinear footprint texel with a different welded vertex moving
    differently (by more than `rel` of the largest displacement): the eyelid-slit case.
    disp: (S, N, 3) stacked displacements, or None (any two distinct positions conflict)."""
    ids, w = bilinear_weights(uv, size)
    ids = np.where(w > 1e-9, ids, -1)
    rows = np.repeat(np.arange(len(uv)), 4)
    t = ids.ravel()
    keep = t >= 0
    rows, t = rows[keep], t[keep]
    order = np.argsort(t, kind="stable")
    rows, t = rows[order], t[order]
    # for each texel, compare each vertex against the texel's first vertex (cheap, catches slits)
    first = np.r_[0, np.flatnonzero(np.diff(t)) + 1]
    head = np.repeat(rows[first], np.diff(np.r_[first, len(t)]))
    diff = weld[rows] != weld[head]
    if disp is not None:
        scale = max(float(np.abs(disp).max()), 1e-30)
        dd = np.abs(disp[:, rows] - disp[:, head]).max(axis=(0, 2))
        diff &= dd > rel * scale
    return int(len(np.unique(np.r_[rows[diff], head[diff]])))


def artist_uv_problems(mesh, faces_idx: np.ndarray, size, disp: np.ndarray | None) -> list[str]:
    """Why TEXCOORD_0 cannot address the maps over the faces `faces_idx` ([] = it can)."""
    if mesh.uv is None:
        return ["the mesh has no UVs"]
    uv = mesh.uv
    f = mesh.faces[faces_idx]
    vids = np.unique(f)
    out = []
    if (uv[vids] < 0).any() or (uv[vids] > 1).any():
        tiles = np.unique(np.floor(uv[vids, 0]).astype(int))
        out.append(f"UVs span {len(tiles)} tiles (u in [{uv[vids, 0].min():.2f}, {uv[vids, 0].max():.2f}]), not one")
        return out   # the remaining checks assume one tile
    area = _uv_area(uv, f)
    texel = 1.0 / (size[0] * size[1])
    zero = int((np.abs(area) < 1e-4 * texel).sum())
    if zero:
        out.append(f"{zero} deforming triangles have zero UV area")
    cnt = coverage_count(uv, f, size)
    over = int((cnt > 1).sum())
    if over > 0.001 * max(1, int((cnt > 0).sum())):
        out.append(f"deforming triangles overlap in UV on {over} texels")
    conf = texel_conflicts(uv[vids], mesh.weld[vids], None if disp is None else disp[:, vids], size)
    if conf:
        out.append(f"{conf} vertices share a bilinear footprint with vertices that move differently (texel conflicts)")
    return out


def deformation_uv(mesh, deform_parts: list[str], size, disp: np.ndarray | None = None,
                   force_atlas: bool = False, padding: int = 2, layout: str = "artist",
                   need: np.ndarray | None = None) -> DeformUV:
    """Pick or build the deformation UVs for the faces of `deform_parts`.

    disp: (S, N, 3) displacements of the shapes to bake (for the texel-conflict check).
    need: (N,) per render vertex, how much larger (a scale >= 1) its chart should be: a first
    bake's errors, for a second layout (an atlas only)."""
    dfaces = mesh.part_faces(deform_parts)
    deform_v = np.zeros(mesh.n_vertices, bool)
    deform_v[mesh.faces[dfaces].ravel()] = True
    problems = [] if force_atlas else artist_uv_problems(mesh, dfaces, size, disp)
    if not force_atlas and not problems:
        return DeformUV("TEXCOORD_0", np.arange(mesh.n_vertices), mesh.faces.copy(), mesh.uv.copy(), deform_v,
                        "the artist's UVs (TEXCOORD_0) are valid deformation UVs over the deforming parts")
    if force_atlas:
        problems = ["an atlas was asked for"]
    groups, group_faces = _atlas_groups(mesh, deform_parts, disp)
    # the largest deforming part keeps the artist's layout when it is valid on its own tile
    # (artists give lips and lids room); every other part gets new xatlas charts. Crowded
    # patches of either (eye corners, a bump on the gums) are cut out as charts of their own
    # so the per-chart density scale can enlarge them.
    big = int(np.argmax([len(fi) for fi in group_faces])) if group_faces else -1
    keep_big = layout != "xatlas" and big >= 0 and own_layout_ok(mesh, group_faces[big], size)
    act = motion_activity(mesh, disp)
    ref = float(np.median(act[np.unique(mesh.faces[np.concatenate(group_faces)])])) if act is not None else 0.0
    sub_faces, sub_names, kept, layout_main, n_patches = [], [], [], [], 0
    for i, (name, fi) in enumerate(zip(groups, group_faces)):
        k = keep_big and i == big
        f = mesh.faces[fi]
        if k:
            area = np.abs(_uv_area(mesh.uv, f))
        else:
            area = 0.5 * np.linalg.norm(np.cross(mesh.positions[f[:, 1]] - mesh.positions[f[:, 0]],
                                                 mesh.positions[f[:, 2]] - mesh.positions[f[:, 0]]), axis=1)
        subs = [(s_, j > 0) for j, s_ in enumerate(_dense_patches(mesh, fi, area, act, ref)) if len(s_)]
        if k:   # each UV island of the artist's layout is scaled on its own (ICT: the face, the neck and scalp ring)
            subs = [(c, p_) for s_, p_ in subs for c in _uv_islands(mesh, s_)]
        n_patches += len(subs) - 1
        sub_faces += [s_ for s_, _ in subs]
        sub_names += [name] * len(subs)
        kept += [k] * len(subs)
        layout_main += [k and not p_ for _, p_ in subs]
    group_faces = sub_faces
    gen = [i for i, k in enumerate(kept) if not k]
    charts = [None] * len(group_faces)
    for i, c in zip(gen, _density_charts(mesh, [group_faces[i] for i in gen], disp, act, ref) if gen else []):
        charts[i] = c
    for i in (i for i, k in enumerate(kept) if k):
        charts[i] = _kept_chart(mesh, group_faces[i], act, ref)
    n_slits = 0
    if keep_big and disp is not None:
        # slits of the kept layout (the artist draws a lid's fold and the lip rolls narrow):
        # vertices that move differently, far apart on the mesh but under SLIT_TEXELS texels
        # apart in the atlas, are cut out with their rings as charts of their own, scaled up
        # until the slit has that room (xatlas charts open their slits by their 3D gap)
        kidx = [i for i, k in enumerate(kept) if k]
        peak = np.maximum(np.linalg.norm(disp, axis=2).max(1), 1e-30)

        def texels_per_unit(cs):       # foreseen: a SLIT_FILL packing of these charts' area
            return (SLIT_FILL * size[0] * size[1] / max(sum(float(np.abs(_uv_area(u, f_)).sum())
                                                            for _, f_, u in cs), 1e-30)) ** 0.5
        k = texels_per_unit(charts)
        cands = []    # (group, vertex mask, area, growth) of every steep new chart
        for i in [i for i in gen if kind_of(sub_names[i]) not in RIGID_KINDS]:
            # a new chart whose motion is steep (the iris's pupil ring) grows as a whole; not
            # on the rigid parts (their maps hold one rigid motion in the model axes; grown,
            # ICT 256² jawForward went 12% -> 43-49% rel max at every layout tried, and 21% -> 50%
            # with the rigid parts' own activity)
            vm_, idx_, uv_ = charts[i]
            st = _steepness(vm_, idx_, uv_, disp, peak)
            lab = chart_ids(idx_, len(vm_))
            ar = _piece_areas(idx_, uv_, lab)
            for c in np.unique(lab[st > STEEP_NEW * k]):
                v = lab == c
                cands.append((i, v, ar[c], min(float(np.percentile(st[v], 90)) / (STEEP_NEW * k), STEEP_MAX)))
        _grow_pieces(charts, cands, GROW_BUDGET)
        k_at = texels_per_unit(charts)
        new_faces_, new_charts, slit_cands, cut_from = [], [], [], []
        for i in [i for i in kidx if layout_main[i] and SLIT_TEXELS > 0]:   # the artist's layout, not its crowded patches
            gap = _slit_gaps(*charts[i], disp, peak, k_at)
            if not np.isfinite(gap).any():
                continue
            ids = charts[i][0]
            sc = _chart_scale(mesh, charts[i])
            f = mesh.faces[group_faces[i]]
            cut = np.isin(f, ids[np.isfinite(gap)]).any(1)
            pieces = [c for s_ in _dense_patches(mesh, group_faces[i], np.ones(len(f)), cut=cut, ratio=0.0)
                      if len(s_) for c in _uv_islands(mesh, s_)]
            for s_ in pieces:
                g = gap[np.isin(ids, mesh.faces[s_])]
                grow = min(SLIT_TEXELS / float(g.min()), SLIT_MAX) if np.isfinite(g).any() else 1.0
                new_faces_.append(s_)
                new_charts.append(_kept_chart(mesh, s_, act, ref, sc))
                if grow > 1.0:
                    slit_cands.append((len(new_charts) - 1, slice(None), float(np.abs(_uv_area(
                        new_charts[-1][2], new_charts[-1][1])).sum()), grow))
            cut_from.append(i)
        # the slits' room comes out of every other chart's: they are cut out only when the room
        # they ask for is at most GROW_BUDGET of the atlas (the default face at 64²: its one slit
        # piece asked for 43%; cut out, even ungrown, jawOpen went 5% -> 54% rel max)
        others = [c for j, c in enumerate(charts) if j not in cut_from]
        ask = sum(a_ * (g_ ** 2 - 1.0) for _, _, a_, g_ in slit_cands)
        tot = sum(float(np.abs(_uv_area(u, f_)).sum()) for _, f_, u in others + new_charts)
        if os.environ.get("FL_GROW_DEBUG"):
            print(f"slits: {len(slit_cands)} pieces ask {ask / tot:.3f} of the atlas")
        if ask > GROW_BUDGET * tot:
            new_faces_ = []
        else:
            n_slits = _grow_pieces(others + new_charts, [(len(others) + j, v, a_, g_) for j, v, a_, g_ in slit_cands],
                                   GROW_BUDGET)
            for i in cut_from:
                group_faces[i] = None
        if new_faces_:
            rest = [i for i in range(len(group_faces)) if group_faces[i] is not None]
            n_patches += len(new_faces_) - (len(group_faces) - len(rest))
            group_faces = [group_faces[i] for i in rest] + new_faces_
            charts = [charts[i] for i in rest] + new_charts
            sub_names = [sub_names[i] for i in rest] + [groups[big]] * len(new_faces_)
            kept = [kept[i] for i in rest] + [True] * len(new_faces_)
    n_needy = _grow_pieces(charts, _needy_pieces(charts, need), NEED_BUDGET) if need is not None else 0
    packed = _pack_uv_charts(charts, size, padding)
    vmap_parts, uv_parts, new_faces = [], [], mesh.faces.copy()
    offset = 0
    for fi, (vm, idx, uv) in zip(group_faces, packed):
        vmap_parts.append(vm)
        uv_parts.append(uv)
        new_faces[fi] = idx + offset
        offset += len(vm)
    # static vertices keep their ids' data; they sample a texel the maps leave at zero
    static_f = np.setdiff1d(np.arange(len(mesh.faces)), np.concatenate(group_faces) if group_faces else [])
    static_v = np.unique(mesh.faces[static_f]) if len(static_f) else np.zeros(0, np.int64)
    remap = np.full(mesh.n_vertices, -1, np.int64)
    remap[static_v] = offset + np.arange(len(static_v))
    if len(static_f):
        new_faces[static_f] = remap[mesh.faces[static_f]]
    deform_uv = np.concatenate(uv_parts) if uv_parts else np.zeros((0, 2))
    vmap = np.concatenate(vmap_parts + [static_v]).astype(np.int64)
    uv_all = np.concatenate([deform_uv, np.tile(empty_texel_uv(deform_uv, size), (len(static_v), 1))])
    deform = np.r_[np.ones(offset, bool), np.zeros(len(static_v), bool)]
    reason = ("the artist's UVs cannot serve: " + "; ".join(problems) +
              f". The moving faces of the deforming parts ({', '.join(deform_parts)}) are packed into a TEXCOORD_1 atlas "
              f"(xatlas packing, padding {padding} texels; the artist's layout kept for "
              + (groups[big] if keep_big else "no part") + ", new xatlas charts for the others; "
              f"{n_patches} crowded patches (eye corners, lid slits) cut out as charts of their own, {n_slits} of them "
              "around slits of the kept layout grown to give the slit room; every chart "
              "scaled to a common vertex density); the other faces are static (_DEFORM = 0); TEXCOORD_0 is kept "
              "for colour and normal maps" + (f"; a second layout: {n_needy} charts where the first bake's worst "
                                              "vertices lay grown" if need is not None else ""))
    return DeformUV("TEXCOORD_1", vmap, new_faces, uv_all, deform, reason, problems, n_needy)


def _piece_areas(idx: np.ndarray, uv: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """UV area of each piece `lab` (chart_ids) of the triangles idx over uv."""
    return np.bincount(lab[idx[:, 0]], np.abs(_uv_area(uv, idx)), minlength=int(lab.max()) + 1 if len(lab) else 0)


def _grow_pieces(charts, cands, budget: float) -> int:
    """Scale, in place, pieces of `charts` about their centre: cands = [(chart, vertex mask,
    UV area, growth)]; every growth shrinks alike (_within_budget) until the pieces add at most
    `budget` x the charts' whole area. Returns how many pieces grew."""
    if not cands:
        return 0
    tot = sum(float(np.abs(_uv_area(u, f_)).sum()) for _, f_, u in charts)
    t = _within_budget(np.array([c[2] for c in cands]), np.array([c[3] for c in cands]), budget * tot)
    if os.environ.get("FL_GROW_DEBUG"):
        a, g = np.array([c[2] for c in cands]), np.array([c[3] for c in cands])
        print(f"grow: {len(cands)} pieces, area {a.sum() / tot:.3f}, asks {(a * (g ** 2 - 1)).sum() / tot:.3f}, t {t:.2f}")
    for i, v, _, g in cands:
        uv_ = charts[i][2]
        mid = uv_[v].mean(0)
        uv_[v] = mid + (uv_[v] - mid) * g ** t
    return len(cands)


def _needy_pieces(charts, need: np.ndarray) -> list:
    """Growth candidates (_grow_pieces) from `need` (per render vertex, a scale >= 1 asked by
    a first bake's errors): every piece (UV connectivity) of at most NEED_PART of the atlas's
    vertices grows by its vertices' largest need; larger ones (the face's main island) stay."""
    total = sum(len(vm) for vm, _, _ in charts)
    out = []
    for i, (vm, idx, uv) in enumerate(charts):
        lab = chart_ids(idx, len(vm))
        ar = _piece_areas(idx, uv, lab)
        g = need[vm]
        for c in np.unique(lab[g > 1.0]):
            v = lab == c
            if v.sum() <= NEED_PART * total:
                out.append((i, v, ar[c], float(g[v].max())))
    return out


def _within_budget(area: np.ndarray, grow: np.ndarray, budget: float) -> float:
    """The exponent t in [0, 1] such that growing charts of UV `area` by `grow` ** t (a scale)
    adds at most `budget` of area: every growth shrinks alike (in log scale) until it fits."""
    def extra(t):
        return float((area * (grow ** (2 * t) - 1.0)).sum())
    if extra(1.0) <= budget:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if extra(mid) <= budget else (lo, mid)
    return lo


def own_layout_ok(mesh, fi: np.ndarray, size) -> bool:
    """Can these faces keep the artist's UV layout inside the atlas: UVs present, one tile,
    no zero-area and no overlapping UV triangles among them?"""
    if mesh.uv is None or not len(fi):
        return False
    f = mesh.faces[fi]
    uv = mesh.uv
    tile = np.floor(uv[f].reshape(-1, 2).min(0))
    local = uv - tile
    vids = np.unique(f)
    if (local[vids] < 0).any() or (local[vids] > 1).any():
        return False
    area = _uv_area(local, f)
    if (np.abs(area) < 1e-10).any():
        return False
    cnt = coverage_count(local, f, size)
    return int((cnt > 1).sum()) <= 0.001 * max(1, int((cnt > 0).sum()))


def _dense_patches(mesh, fi: np.ndarray, area: np.ndarray, activity: np.ndarray | None = None, ref: float = 0.0,
                   ratio: float = 0.1, grow: int = 2, cut: np.ndarray | None = None) -> list[np.ndarray]:
    """Split faces `fi` into the main set and the patches where vertices crowd (triangles
    whose `area`, UV or 3D, is under `ratio` of the median, that ratio raised by how much
    more the triangle moves than the atlas's median vertex (`activity`, `ref`): eye corners,
    lid slits, the corners of the mouth where the lip rings converge; grown by `grow`
    rings): each patch is charted and scaled on its own, by its own motion. `cut`: faces
    (bool over `fi`) cut out besides (the kept layout's slits).
    Returns [main faces, patch faces...] as indices into mesh.faces."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = mesh.faces[fi]
    lim = np.full(len(f), ratio)
    if activity is not None and ref > 0:
        lim = ratio * np.clip(ACTIVE_GAIN * activity[f].max(1) / ref, 1.0, ACTIVE_RATIO / ratio)
    dense = area < lim * float(np.median(area))
    if cut is not None:
        dense |= cut
    if not dense.any():
        return [fi]
    nv = mesh.n_vertices
    # face-vertex incidence, to grow rings and to find connected patches
    inc = sp.csr_matrix((np.ones(f.size), (np.repeat(np.arange(len(f)), 3), f.ravel())), shape=(len(f), nv))
    for _ in range(grow):
        touched = np.asarray(inc[dense].sum(0)).ravel() > 0
        dense = dense | touched[f].any(1)
    sub = inc[dense]
    adj = sub @ sub.T
    n, lab = connected_components(adj, directed=False)
    idx = np.flatnonzero(dense)
    main = fi[~dense]
    patches = [fi[idx[lab == k]] for k in range(n)]
    return [main] + patches


def _kept_chart(mesh, fi: np.ndarray, act, ref: float, scale: float | None = None):
    """(ids, faces, uv) of faces `fi` in the artist's layout, scaled to the common vertex
    density times the motion factor, or by `scale`."""
    f = mesh.faces[fi]
    ids, local = np.unique(f, return_inverse=True)
    uv = mesh.uv[ids] - np.floor(mesh.uv[f].reshape(-1, 2).min(0))
    local = local.reshape(-1, 3)
    if scale is None:
        scale = _density_scale(uv, local) * _motion_factor(ids, act, ref) ** 0.5
    return ids, local, uv * scale


def _chart_scale(mesh, chart) -> float:
    """The scale of a kept chart (ids, faces, uv) against the artist's UVs."""
    ids, _, uv = chart
    return float(np.ptp(uv, axis=0).max() / max(float(np.ptp(mesh.uv[ids], axis=0).max()), 1e-30))


def _steepness(ids, local, uv, disp: np.ndarray, peak: np.ndarray) -> np.ndarray:
    """(n,) per vertex of a chart group (ids, faces, uv): how steeply the motion changes
    across the layout, the largest over its edges and the shapes of |d(a) - d(b)| / peak
    over the edge's UV length (per unit of uv): a bilinear map follows a field that changes
    by a fraction of the peak per texel, not a whole peak (the iris's pupil ring, a lid's
    fold drawn narrow by the artist)."""
    e = np.unique(np.sort(np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]]), 1), axis=0)
    dd = np.zeros(len(e))
    for s0 in range(0, len(e), 8192):
        q = ids[e[s0:s0 + 8192]]
        dd[s0:s0 + 8192] = (np.linalg.norm(disp[:, q[:, 0]] - disp[:, q[:, 1]], axis=2) / peak[:, None]).max(0)
    st = dd / np.maximum(np.linalg.norm(uv[e[:, 0]] - uv[e[:, 1]], axis=1), 1e-12)
    out = np.zeros(len(ids))
    np.maximum.at(out, e[:, 0], st)
    np.maximum.at(out, e[:, 1], st)
    return out


def _slit_gaps(ids, local, uv, disp: np.ndarray, peak: np.ndarray, k: float) -> np.ndarray:
    """(n,) per vertex of a kept chart (ids, faces, uv; uv x k in texels): the distance in
    texels to the nearest vertex of the same chart under SLIT_TEXELS away that is more than
    SLIT_RINGS edges away on the mesh and moves differently (by more than SLIT_MOTION of a
    shape's largest displacement `peak`, in some shape): a slit's other side; inf if none."""
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    n = len(ids)
    gap = np.full(n, np.inf)
    p = cKDTree(uv * k).query_pairs(SLIT_TEXELS, output_type="ndarray")
    if not len(p):
        return gap
    e = np.r_[local[:, 0], local[:, 1], local[:, 2]], np.r_[local[:, 1], local[:, 2], local[:, 0]]
    a = sp.csr_matrix((np.ones(len(e[0]), np.float32), e), shape=(n, n))
    a = ((a + a.T + sp.identity(n, np.float32, format="csr")) > 0).astype(np.float32)
    near = a
    for _ in range(SLIT_RINGS - 1):
        near = ((near @ a) > 0).astype(np.float32)
    # the pairs that are not within SLIT_RINGS edges: near's entries looked up per pair (a
    # binary search in the pair's row), not a set test against all of near's entries
    near = near.tocsr()
    near.sort_indices()
    p = p[np.asarray(near[p[:, 0], p[:, 1]]).ravel() == 0]
    dd = np.zeros(len(p))
    for s0 in range(0, len(p), 8192):
        q = ids[p[s0:s0 + 8192]]
        dd[s0:s0 + 8192] = (np.linalg.norm(disp[:, q[:, 0]] - disp[:, q[:, 1]], axis=2) / peak[:, None]).max(0)
    p = p[dd > SLIT_MOTION]
    dist = np.maximum(np.linalg.norm(uv[p[:, 0]] - uv[p[:, 1]], axis=1) * k, 1e-3)
    np.minimum.at(gap, p[:, 0], dist)
    np.minimum.at(gap, p[:, 1], dist)
    return gap


def _uv_islands(mesh, fi: np.ndarray) -> list[np.ndarray]:
    """Faces `fi` split into the connected pieces of their UV triangles (shared UV vertices)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    f = mesh.faces[fi]
    inc = sp.csr_matrix((np.ones(f.size), (np.repeat(np.arange(len(f)), 3), f.ravel())), shape=(len(f), mesh.n_vertices))
    n, lab = connected_components(inc @ inc.T, directed=False)
    return [fi[lab == k] for k in range(n)] if n > 1 else [fi]


def motion_activity(mesh, disp: np.ndarray | None) -> np.ndarray | None:
    """(N,) how much and how differently each render vertex's neighbours move: over its
    edges and over the shapes, |d_s(a) - d_s(b)| plus |d_s| times the angle between the two
    normals (the maps hold tangent-space displacements, so a rigid motion over a curved part,
    teeth moved by the jaw, still varies in the map), relative to the shape's largest
    displacement. A still vertex scores 0, an eyelid on a lid slit about 1. The rigid parts
    (teeth, gums, tongue) hold their maps in the model axes (bake.displacement_frames), so their
    curvature adds nothing there (with it ICT's teeth took a quarter of the atlas)."""
    if disp is None:
        return None
    from ..frames import norm3, vertex_normals
    f = mesh.faces
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    # each undirected edge once (two faces share it): its terms are symmetric in a and b, bit for bit
    e = np.sort(e, axis=1)
    key = np.unique(e[:, 0] * np.int64(mesh.n_vertices) + e[:, 1])
    e = np.stack([key // mesh.n_vertices, key % mesh.n_vertices], axis=1)
    nrm = vertex_normals(mesh.positions, f, mesh.weld)
    ang = np.arccos(np.clip((nrm[e[:, 0]] * nrm[e[:, 1]]).sum(1), -1.0, 1.0))
    rigid = np.array([kind_of(p) in RIGID_KINDS for p in mesh.parts] + [False])[mesh.vertex_part()]
    ang[rigid[e[:, 0]] & rigid[e[:, 1]]] = 0.0
    act = np.zeros(len(e))
    e0, e1 = e[:, 0], e[:, 1]
    for d in disp:
        mag = norm3(d)
        peak = float(mag.max())
        if peak <= 1e-12:
            continue
        # an edge whose two ends this shape leaves still scores exactly 0: only the others
        # are worked out (most shapes move a small part of the head)
        mv = (d != 0).any(1)
        s = np.flatnonzero(mv[e0] | mv[e1])
        a0, a1 = e0[s], e1[s]
        a = (norm3(d[a0] - d[a1]) + 0.5 * (mag[a0] + mag[a1]) * ang[s]) / peak
        act[s] = np.maximum(act[s], a)
    out = np.zeros(mesh.n_vertices)
    np.maximum.at(out, e[:, 0], act)
    np.maximum.at(out, e[:, 1], act)
    return out


def _motion_factor(ids: np.ndarray, activity: np.ndarray | None, ref: float) -> float:
    """Area factor of a chart over render vertices `ids`: texels follow how much and how
    differently its vertices move (its 90th percentile activity against the atlas's median),
    between MOTION_RANGE: lid and lip slits get room, the still scalp little."""
    if activity is None or ref <= 0:
        return 1.0
    a = float(np.percentile(activity[ids], 90)) if len(ids) else 0.0
    return float(np.clip(a / ref, *MOTION_RANGE))


def _density_scale(uv, faces) -> float:
    """UV scale that gives these triangles a common vertex density: their small triangles
    (10th percentile of UV area, at least a quarter of the median so one sliver cannot
    blow a chart up) become one unit of area."""
    area = np.abs(_uv_area(uv, faces))
    need = max(float(np.percentile(area, 10)), DENSITY_FLOOR * float(np.median(area)), 1e-18)
    # ... but no more than AREA_PER_TRIANGLE units per triangle on average: a fan (ICT's
    # iris discs: 40 vertices, tiny triangles at the pupil, huge ones at the rim) would
    # otherwise take a tenth of the atlas for a few dozen vertices
    need = max(need, float(area.sum()) / (AREA_PER_TRIANGLE * len(faces)))
    return (1.0 / need) ** 0.5


def _density_charts(mesh, group_faces, disp, activity=None, ref: float = 0.0, min_rel: float = 0.02):
    """New xatlas charts for every group, each chart then scaled so that its triangles get
    about the same UV area per vertex everywhere: a bilinear map has one degree of freedom
    per texel, so texels must follow the mesh's vertex density (dense eyelids, lip corners
    and nostrils), not its 3D area. With `activity` (motion_activity) each chart's area is
    then scaled by its motion factor; without it, charts that only move a little (below
    `min_rel` of the shape's largest displacement in every shape) get half the density."""
    import xatlas

    atlas = xatlas.Atlas()
    ids_all = []
    for fi in group_faces:
        ids, local = np.unique(mesh.faces[fi], return_inverse=True)
        ids_all.append(ids)
        atlas.add_mesh(mesh.positions[ids].astype(np.float32), local.reshape(-1, 3).astype(np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = 1024
    atlas.generate(xatlas.ChartOptions(), pack)
    if disp is not None:
        mag = np.linalg.norm(disp, axis=2)
        strong = (mag > min_rel * mag.max(1, keepdims=True)).any(0)
    else:
        strong = np.ones(mesh.n_vertices, bool)
    out = []
    for gi, ids in enumerate(ids_all):
        vm, idx, uv = atlas[gi]
        vm = ids[np.asarray(vm, dtype=np.int64)]
        idx = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
        uv = np.asarray(uv, dtype=np.float64).copy()
        for k in range(atlas.get_mesh_chart_count(gi)):
            cf = np.asarray(atlas.get_mesh_chart(gi, k).faces, dtype=np.int64)
            if not len(cf):
                continue
            cv = np.unique(idx[cf])
            sc = _density_scale(uv, idx[cf])
            if activity is not None:
                sc *= _motion_factor(vm[cv], activity, ref) ** 0.5
            elif not strong[vm[cv]].any():
                sc *= 0.5
            c = uv[cv].mean(0)
            uv[cv] = c + (uv[cv] - c) * sc
        out.append((vm, idx, uv))
    return out


def _pack_uv_charts(charts, size, padding, brute_force: bool = True):
    """Pack every group's charts (UV connectivity) into one atlas with xatlas, keeping their
    relative scale; returns per group (vmap, faces, uv in [0, 1], v up).

    All groups go to xatlas as ONE UV mesh: with one mesh per group, xatlas's threads hand
    the charts to the packer in a varying order and the layout (and so the bake error:
    ICT jawForward 11%–34% rel max) changed from run to run; one mesh packs identically."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    uvs, idxs, voff, foff = [], [], [0], [0]
    x_at = 0.0
    for vm, idx, uv in charts:
        # xatlas merges UV-coincident vertices of a UV mesh: lay the charts out side by side
        # first, so charts that were scaled in place cannot touch and fuse
        uv = uv.copy()
        n = len(uv)
        inc = sp.csr_matrix((np.ones(idx.size), (np.repeat(np.arange(len(idx)), 3), idx.ravel())), shape=(len(idx), n))
        _, lab = connected_components(inc.T @ inc, directed=False)
        for k in np.unique(lab[np.unique(idx)]):
            vk = np.flatnonzero(lab == k)
            lo, hi = uv[vk].min(0), uv[vk].max(0)
            uv[vk] += np.array([x_at - lo[0], -lo[1]])
            x_at += (hi[0] - lo[0]) * 1.05 + 1e-3 * max(1.0, hi[1] - lo[1])
        uvs.append(uv)
        idxs.append(idx + voff[-1])
        voff.append(voff[-1] + n)
        foff.append(foff[-1] + len(idx))
    all_uv = np.ascontiguousarray(np.concatenate(uvs), dtype=np.float32)
    all_idx = np.ascontiguousarray(np.concatenate(idxs), dtype=np.uint32)
    # xatlas's padding keeps whole texels between charts, more than bilinear footprints need:
    # pack one texel tighter (~9% more of the atlas filled, ICT 256²), then pull apart the
    # few charts whose footprints still meet; the padding asked for when that fails
    for pad in ([padding - TIGHTER, padding] if padding > TIGHTER else [padding]):
        ovm, oidx, ouv = _xatlas_pack(all_uv, all_idx, size, pad, brute_force)
        if len(oidx) != foff[-1]:
            raise RuntimeError(f"xatlas returned {len(oidx)} faces for {foff[-1]}")
        if pad == padding or _pull_apart(ouv, oidx, size):
            break
    out = []
    for i, (vm, idx, uv) in enumerate(charts):   # faces come back in input order: split by range
        used, local = np.unique(oidx[foff[i]:foff[i + 1]], return_inverse=True)
        out.append((vm[ovm[used] - voff[i]], local.reshape(-1, 3), ouv[used]))
    return out


def _xatlas_pack(uv, idx, size, padding, brute_force):
    """One xatlas pack of the UV mesh (uv, idx) into one size atlas: (vmap, faces, uv)."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_uv_mesh(uv, idx)
    pack = xatlas.PackOptions()
    pack.resolution = int(max(size))
    pack.padding = int(padding)
    pack.bilinear = True
    pack.bruteForce = brute_force   # slower, packs ~6% tighter
    atlas.generate(xatlas.ChartOptions(), pack)
    if atlas.atlas_count != 1:
        raise RuntimeError(f"xatlas packed into {atlas.atlas_count} atlases")
    ovm, oidx, ouv = atlas[0]
    return (np.asarray(ovm, dtype=np.int64), np.asarray(oidx, dtype=np.int64).reshape(-1, 3),
            np.asarray(ouv, dtype=np.float64))


def chart_ids(faces: np.ndarray, n: int) -> np.ndarray:
    """Chart id per vertex of n: triangles joined through shared (render) vertices."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(2 * len(faces), dtype=np.int8),
                    (np.r_[faces[:, 0], faces[:, 1]], np.r_[faces[:, 1], faces[:, 2]])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _pull_apart(uv, faces, size, step: float = 0.75, rounds: int = 40) -> bool:
    """Move apart, in place, the charts (UV connectivity of `faces`) whose bilinear footprints
    (at their vertices and triangle centroids: what the fit reads) share a texel: the smaller
    chart there shrinks about its box's centre by `step` texels on each side, or, when tiny,
    steps `step` texels away from the texel; repeat until no texel is shared. False when
    `rounds` were not enough (uv is then unusable: pack again with more padding)."""
    W, H = size
    used = np.unique(faces)
    lab = chart_ids(faces, len(uv))
    nc = int(lab.max()) + 1 if len(lab) else 0
    lab_f = lab[faces[:, 0]]
    scale = np.array([W, H], float)
    for r in range(rounds):
        placed = np.zeros(0, np.int64)       # texels taken this round by relocated charts
        ids = np.concatenate([bilinear_weights(uv[used], size)[0], bilinear_weights(uv[faces].mean(1), size)[0]])
        ids = ids.ravel()
        who = np.repeat(np.r_[lab[used], lab_f], 4)
        owner = np.empty(W * H, np.int64)
        owner[ids] = who                           # any one chart per texel: shared where another differs
        shared = np.zeros(W * H, bool)
        shared[ids[who != owner[ids]]] = True
        on = shared[ids]
        key = np.unique(ids[on] * nc + who[on])    # (shared texel, chart) pairs
        meet = np.stack([key // nc, key % nc], 1)
        if not len(meet):
            return True
        # of the charts on a shared texel the one with the smallest box gives way: it shrinks
        # away from the others (a ring that shrank would close in on the charts xatlas put
        # inside its hole); charts under 4 steps across all step away from the texel
        lo = np.full((nc, 2), np.inf)
        hi = np.full((nc, 2), -np.inf)
        np.minimum.at(lo, lab, uv * scale)
        np.maximum.at(hi, lab, uv * scale)
        ext = (hi - lo).max(1)
        meet = meet[np.lexsort((ext[meet[:, 1]], meet[:, 0]))]
        first = np.r_[True, meet[1:, 0] != meet[:-1, 0]] | (ext[meet[:, 1]] <= 4 * step)   # tiny ones all step
        late = r >= RELOCATE_AFTER
        for c in np.unique(meet[first, 1]):
            v = np.flatnonzero(lab == c)
            mid = 0.5 * (lo[c] + hi[c])
            if late and ext[c] <= RELOCATE_EXT:
                # still meeting after RELOCATE_AFTER rounds (small charts bouncing between
                # neighbours, or pinned to the atlas's edge): move it to free texels instead
                mine = who == c
                occ = np.zeros(W * H, bool)
                occ[ids[~mine]] = True
                occ[placed] = True
                to = _free_spot(occ.reshape(H, W), lo[c], hi[c])
                if to is not None:
                    uv[v] += (to - lo[c]) / scale
                    ids_c, _ = bilinear_weights(uv[v], size)
                    placed = np.r_[placed, ids_c.ravel()]
                    continue
            if ext[c] > 4 * step:
                uv[v] = (mid + (uv[v] * scale - mid) * (1.0 - 2 * step / ext[c])) / scale
            else:
                t = meet[first & (meet[:, 1] == c), 0]
                away = (mid - np.stack([t % W + 0.5, H - t // W - 0.5], 1)).mean(0)
                mv = step * away / max(float(np.linalg.norm(away)), 1e-9)
                mv -= np.minimum(lo[c] + mv, 0.0) + np.maximum(hi[c] + mv - scale, 0.0)   # stay on the atlas
                uv[v] += mv / scale
    return False


def _free_spot(occ: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Where to move a chart whose box (texel coords, v up) is lo..hi so that its bilinear
    footprint reads only free texels: the new lo nearest the old one, or None when the atlas
    has no such place. occ: (H, W) texels other footprints read, row 0 at the top."""
    H, W = occ.shape
    ext = hi - lo
    bw, bh = int(np.ceil(ext[0] + 0.02)) + 2, int(np.ceil(ext[1] + 0.02)) + 2   # texels the footprint spans
    if bw > W or bh > H:
        return None
    s = np.zeros((H + 1, W + 1), np.int64)
    s[1:, 1:] = np.cumsum(np.cumsum(occ, 0), 1)
    box = s[bh:, bw:] - s[:-bh, bw:] - s[bh:, :-bw] + s[:-bh, :-bw]   # occupied texels of the box at (row, col)
    rows, cols = np.nonzero(box == 0)
    if not len(rows):
        return None
    # footprint columns floor(x - 0.5) .. floor(x - 0.5) + 1: lo 0.51 into the box's first texel
    x, y = cols + 0.51, H - (rows + bh) + 0.51
    k = int(np.argmin((x - lo[0]) ** 2 + (y - lo[1]) ** 2))
    return np.array([x[k], y[k]])


def _atlas_groups(mesh, deform_parts, disp, threshold: float = 1e-6):
    """Face groups for the atlas: per deforming part, the faces that touch a vertex some
    shape moves (static faces need no texels)."""
    moving = (np.linalg.norm(disp, axis=2) > threshold).any(0) if disp is not None else None
    names, faces = [], []
    for name in deform_parts:
        fi = mesh.part_faces([name])
        if moving is not None:
            fi = fi[moving[mesh.faces[fi]].any(1)]
        if len(fi):
            names.append(name)
            faces.append(fi)
    return names, faces


def empty_texel_uv(uv: np.ndarray, size) -> np.ndarray:
    """The centre of a texel whose 3×3 neighbourhood no deforming footprint touches, so
    static vertices sample exact zeros there."""
    W, H = size
    occ = np.zeros((H, W), bool)
    if len(uv):
        ids, _ = bilinear_weights(uv, size)
        occ.ravel()[ids.ravel()] = True
    from scipy.ndimage import binary_dilation
    occ = binary_dilation(occ, iterations=3)
    ys, xs = np.nonzero(~occ)
    if len(ys) == 0:
        return np.array([0.0, 0.0])
    k = int(np.argmax(ys * W + xs))   # the last free texel: packers fill from the origin
    return np.array([(xs[k] + 0.5) / W, 1.0 - (ys[k] + 0.5) / H])
