"""`facelib-bake demo-face --out DIR`: write the built-in default face (no download)."""
from __future__ import annotations

import json
import sys
import time

import click

from ..errors import EXIT_OK, FaceLibError


@click.command("demo-face")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False), help="directory to write neutral.obj, color.png, targets/")
@click.option("--color-size", default=512, show_default=True, type=click.IntRange(64, 4096), help="colour map size in texels")
@click.option("--json", "as_json", is_flag=True, help="print what was written as JSON on stdout")
def cli(out, color_size, as_json):
    """Generate the default face: a procedural head with eye and mouth holes, one UV chart
    over the face, a skin colour map and its blend shapes (jawOpen, mouthSmile_L/R,
    browInnerUp, eyeBlink_L/R) as OBJ targets with the neutral's topology."""
    from ..demo_face import write_face

    t0 = time.perf_counter()
    try:
        info = write_face(out, color_size=color_size)
    except OSError as e:
        raise FaceLibError(f"{out}: cannot write ({e.strerror or e})", "output.unwritable") from e
    info["seconds"] = round(time.perf_counter() - t0, 2)
    if as_json:
        json.dump(info, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        click.echo(f"default face: {info['vertices']} vertices, {info['triangles']} triangles, "
                   f"{len(info['targets'])} blend shapes -> {out} ({info['seconds']} s)", err=True)
    return EXIT_OK
