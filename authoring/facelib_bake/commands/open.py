"""`facelib-bake open MESH --out OUT.obj`: cut a sealed mouth (and lids) open along the landmarks.

Scanned heads often come with the lips (and eyes) sealed: the jaw then stretches one sheet
of skin. This writes OUT.obj (+ .mtl and the colour texture beside it) with the lips cut
apart along the inner lip line from the landmarks (mesh/open_lips.py); `validate`'s
face.no_mouth_hole is then gone, the jaw parts the lips and the library's teeth and
cavity show. Positions of every other vertex are unchanged, so a landmark file of
positions still fits."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ..errors import EXIT_OK, FaceLibError


def write_obj(mesh, out: Path, texture: Path | None) -> None:
    """Render vertices 1:1 as v/vt, one usemtl group per part (OBJ convention: v up)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    mtl = out.with_suffix(".mtl")
    tmp = out.with_suffix(".obj.tmp")
    with open(tmp, "w") as fh:
        fh.write(f"# facelib-bake open from {Path(mesh.source).name}\nmtllib {mtl.name}\n")
        for p in mesh.positions:
            fh.write(f"v {p[0]:.7g} {p[1]:.7g} {p[2]:.7g}\n")
        if mesh.uv is not None:
            for t in mesh.uv:
                fh.write(f"vt {t[0]:.7g} {t[1]:.7g}\n")
        for pi, part in enumerate(mesh.parts):
            fh.write(f"usemtl {part}\n")
            for f in mesh.faces[mesh.face_part == pi] + 1:
                fh.write("f " + " ".join(f"{i}/{i}" if mesh.uv is not None else f"{i}" for i in f) + "\n")
    with open(mtl, "w") as fh:
        for part in mesh.parts:
            fh.write(f"newmtl {part}\nKd 1 1 1\n" + (f"map_Kd {texture.name}\n" if texture else "") + "\n")
    tmp.replace(out)


def _colour_texture(mesh, mesh_path: Path, out: Path) -> Path | None:
    """The mesh's colour texture next to OUT (copied from its file, or the glb's embedded image)."""
    from PIL import Image
    src = next((t for t in mesh.textures.values() if t), None)
    dst = out.with_name(out.stem + "_color.png")
    try:
        if src:
            Image.open(src).convert("RGB").save(dst)
            return dst
        import trimesh
        scene = trimesh.load(str(mesh_path), process=False)
        geoms = scene.geometry.values() if isinstance(scene, trimesh.Scene) else [scene]
        for g in geoms:
            img = getattr(getattr(g.visual, "material", None), "baseColorTexture", None) or \
                getattr(getattr(g.visual, "material", None), "image", None)
            if img is not None:
                img.convert("RGB").save(dst)
                return dst
    except Exception:   # a texture we cannot read is not a reason to lose the cut
        return None
    return None


@click.command("open")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option("--out", "-o", required=True, type=click.Path(dir_okay=False), help="OUT.obj to write")
@click.option("--landmarks", "landmarks_file", type=click.Path(dir_okay=False),
              help="68 iBUG landmarks (JSON: vertex indices or positions); default: found from the openings")
@click.option("--eyes", is_flag=True, help="also cut the lid margins (36-39, 42-45) open")
@click.option("--no-mouth", is_flag=True, help="leave the mouth closed")
@click.option("--gap", default=0.015, show_default=True, type=click.FloatRange(0.001, 0.2),
              help="how far the lips part at rest, x the mouth's width (so the cut stays a cut)")
@click.option("--uv-convention", default="auto", show_default=True, type=click.Choice(["auto", "gltf", "obj"]))
@click.option("--texture", type=click.Path(dir_okay=False, exists=True),
              help="colour map for OUT.mtl (default: the mesh's own, when it names or embeds one)")
@click.option("--json", "as_json", is_flag=True, help="summary as JSON on stdout")
def cli(mesh, out, landmarks_file, eyes, no_mouth, gap, uv_convention, texture, as_json):
    """Cut a sealed mouth (and with --eyes the lids) open along the landmarks' lip line."""
    from ..mesh.face_region import check_holes, find_face_region
    from ..mesh.load import load_mesh
    from ..mesh.open_lips import open_mesh
    from ..muscles.landmarks import read_landmarks

    mesh_path, out = Path(mesh), Path(out)
    if out.suffix.lower() != ".obj":
        raise FaceLibError(f"{out}: open writes an OBJ (OUT.obj)", "usage")
    fm = load_mesh(mesh_path, uv_convention=uv_convention)
    if landmarks_file:
        lm = read_landmarks(landmarks_file, fm)
    else:
        from ..muscles.landmarks import find_landmarks
        lm = find_landmarks(fm)
    opened, notes = open_mesh(fm, lm, mouth=not no_mouth, eyes=eyes, gap_fraction=gap)
    if texture:
        from PIL import Image
        tex = out.with_name(out.stem + "_color.png")
        Image.open(texture).convert("RGB").save(tex)
    else:
        tex = _colour_texture(fm, mesh_path, out)
    write_obj(opened, out, tex)
    region = find_face_region(opened)
    left = [f.code for f in check_holes(opened, region) if f.severity != "info"]
    summary = {"out": str(out), "notes": notes, "texture": str(tex) if tex else None,
               "mouth_opening": region.mouth is not None, "eye_openings": len(region.eyes), "findings": left}
    if as_json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for n in notes:
            click.echo(n, err=True)
        click.echo(f"wrote {out}" + (f" (+ {out.with_suffix('.mtl').name}, {tex.name})" if tex else "")
                   + f"; mouth opening {'found' if region.mouth is not None else 'NOT found'}", err=True)
    return EXIT_OK
