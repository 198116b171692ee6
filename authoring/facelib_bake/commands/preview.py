"""`facelib-bake preview PACKAGE --out sheet.png`: a contact sheet of every map and expression."""
from __future__ import annotations

import os
from pathlib import Path

import click

from ..errors import EXIT_FINDINGS, EXIT_OK, FaceLibError


@click.command("preview")
@click.argument("package", type=click.Path())
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="PNG file to write")
@click.option("--panel", default=112, show_default=True, type=click.IntRange(32, 1024),
              help="size of one panel in pixels (each tile has 2x2 panels)")
@click.option("--columns", default=6, show_default=True, type=click.IntRange(1, 64), help="tiles per row")
@click.option("--no-expressions", is_flag=True, help="show the maps only")
def cli(package, out, panel, columns, no_expressions):
    """Write a contact sheet PNG of PACKAGE: every deformation map (tangent-space d_T, d_B,
    d_N on a diverging scale around 0, and its weight A) and every expression of
    expressions.json composed as the runtime does (E = Σ a_i·A_i·D_i), each labelled with
    its name and largest displacement."""
    from ..package.exr import read_map
    from ..package.read import MANIFEST, open_package, read_json, resolve_inside
    from ..preview import contact_sheet, package_tiles

    root = open_package(package)
    manifest, why = read_json(root / MANIFEST)
    if why or not isinstance(manifest, dict):
        raise FaceLibError(f"{root / MANIFEST}: {why or 'not a JSON object'}", "input.unreadable")
    expressions = None
    if not no_expressions and isinstance(manifest.get("expressions"), str):
        p, escape, missing = resolve_inside(root, manifest["expressions"])
        if p is not None and not escape and not missing:
            expressions, _ = read_json(p)

    def safe_read(path):
        rel = os.path.relpath(path, root)
        p, escape, missing = resolve_inside(root, rel)
        if escape or missing:
            raise FaceLibError(escape or missing, "pkg.path_escape" if escape else "pkg.missing_file")
        return read_map(p)

    maps, exprs, errors = package_tiles(root, manifest, expressions, safe_read)
    sections = [("maps", maps)] + ([] if no_expressions else [("expressions", exprs)])
    res = manifest.get("map_resolution", ["?", "?"])
    info = (f"{len(maps)} maps at {res[0]}x{res[1]} ({manifest.get('map_precision', '?')}), {len(exprs)} expressions; "
            f"units {manifest.get('units', '?')}; tangent-space displacement A·RGB as d_T, d_B, d_N, each tile on its own ±max; "
            "all panels show the same texel box around every defined texel")
    sheet = contact_sheet(sections, f"{manifest.get('name', root.name)}: facelib-bake preview", info, panel, columns)
    out_p = Path(out)
    tmp = out_p.with_name(f".{out_p.name}.tmp.png")
    try:
        out_p.parent.mkdir(parents=True, exist_ok=True)
        sheet.save(tmp)
        os.replace(tmp, out_p)
    except OSError as e:
        raise FaceLibError(f"{out}: cannot write ({e.strerror or e})", "output.unwritable") from e
    for e in errors:
        click.echo(f"error: {e}", err=True)
    click.echo(f"wrote {out}: {len(maps)} maps, {len(exprs)} expressions, {sheet.size[0]}x{sheet.size[1]} px", err=True)
    return EXIT_FINDINGS if errors else EXIT_OK
