"""`facelib-bake validate MESH`: check a face mesh before baking.

Human findings on stderr, `--json` (schemas/report.schema.json) on stdout; exit 0 when no
finding is an error, 1 when one is, 2 when the file cannot be read as a mesh.
"""
from __future__ import annotations

import sys
from pathlib import Path

import click

from ..errors import FaceLibError


def check_truncated_obj(path: Path) -> None:
    """trimesh silently drops an incomplete last line; an OBJ cut off mid-record is an error."""
    if path.suffix.lower() != ".obj":
        return
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - 4096))
        tail = fh.read()
    if not tail or tail.endswith(b"\n"):
        return
    last = tail.rsplit(b"\n", 1)[-1].decode("utf-8", "replace").split()
    need = {"v": 4, "vt": 3, "vn": 4, "f": 4}
    if last and last[0] in need and len(last) < need[last[0]]:
        raise FaceLibError(f"{path}: the file looks truncated (its last line {' '.join(last)!r} is incomplete)",
                           "input.truncated")


def run_validate(mesh_path: str, map_size: int | None, as_json: bool, uv_convention: str,
                 blendshapes: tuple[str, ...] = ()) -> int:
    from ..mesh.findings import validate_mesh
    from ..mesh.load import load_mesh

    if map_size is not None and not (2 <= map_size <= 16384):
        raise FaceLibError(f"--map-size {map_size}: give a size between 2 and 16384 texels", "usage")
    path = Path(mesh_path)
    mesh = load_mesh(path, uv_convention=uv_convention)
    check_truncated_obj(path)
    displacements = None
    if blendshapes:
        if map_size is None:
            raise FaceLibError("--blendshapes measures texel conflicts: give --map-size too", "usage")
        from .bake import load_blendshapes     # the baker's own target loading: same files, same errors
        displacements = {name: d for name, d, _ in load_blendshapes(blendshapes, path, mesh)}
    findings = validate_mesh(mesh, map_size=map_size, displacements=displacements)
    findings.print_human(f"validate {path.name}", sys.stderr)
    if as_json:
        findings.dump_json({"version": 1, "tool": "facelib-bake validate", "input": str(path)})
    return findings.exit_code()


@click.command("validate")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option("--map-size", type=int, default=None,
              help="check texel density for deformation maps of this size (uv.texel_conflict)")
@click.option("--blendshapes", "-b", multiple=True,
              help="targets as for bake (OBJ files, a directory of them but MESH, a glb with morph targets): "
                   "texel conflicts are then measured on their motion")
@click.option("--json", "as_json", is_flag=True, help="write the findings as JSON to stdout")
@click.option("--uv-convention", type=click.Choice(["auto", "gltf", "obj"]), default="auto", show_default=True,
              help="how the file stores v: auto = per its format; obj = v up even in a glTF file")
def cli(mesh, map_size, blendshapes, as_json, uv_convention):
    """Check MESH (any format trimesh reads) for problems that break a bake: UVs, topology,
    eye/mouth openings, texel density. Exit 0 = no errors, 1 = errors, 2 = unreadable."""
    return run_validate(mesh, map_size, as_json, uv_convention, blendshapes)
