"""Deformation UVs: can TEXCOORD_0 address the maps, and if not, a TEXCOORD_1 atlas.

The artist's UVs serve only when, over the deforming triangles, they lie in one tile,
no two triangles overlap, none has zero UV area and no two vertices that move differently
share a bilinear footprint (DESIGN.md §2). Real meshes fail this (ICT-FaceKit: UDIM tiles,
eyeballs on the face tile, mirrored teeth, eyelid slits one texel wide), so the deforming
parts are then charted and packed by xatlas into a dedicated atlas (TEXCOORD_1), one part
per group so no chart spans two materials, with padding so bilinear footprints of
different charts never meet. xatlas splits vertices at its chart seams, so the result is
a new vertex list `vmap` into the mesh's render vertices; every per-vertex array of the
package (positions, frames, TEXCOORD_0, displacements) is the mesh's indexed by `vmap`.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..raster import bilinear_weights, coverage_count


@dataclass
class DeformUV:
    attribute: str                 # "TEXCOORD_0" or "TEXCOORD_1"
    vmap: np.ndarray               # (M,) index into the mesh's render vertices
    faces: np.ndarray              # (F, 3) triangles over the M vertices, the mesh's face order
    uv: np.ndarray                 # (M, 2) deformation UV, v up
    deform: np.ndarray             # (M,) bool: the maps move this vertex
    reason: str                    # why this attribute, for report.json
    problems: list[str] = field(default_factory=list)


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
                   force_atlas: bool = False, padding: int = 4) -> DeformUV:
    """Pick or build the deformation UVs for the faces of `deform_parts`.

    disp: (S, N, 3) displacements of the shapes to bake (for the texel-conflict check)."""
    dfaces = mesh.part_faces(deform_parts)
    deform_v = np.zeros(mesh.n_vertices, bool)
    deform_v[mesh.faces[dfaces].ravel()] = True
    problems = [] if force_atlas else artist_uv_problems(mesh, dfaces, size, disp)
    if not force_atlas and not problems:
        return DeformUV("TEXCOORD_0", np.arange(mesh.n_vertices), mesh.faces.copy(), mesh.uv.copy(), deform_v,
                        "the artist's UVs (TEXCOORD_0) are valid deformation UVs over the deforming parts")
    if force_atlas:
        problems = ["an atlas was asked for"]
    from .atlas import xatlas_atlas

    groups, group_faces, scales = _atlas_groups(mesh, deform_parts, disp)
    # xatlas gives every group the same texels per unit of 3D length; scaling a group's
    # copy of the positions gives it proportionally more texels (the layout is scale-free)
    pos_parts, face_parts, origin, off = [], [], [], 0
    for fi, sc in zip(group_faces, scales):
        ids, local = np.unique(mesh.faces[fi], return_inverse=True)
        p = mesh.positions[ids]
        c = p.mean(0)
        pos_parts.append(c + (p - c) * sc)
        face_parts.append(local.reshape(-1, 3) + off)
        origin.append(ids)
        off += len(ids)
    origin = np.concatenate(origin) if origin else np.zeros(0, np.int64)
    packed = xatlas_atlas(np.concatenate(pos_parts), face_parts, resolution=max(size), padding=padding)
    vmap_parts, uv_parts, new_faces = [], [], mesh.faces.copy()
    offset = 0
    for fi, (vm, idx, uv) in zip(group_faces, packed):
        vmap_parts.append(origin[vm])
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
    up = [f"{n} x{sc:.1f}" for n, sc in zip(groups, scales) if sc > 1.01]
    reason = ("the artist's UVs cannot serve: " + "; ".join(problems) +
              f". The moving faces of the deforming parts ({', '.join(deform_parts)}) are packed into a TEXCOORD_1 atlas "
              f"(xatlas, one group per part, {len(groups)} groups, padding {padding} texels"
              + (", groups with finer moving detail given more texels: " + ", ".join(up) if up else "")
              + "); the other faces are static (_DEFORM = 0); TEXCOORD_0 is kept for colour and normal maps")
    return DeformUV("TEXCOORD_1", vmap, new_faces, uv_all, deform, reason, problems)


def _atlas_groups(mesh, deform_parts, disp, threshold: float = 1e-6, max_scale: float = 6.0):
    """Face groups for the atlas: per deforming part, the faces that touch a moving vertex
    (static faces need no texels). Each group gets a scale so its fine moving detail (the
    10th-percentile edge among faces that move noticeably) is as many texels long as the
    main part's: an iris's pupil ring is 20× finer than the cheeks."""
    if disp is not None:
        mag = np.linalg.norm(disp, axis=2)                          # (S, N)
        moving = (mag > threshold).any(0)
        strong = (mag > 1e-2 * mag.max(1, keepdims=True)).any(0)   # visibly moving in some shape
    else:
        moving = strong = np.ones(mesh.n_vertices, bool)
    names, faces, fine = [], [], []
    for name in deform_parts:
        fi = mesh.part_faces([name])
        fi = fi[moving[mesh.faces[fi]].any(1)] if disp is not None else fi
        if not len(fi):
            continue
        f = mesh.faces[fi]
        fs = f[strong[f].any(1)]
        fs = fs if len(fs) else f
        e = np.linalg.norm(mesh.positions[fs[:, [1, 2, 0]]] - mesh.positions[fs], axis=2).ravel()
        names.append(name)
        faces.append(fi)
        fine.append(max(float(np.percentile(e, 10)), 1e-12))
    if not faces:
        return names, faces, []
    areas = [float(np.linalg.norm(np.cross(*(mesh.positions[mesh.faces[fi][:, k]] - mesh.positions[mesh.faces[fi][:, 0]]
                                              for k in (1, 2))), axis=1).sum()) for fi in faces]
    ref = fine[int(np.argmax(areas))]
    scales = [float(np.clip(ref / f, 1.0, max_scale)) for f in fine]
    return names, faces, scales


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
