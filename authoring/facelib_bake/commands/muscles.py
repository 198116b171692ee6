"""`facelib-bake muscles MESH --out muscles.json`: place the FACS muscle template on a face.

Landmarks come from --landmarks FILE (68 iBUG points as vertex indices or positions) or are
found from the eye and mouth holes; the rig is checked (schema, every zone covers a vertex)
before anything is written, and written atomically.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import click

from ..errors import FaceLibError
from ..package.schema import schema_errors


PART_ROLES = ("skin", "jaw")


def parse_parts(items) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for item in items:
        role, sep, names = item.partition("=")
        if not sep or role not in PART_ROLES or not names.strip(","):
            raise FaceLibError(f"--parts {item!r}: write ROLE=NAME[,NAME] with ROLE one of {', '.join(PART_ROLES)}",
                               "usage")
        out.setdefault(role, []).extend(n for n in names.split(",") if n)
    return out


@click.command("muscles")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="where to write the placed rig (muscles.json)")
@click.option("--landmarks", "landmarks", type=click.Path(dir_okay=False),
              help="JSON: the 68 iBUG landmarks as vertex indices (0-based OBJ `v` order) or [x, y, z] positions (null = not given)")
@click.option("--picture", type=click.Path(dir_okay=False), help="also draw the placement in texture space (PNG)")
@click.option("--color", type=click.Path(dir_okay=False, exists=True),
              help="colour map to draw the picture over (default: the mesh's own, else its UV layout)")
@click.option("--template", type=click.Path(dir_okay=False), help="muscle template (default: the built-in FACS template)")
@click.option("--uv-convention", type=click.Choice(["auto", "gltf", "obj"]), default="auto", show_default=True,
              help="'obj' for glTF files whose UVs already have v up (see validate)")
@click.option("--parts", "parts", multiple=True, metavar="ROLE=NAME[,NAME]",
              help="name the mesh's parts by role when their names do not say it: skin=... (the parts the "
                   "muscles move), jaw=... (teeth, gums, tongue: carried rigidly by the jaw); repeatable")
@click.option("--json", "as_json", is_flag=True, help="machine-readable summary on stdout")
def cli(mesh, out, landmarks, picture, color, template, uv_convention, parts, as_json):
    """Find landmarks, fit the FACS muscle template, write the placed rig (and a picture)."""
    from ..mesh.load import load_mesh
    from ..muscles.fields import muscle_fields, rig_skin
    from ..muscles.landmarks import find_landmarks, read_landmarks
    from ..muscles.place import place
    from ..muscles.template import load_template

    tpl = load_template(template)
    m = load_mesh(mesh, uv_convention=uv_convention)
    if landmarks:
        lm, source = read_landmarks(landmarks, m), f"file {Path(landmarks).name}"
    else:
        lm, source = find_landmarks(m), "automatic (eye and mouth holes)"
    rig = place(m, tpl, lm, source, parts=parse_parts(parts))
    errs = schema_errors(rig, "muscles")
    if errs:   # a bug, not the user's fault; still never write a bad file
        raise FaceLibError("placed rig fails schemas/muscles.schema.json: " + "; ".join(errs[:3]), "muscles.internal")
    skin = rig_skin(m, rig)
    fields = muscle_fields(skin, rig)      # raises for a muscle whose zone covers no vertex
    if picture:
        from ..muscles.picture import draw_placement
        draw_placement(skin, rig, fields, picture, color=color)
    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(rig, indent=1))
    tmp.replace(out)
    summary = {"out": str(out), "muscles": len(rig["muscles"]), "landmarks": source, "landmark_count": len(lm),
               "iod": rig["frame"]["iod"], "skin_parts": rig["skin_parts"], "jaw_parts": rig["jaw_parts"],
               "jaw_pieces_found": int(skin.is_rigid.sum()) if not rig["jaw_parts"] else 0, "picture": picture,
               "moved_vertices": {n: int((abs(f).sum(1) > 0).sum()) for n, f in fields.items()}}
    if as_json:
        click.echo(json.dumps(summary, indent=1))
    else:
        click.echo(f"placed {summary['muscles']} muscles on {mesh} (landmarks: {source}, IOD {summary['iod']:.4g} model units)"
                   f" -> {out}" + (f", picture {picture}" if picture else ""), err=True)
    return 0
