"""`facelib-bake unwrap MESH --out OUT`: new UVs (xatlas) for a mesh with none or bad ones.

Each part (material) gets its own charts and all are packed into one atlas in the unit
tile, so the result can serve as deformation UVs. Positions are welded within each part
before unwrapping (old UV seams are forgotten). OUT is an OBJ (with `usemtl` per part and a
.mtl beside it) or, by suffix, a glb; it is written to a temporary file and renamed into
place, so a failed run leaves no half-written file.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import click
import numpy as np

from ..errors import FaceLibError

SUFFIXES = (".obj", ".glb")


def _uv_density(pos, faces, uv) -> tuple[float, float]:
    p, t = pos[faces], uv[faces]
    a3 = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum()
    a2 = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                      - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1])).sum()
    return float(a2), float(a3)


def unwrap_mesh(mesh, resolution: int = 1024, padding: int = 4, face_chart: bool = False):
    """Per part: (name, positions (M, 3), faces (F, 3), uv (M, 2) v up). With `face_chart`,
    the skin's face region becomes one seamless chart (Tutte embedding) and xatlas charts the rest
    (falling back to xatlas alone when that chart folds or overlaps itself)."""
    from ..uv.atlas import xatlas_atlas, xatlas_pack

    w, first = np.unique(mesh.weld, return_index=True)
    welded = mesh.positions[first]
    groups, names, part_ids = [], [], []
    for p, name in enumerate(mesh.parts):
        sel = mesh.face_part == p
        if sel.any():
            groups.append(np.searchsorted(w, mesh.weld[mesh.faces[sel]]))
            names.append(name)
            part_ids.append(p)

    chart = None
    if face_chart:
        from ..mesh.face_region import find_face_region
        from ..uv.face_chart import face_chart_faces, flatten_chart
        region = find_face_region(mesh)
        if region.skin_part in part_ids and region.vertex_mask.any():
            k = part_ids.index(region.skin_part)
            in_region = np.zeros(len(w), bool)
            in_region[np.searchsorted(w, mesh.weld[region.vertex_mask])] = True
            for _ in range(2):   # grow by two rings, so the chart's border lies outside the region
                in_region[groups[k][in_region[groups[k]].any(axis=1)].ravel()] = True
            fc = face_chart_faces(groups[k], in_region)
            if len(fc):
                got = flatten_chart(welded, groups[k][fc])
                if got is not None:
                    kept, cids, cfaces, cuv = got
                    chart = (k, fc[kept], (cids, cfaces, cuv))
    if chart is None:
        results = xatlas_atlas(welded, groups, resolution=resolution, padding=padding)
        return [(name, welded[vmap], faces, uv) for name, (vmap, faces, uv) in zip(names, results)]

    k, fc, (cids, cfaces, cuv) = chart
    rest = [g if i != k else np.delete(g, fc, axis=0) for i, g in enumerate(groups)]
    live = [i for i, g in enumerate(rest) if len(g)]
    stage1 = dict(zip(live, xatlas_atlas(welded, [rest[i] for i in live], resolution=resolution, padding=padding)))
    # give the face chart the texel density xatlas chose for the rest
    a2 = a3 = 0.0
    for vmap, faces, uv in stage1.values():
        x2, x3 = _uv_density(welded[vmap], faces, uv)
        a2, a3 = a2 + x2, a3 + x3
    c2, c3 = _uv_density(welded[cids], cfaces, cuv)
    scale = np.sqrt((a2 / a3) / (c2 / c3)) if a2 > 0 and c2 > 0 else 1.0 / max(float(cuv.max()), 1e-12)
    meshes = []
    for i in range(len(groups)):
        vmaps, faces, uvs, off = [], [], [], 0
        if i in stage1:
            vmap, f, uv = stage1[i]
            vmaps.append(vmap); faces.append(f); uvs.append(uv); off = len(vmap)
        if i == k:
            vmaps.append(cids); faces.append(cfaces + off); uvs.append(cuv * scale)
        meshes.append((np.concatenate(vmaps), np.concatenate(faces), np.concatenate(uvs)))
    packed = xatlas_pack([(welded[vm], f, uv) for vm, f, uv in meshes], resolution=resolution, padding=padding)
    out = [(names[i], welded[meshes[i][0][vm2]], f2, uv2) for i, (vm2, f2, uv2) in enumerate(packed)]
    if _self_overlaps(out, resolution):
        # a conformal map's free border can cross itself: then xatlas alone
        return unwrap_mesh(mesh, resolution, padding, face_chart=False)
    return out


def _self_overlaps(parts, resolution: int) -> bool:
    from ..mesh.load import FaceMesh
    from ..uv.overlap import overlapping_pairs
    sizes = np.cumsum([0] + [len(p[1]) for p in parts])
    probe = FaceMesh(positions=np.concatenate([p[1] for p in parts]),
                     faces=np.concatenate([p[2] + sizes[i] for i, p in enumerate(parts)]),
                     uv=np.concatenate([p[3] for p in parts]), face_part=np.zeros(int(sum(len(p[2]) for p in parts)), np.int32),
                     parts=["all"], weld=np.arange(int(sizes[-1])))
    return len(overlapping_pairs(probe, res=resolution)[0]) > 0


def _write_obj(parts, out: Path, tmp: Path) -> None:
    mtl = out.with_suffix(".mtl")
    lines = [f"# facelib-bake unwrap: xatlas charts per part, one atlas", f"mtllib {mtl.name}"]
    off = 0
    for name, pos, faces, uv in parts:
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in pos]
        lines += [f"vt {u:.9g} {v:.9g}" for u, v in uv]
    for name, pos, faces, uv in parts:
        lines.append(f"o {name}")
        lines.append(f"usemtl {name}")
        f = faces + off + 1
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f]
        off += len(pos)
    tmp.write_text("\n".join(lines) + "\n")
    mtl_tmp = mtl.with_name(mtl.name + ".tmp")
    mtl_tmp.write_text("".join(f"newmtl {name}\nKd 0.8 0.8 0.8\n\n" for name, *_ in parts))
    os.replace(mtl_tmp, mtl)


def _write_glb(parts, tmp: Path) -> None:
    import trimesh
    from trimesh.visual.material import PBRMaterial
    from trimesh.visual.texture import TextureVisuals

    scene = trimesh.Scene()
    for name, pos, faces, uv in parts:
        # trimesh converts our v-up UVs to glTF's v-down on export
        visual = TextureVisuals(uv=uv, material=PBRMaterial(name=name))
        scene.add_geometry(trimesh.Trimesh(pos, faces, visual=visual, process=False), geom_name=name, node_name=name)
    tmp.write_bytes(scene.export(file_type="glb"))


def run_unwrap(mesh_path: str, out: str, resolution: int, padding: int, uv_convention: str,
               face_chart: bool = False) -> int:
    from ..mesh.load import load_mesh

    out_p = Path(out)
    if out_p.suffix.lower() not in SUFFIXES:
        raise FaceLibError(f"--out {out}: give a .obj or .glb file", "usage")
    if not out_p.parent.is_dir():
        raise FaceLibError(f"--out {out}: folder {out_p.parent} does not exist", "usage")
    if not (64 <= resolution <= 16384) or not (0 <= padding <= 64):
        raise FaceLibError("--resolution must be 64..16384 and --padding 0..64", "usage")
    mesh = load_mesh(mesh_path, uv_convention=uv_convention)
    if not np.isfinite(mesh.positions[mesh.faces]).all():
        raise FaceLibError(f"{mesh_path}: NaN/Inf coordinates; fix them first (see `facelib-bake validate`)",
                           "mesh.nan_coordinates")
    parts = unwrap_mesh(mesh, resolution, padding, face_chart=face_chart)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{out_p.name}.", suffix=".tmp", dir=str(out_p.parent))
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        if out_p.suffix.lower() == ".glb":
            _write_glb(parts, tmp)
        else:
            _write_obj(parts, out_p, tmp)
        os.replace(tmp, out_p)
    finally:
        if tmp.exists():
            tmp.unlink()
    n_v = sum(len(p[1]) for p in parts)
    n_f = sum(len(p[2]) for p in parts)
    print(f"unwrap: wrote {out_p} ({len(parts)} parts, {n_v} vertices, {n_f} triangles, "
          f"atlas {resolution}² with {padding} texels padding)", file=sys.stderr)
    return 0


@click.command("unwrap")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="output mesh: .obj (with .mtl) or .glb")
@click.option("--resolution", type=int, default=1024, show_default=True,
              help="atlas resolution xatlas packs for (charts get padding at this size)")
@click.option("--padding", type=int, default=4, show_default=True, help="texels between charts")
@click.option("--uv-convention", type=click.Choice(["auto", "gltf", "obj"]), default="auto", show_default=True,
              help="how the input stores v (only matters for reading it)")
@click.option("--face-chart/--no-face-chart", default=False, show_default=True,
              help="flatten the face region as one seamless chart (Tutte embedding, eye/mouth slits opened) "
                   "and let xatlas chart the rest; falls back to xatlas alone if that overlaps")
def cli(mesh, out, resolution, padding, uv_convention, face_chart):
    """Make new UVs for MESH with xatlas: charts per part, packed into one atlas; write OUT."""
    return run_unwrap(mesh, out, resolution, padding, uv_convention, face_chart)
