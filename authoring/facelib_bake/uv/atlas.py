"""A thin wrapper around xatlas: charts and packing for meshes whose UVs cannot serve.

Each entry of `groups` (e.g. one per material part) is added to xatlas as its own mesh, so
no chart ever spans two parts, and all charts are packed into one atlas. The UVs come back
in our convention (u right, v up, [0, 1]) with every chart's winding matching its 3D
triangles (xatlas's 90° chart rotation is a transpose, i.e. a mirror, so it is off; the
few charts still mirrored are reflected back), which is what
`validate` asks of deformation UVs.
"""
from __future__ import annotations

import numpy as np

from ..errors import FaceLibError


def _signed_areas(uv: np.ndarray, faces: np.ndarray) -> np.ndarray:
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1]))


def _unmirror_charts(uv: np.ndarray, faces: np.ndarray, charts: list[np.ndarray], resolution: int) -> None:
    """A few xatlas charts come out mirrored (negative UV winding; its planar bases). Reflect
    each in u about its own bounding box, in place, so every UV triangle keeps the
    orientation of its 3D triangle; undo a reflection that would overlap another chart."""
    from ..mesh.load import FaceMesh
    from .overlap import overlapping_pairs

    area = _signed_areas(uv, faces)
    flipped = []
    for k, cf in enumerate(charts):
        if len(cf) == 0 or area[cf].sum() >= 0:
            continue
        vids = np.unique(faces[cf])   # charts share no vertices: xatlas splits them at seams
        lo, hi = uv[vids, 0].min(), uv[vids, 0].max()
        uv[vids, 0] = lo + hi - uv[vids, 0]
        flipped.append((k, vids, lo, hi))
    if not flipped:
        return
    probe = FaceMesh(positions=np.zeros((len(uv), 3)), faces=faces, uv=uv,
                     face_part=np.zeros(len(faces), np.int32), parts=["atlas"], weld=np.arange(len(uv)))
    pairs, _, _ = overlapping_pairs(probe, res=resolution)
    if len(pairs):
        chart_of = np.empty(len(faces), np.int64)
        for k, cf in enumerate(charts):
            chart_of[cf] = k
        bad = set(chart_of[pairs.ravel()].tolist())
        for k, vids, lo, hi in flipped:
            if k in bad:
                uv[vids, 0] = lo + hi - uv[vids, 0]


def xatlas_atlas(positions: np.ndarray, groups: list[np.ndarray], resolution: int = 1024,
                 padding: int = 4) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Charts for each face group of one mesh, packed into one atlas.

    positions (N, 3); groups: list of (F_i, 3) triangle index arrays into `positions`.
    Returns, per group, (vmapping (M_i,) index into `positions`, faces (F_i, 3) into the
    group's new vertices, uv (M_i, 2) float64 in [0, 1], v up)."""
    import xatlas

    positions = np.asarray(positions, dtype=np.float64)
    if not np.isfinite(positions).all():
        raise FaceLibError("cannot unwrap: the mesh has NaN/Inf coordinates", "mesh.nan_coordinates")
    atlas = xatlas.Atlas()
    used = []
    for faces in groups:
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        ids, local = np.unique(faces, return_inverse=True)
        used.append(ids)
        atlas.add_mesh(positions[ids].astype(np.float32), local.reshape(-1, 3).astype(np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution = int(resolution)
    pack.padding = int(padding)
    pack.bilinear = True        # leave room so bilinear sampling at a border stays in its chart
    pack.bruteForce = False
    # xatlas "rotates" a chart by 90° by transposing it, which mirrors it; real rotations
    # (to the chart's best-fit axis) keep its orientation.
    pack.rotate_charts = False
    pack.rotate_charts_to_axis = True
    try:
        atlas.generate(xatlas.ChartOptions(), pack)
    except Exception as e:  # xatlas reports bad input as RuntimeError
        raise FaceLibError(f"xatlas could not unwrap the mesh: {e}", "uv.unwrap_failed") from e
    return _collect(atlas, used, resolution)


def xatlas_charts(positions: np.ndarray, faces: np.ndarray, resolution: int = 1024,
                  padding: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One mesh, one atlas: (vmapping (M,) into `positions`, faces (F, 3) into the new
    vertices, uv (M, 2) float64 in [0, 1], v up, winding kept)."""
    return xatlas_atlas(positions, [faces], resolution, padding)[0]


def xatlas_pack(meshes: list[tuple[np.ndarray, np.ndarray, np.ndarray]], resolution: int = 1024,
                padding: int = 4) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Pack ready-made charts into one atlas, keeping each chart's shape (xatlas with the
    input UVs as its charts). meshes: per group (positions (M, 3), faces (F, 3), uv (M, 2)),
    each UV island one chart. Returns per group (vmapping into that group's vertices,
    faces, uv in [0, 1], v up)."""
    import xatlas

    atlas = xatlas.Atlas()
    for pos, faces, uv in meshes:
        atlas.add_mesh(np.asarray(pos, np.float32), np.asarray(faces, np.uint32).reshape(-1, 3), None,
                       np.asarray(uv, np.float32))
    chart = xatlas.ChartOptions()
    chart.use_input_mesh_uvs = True
    pack = xatlas.PackOptions()
    pack.resolution, pack.padding = int(resolution), int(padding)
    pack.bilinear, pack.rotate_charts, pack.rotate_charts_to_axis = True, False, False
    try:
        atlas.generate(chart, pack)
    except Exception as e:
        raise FaceLibError(f"xatlas could not pack the charts: {e}", "uv.unwrap_failed") from e
    return _collect(atlas, [None] * len(meshes), resolution)


def _collect(atlas, used, resolution):
    """Per mesh of a generated xatlas.Atlas: (vmapping — through used[i] when given —, faces,
    uv), with mirrored charts un-mirrored over the whole atlas at once, so overlaps between
    groups are seen too."""
    if atlas.atlas_count != 1:
        raise FaceLibError(f"xatlas packed the charts into {atlas.atlas_count} atlases at {resolution}²; "
                           "use a larger resolution", "uv.unwrap_failed")
    out, charts, off = [], [], 0
    for i, ids in enumerate(used):
        vmap, idx, uv = atlas[i]
        vmap = np.asarray(vmap, dtype=np.int64)
        idx = np.asarray(idx, dtype=np.int64).reshape(-1, 3)
        out.append((vmap if ids is None else ids[vmap], idx, np.asarray(uv, dtype=np.float64)))
        charts += [np.asarray(atlas.get_mesh_chart(i, k).faces, dtype=np.int64) + off
                   for k in range(atlas.get_mesh_chart_count(i))]
        off += len(idx)
    sizes = np.cumsum([0] + [len(o[2]) for o in out])
    all_uv = np.concatenate([o[2] for o in out])
    all_faces = np.concatenate([o[1] + sizes[i] for i, o in enumerate(out)])
    _unmirror_charts(all_uv, all_faces, charts, resolution)
    return [(vm, idx, all_uv[sizes[i]:sizes[i + 1]]) for i, (vm, idx, _) in enumerate(out)]
