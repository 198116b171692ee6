"""UV layout checks: missing or invalid UVs, tiles, zero-area, flipped and mirrored UV
triangles, and overlapping UV triangles.

Deformation maps are one tile and give each texel one displacement, so two deforming
triangles must never share texels. Colour maps tolerate much of this (mirrored teeth,
eyeballs sharing the face tile), which is why most findings here are warnings: the baker
then packs the deforming parts into a TEXCOORD_1 atlas and keeps TEXCOORD_0 for colour.
"""
from __future__ import annotations

import numpy as np

from ..findings import Finding
from ..mesh.load import FaceMesh

ZERO_AREA = 1e-12          # UV area (tile = 1) below which a triangle has no texels at any map size
MIRRORED_CONVENTION = 0.9  # share of mirrored UV triangles that means "the whole file is mirrored"
OVERLAP_RES = 512          # texel-centre grid per tile on which overlaps are found (the default map size)


def signed_uv_areas(mesh: FaceMesh) -> np.ndarray:
    uv = mesh.uv
    a, b, c = uv[mesh.faces[:, 0]], uv[mesh.faces[:, 1]], uv[mesh.faces[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def uv_charts(mesh: FaceMesh) -> np.ndarray:
    """(F,) chart label: faces connected through shared render vertices (UV-continuous)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    f = mesh.faces
    n = mesh.n_vertices
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    g = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels[f[:, 0]]


def _parts(mesh: FaceMesh, faces) -> str:
    return ",".join(mesh.parts[i] for i in np.unique(mesh.face_part[np.asarray(faces, dtype=np.int64)]))


def _uv_centres(mesh: FaceMesh, faces) -> np.ndarray:
    return mesh.uv[mesh.faces[np.asarray(faces, dtype=np.int64)]].mean(axis=1)


def check_uv_present(mesh: FaceMesh) -> list[Finding]:
    if mesh.uv is None:
        return [Finding("uv.missing", "error",
                        "the mesh has no UVs (TEXCOORD_0 / vt): there is no texture space to bake "
                        "deformation maps into or to map colour with",
                        f"run `facelib-bake unwrap {mesh.source or 'MESH'} --out MESH_uv.obj` (xatlas, "
                        "one chart set per part) or unwrap it in your DCC tool",
                        count=len(mesh.faces), part=",".join(mesh.parts))]
    bad = np.nonzero(~np.isfinite(mesh.uv).all(axis=1))[0]
    if len(bad):
        faces = np.nonzero(~np.isfinite(mesh.uv[mesh.faces]).all(axis=(1, 2)))[0]
        return [Finding("uv.nan_coordinates", "error",
                        f"{len(bad)} vertices have NaN or infinite UVs",
                        "re-export the UVs, or run `facelib-bake unwrap` to make new ones",
                        count=len(bad), vertices=bad, faces=faces, part=_parts(mesh, faces))]
    return []


def check_tiles(mesh: FaceMesh) -> list[Finding]:
    """UDIM-style layouts: faces outside the unit tile, or straddling a tile border."""
    fuv = mesh.uv[mesh.faces]
    tile = np.floor(fuv.mean(axis=1)).astype(np.int64)
    lo = np.floor(fuv.min(axis=1) + 1e-9).astype(np.int64)
    hi = np.floor(fuv.max(axis=1) - 1e-9).astype(np.int64)
    straddle = (lo != hi).any(axis=1)
    outside = (tile != 0).any(axis=1) | straddle
    if not outside.any():
        return []
    desc = []
    for p, name in enumerate(mesh.parts):
        sel = mesh.face_part == p
        if not sel.any():
            continue
        tiles = np.unique(tile[sel], axis=0)
        if len(tiles) == 1 and not tiles[0].any() and not straddle[sel].any():
            continue
        desc.append(f"{name}: " + ", ".join(f"tile u{t[0]} v{t[1]}" for t in tiles[:6]))
    faces = np.nonzero(outside)[0]
    extra = f"; {int(straddle.sum())} faces straddle a tile border" if straddle.any() else ""
    all_tiles = np.unique(tile, axis=0)
    return [Finding("uv.multi_tile", "warning",
                    f"the UVs use {len(all_tiles)} tiles (UDIM-style): {'; '.join(desc)}{extra}. A deformation "
                    "map is one tile, so these UVs cannot address it",
                    "nothing needed for baking: the baker packs the deforming parts into one TEXCOORD_1 "
                    "atlas and keeps these UVs for colour; to use them directly, lay the deforming parts "
                    "out in the unit tile (or run `facelib-bake unwrap`)",
                    count=len(faces), faces=faces, uv=all_tiles.astype(float) + 0.5,
                    part=_parts(mesh, faces))]


def check_orientation(mesh: FaceMesh, is_gltf: bool) -> list[Finding]:
    """Zero-area, flipped (against their chart) and mirrored (whole chart / whole file) UVs."""
    area = signed_uv_areas(mesh)
    out = []
    zero = np.nonzero(np.abs(area) < ZERO_AREA)[0]
    if len(zero):
        out.append(Finding("uv.zero_area", "warning",
                           f"{len(zero)} UV triangles have no area in texture space: no texel belongs to them, "
                           "so their displacement comes only from neighbouring triangles and their tangent "
                           "frame is undefined",
                           "give them room in the UV layout (relax/unwrap that region), or let the baker's "
                           "TEXCOORD_1 atlas cover them",
                           count=len(zero), faces=zero, uv=_uv_centres(mesh, zero), part=_parts(mesh, zero)))
    nz = np.abs(area) >= ZERO_AREA
    neg = nz & (area < 0)
    share = neg.sum() / max(int(nz.sum()), 1)
    mirrored_file = share >= MIRRORED_CONVENTION
    if mirrored_file:
        if is_gltf and mesh.uv_convention in ("auto", "gltf"):
            msg = (f"{share:.0%} of the UV triangles are mirrored: this glTF file most likely stores its "
                   "UVs with v up (OBJ convention), ignoring the glTF spec, so read per the spec its "
                   "textures are upside down and its tangent frames have the wrong handedness")
            fix = "re-run with `--uv-convention obj` (and bake with the same option)"
        else:
            msg = (f"{share:.0%} of the UV triangles are mirrored: the UVs are flipped (u or v) relative to "
                   "the faces' winding, so textures and tangent frames come out mirrored")
            fix = ("if this is a glTF file whose UVs follow the spec, use `--uv-convention gltf`; otherwise "
                   "mirror the UV layout (or reverse the face winding) in your DCC tool")
        out.append(Finding("uv.mirrored_convention", "error", msg, fix, count=int(neg.sum()),
                           faces=np.nonzero(neg)[0], part=",".join(mesh.parts)))

    charts = uv_charts(mesh)
    chart_sum = np.bincount(charts, weights=area)
    chart_sign = np.sign(chart_sum)[charts]
    flipped = np.nonzero(nz & (np.sign(area) != chart_sign) & (chart_sign != 0))[0]
    if len(flipped):
        out.append(Finding("uv.flipped", "warning",
                           f"{len(flipped)} UV triangles are folded over (wound against the rest of their "
                           "chart): they overlap their neighbours in texture space, so the map cannot hold "
                           "both displacements, and their tangent frames flip",
                           "relax/unfold the UVs there, or let the baker's TEXCOORD_1 atlas cover them",
                           count=len(flipped), faces=flipped, uv=_uv_centres(mesh, flipped),
                           part=_parts(mesh, flipped)))
    if not mirrored_file:
        mirrored_charts = np.nonzero(chart_sum < 0)[0]
        if len(mirrored_charts):
            faces = np.nonzero(np.isin(charts, mirrored_charts) & nz)[0]
            out.append(Finding("uv.mirrored_chart", "info",
                               f"{len(mirrored_charts)} UV charts are mirrored ({len(faces)} triangles): fine "
                               "for colour and normal maps, the tangent frame stores handedness w = -1 there",
                               "nothing to do (mirror the charts if a tool of yours assumes w = +1)",
                               count=len(faces), faces=faces, uv=_uv_centres(mesh, faces[:50]),
                               part=_parts(mesh, faces)))
    return out


def overlapping_pairs(mesh: FaceMesh, res: int = OVERLAP_RES, chunk: int = 2_000_000):
    """Pairs of faces whose UV triangles share texel centres on a `res`² grid per tile.
    Returns ((P, 2) face ids, (P,) shared samples, (P, 2) uv of one shared sample)."""
    area = signed_uv_areas(mesh)
    ok = np.nonzero(np.abs(area) >= ZERO_AREA)[0]
    fuv = mesh.uv[mesh.faces[ok]] * res                     # texel units
    x0 = np.ceil(fuv[:, :, 0].min(1) - 0.5).astype(np.int64)
    x1 = np.floor(fuv[:, :, 0].max(1) - 0.5).astype(np.int64)
    y0 = np.ceil(fuv[:, :, 1].min(1) - 0.5).astype(np.int64)
    y1 = np.floor(fuv[:, :, 1].max(1) - 0.5).astype(np.int64)
    nx = np.maximum(x1 - x0 + 1, 0)
    ny = np.maximum(y1 - y0 + 1, 0)
    n = nx * ny
    # edge functions e = A·x + B·y + C per face and edge, signed so that inside is positive
    sgn = np.sign(area[ok])[:, None]
    a_, b_ = fuv, np.roll(fuv, -1, axis=1)
    # normalised by the edge length, e is the signed distance in texels; relative to each
    # face's first sample, so float32 keeps its precision on any tile
    A = -(b_[:, :, 1] - a_[:, :, 1]) * sgn
    B = (b_[:, :, 0] - a_[:, :, 0]) * sgn
    L = np.maximum(np.hypot(A, B), 1e-30)
    A, B = A / L, B / L
    C = (-(A * (a_[:, :, 0] - x0[:, None]) + B * (a_[:, :, 1] - y0[:, None]))).astype(np.float32)
    A, B = A.astype(np.float32), B.astype(np.float32)
    edges = [np.stack([A[:, e], B[:, e], C[:, e]], axis=1) for e in range(3)]   # (F, A B C) per edge: one gather
    pxs, pys, owners = [], [], []
    starts = np.concatenate([[0], np.cumsum(n)])
    i = 0
    while i < len(ok):
        j = int(np.searchsorted(starts, starts[i] + chunk, side="right")) - 1
        j = max(j, i + 1)
        cnt = n[i:j]
        f = np.repeat(np.arange(i, j), cnt)
        k = np.arange(int(cnt.sum())) - np.repeat(starts[i:j] - starts[i], cnt)
        w = np.maximum(nx[f], 1)
        lx, ly = k % w, k // w
        # strictly inside: a sample on a shared edge counts for neither triangle; each edge
        # is tested on the samples the earlier ones left (the same float32 sums)
        for e in range(3):
            cx, cy = (lx + 0.5).astype(np.float32), (ly + 0.5).astype(np.float32)
            abc = edges[e][f]
            inside = abc[:, 0] * cx + abc[:, 1] * cy + abc[:, 2] > 1e-3
            f, lx, ly = f[inside], lx[inside], ly[inside]
        pxs.append(x0[f] + lx)
        pys.append(y0[f] + ly)
        owners.append(ok[f])
        i = j
    px = np.concatenate(pxs) if pxs else np.zeros(0, np.int64)
    py = np.concatenate(pys) if pys else np.zeros(0, np.int64)
    owners = np.concatenate(owners) if owners else np.zeros(0, np.int64)
    keys = px * (1 << 32) + py
    # only texels two or more triangles cover matter: count the samples per texel on the
    # grid first and sort just theirs (stably, in (x, y) = key order: the same arrays as
    # sorting every sample)
    if len(keys) and (int(np.ptp(px)) + 1) * (int(np.ptp(py)) + 1) <= 1 << 26:
        grid = (px - px.min()) * (int(np.ptp(py)) + 1) + (py - py.min())
        shared = np.bincount(grid)[grid] > 1
        keys, owners, grid = keys[shared], owners[shared], grid[shared]
        order = np.argsort(grid, kind="stable")
    else:
        order = np.argsort(keys, kind="stable")
    keys, owners = keys[order], owners[order]
    uniq, start, counts = np.unique(keys, return_index=True, return_counts=True)
    multi = counts > 1
    if not multi.any():
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros((0, 2))
    pa, pb, pk = [], [], []
    for c in np.unique(counts[multi]):
        sel = start[counts == c]
        for a in range(c):
            for b in range(a + 1, c):
                pa.append(owners[sel + a]); pb.append(owners[sel + b]); pk.append(uniq[counts == c])
    pa, pb, pk = np.concatenate(pa), np.concatenate(pb), np.concatenate(pk)
    nf = np.int64(len(mesh.faces))
    pkey = np.minimum(pa, pb) * nf + np.maximum(pa, pb)
    ukey, first, samples = _unique_first(pkey, nf * nf)
    upairs = np.stack([ukey // nf, ukey % nf], axis=1)
    k = pk[first]
    uvpos = np.stack([(k >> 32) + 0.5, (k & 0xFFFFFFFF) + 0.5], axis=1) / res
    return upairs, samples, uvpos


def _unique_first(keys: np.ndarray, bound: int):
    """np.unique(keys, return_index=True, return_counts=True) for keys in [0, bound): one
    plain sort of key·n + position (a stable sort of 5.6 M keys on ICT cost twice as much)."""
    n = len(keys)
    if not n or int(bound) * n >= 1 << 62:
        return np.unique(keys, return_index=True, return_counts=True)
    s = np.sort(keys * np.int64(n) + np.arange(n, dtype=np.int64))
    k, pos = s // n, s % n
    start = np.r_[True, k[1:] != k[:-1]]
    return k[start], pos[start], np.diff(np.r_[np.flatnonzero(start), n])


def check_overlap(mesh: FaceMesh) -> list[Finding]:
    """One finding for triangles overlapping others of their own part (stacked or mirrored
    halves), one for overlaps between parts (e.g. eyeballs laid over the face tile)."""
    pairs, samples, uvpos = overlapping_pairs(mesh)
    if not len(pairs):
        return []
    pa, pb = mesh.face_part[pairs[:, 0]], mesh.face_part[pairs[:, 1]]
    lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
    out = []
    for within in (True, False):
        sel = (lo == hi) if within else (lo != hi)
        if not sel.any():
            continue
        faces = np.unique(pairs[sel])
        combos, inv = np.unique(np.stack([lo[sel], hi[sel]], axis=1), axis=0, return_inverse=True)
        texels = np.bincount(inv.reshape(-1), weights=samples[sel])
        order = np.argsort(-texels)
        if within:
            desc = ", ".join(f"{mesh.parts[a]} ({int(texels[k])} texels)" for k in order[:8]
                             for a, _ in [combos[k]])
            what = f"overlap other triangles of their own part: {desc}"
        else:
            desc = ", ".join(f"{mesh.parts[a]}/{mesh.parts[b]} ({int(texels[k])} texels)" for k in order[:8]
                             for a, b in [combos[k]])
            what = f"overlap triangles of other parts: {desc}" + (" …" if len(combos) > 8 else "")
        first = np.argsort(-samples[sel])
        out.append(Finding("uv.overlap", "warning",
                           f"{len(faces)} UV triangles {what} (texels counted on a {OVERLAP_RES}² grid per tile). "
                           "Fine for a colour map, but a deformation map holds one displacement per texel, so "
                           "these UVs cannot serve as deformation UVs",
                           "nothing needed for baking: the baker packs the deforming parts into a TEXCOORD_1 "
                           "atlas (xatlas) and keeps these UVs for colour; to use them directly, give each "
                           "deforming triangle its own texels",
                           count=len(faces), faces=faces, uv=uvpos[sel][first],
                           part=",".join(mesh.parts[i] for i in np.unique(combos))))
    return out
