"""`facelib-bake track import FILE --format … --out track.json` (and `track export`):
animation tracks from the formats face-capture and lip-sync tools write.

Malformed input (missing columns, unknown names, times going backwards, NaN, an empty file)
is an error naming FILE:LINE, exit 2, and nothing is written."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from ..errors import FaceLibError

FORMATS = ("arkit-csv", "rhubarb-tsv", "rhubarb-json", "visemes")


def import_file(path, fmt: str, fps: float = 60.0, head_units: str = "radians") -> dict:
    """The track of one input file (TrackFormatError with FILE:LINE when malformed)."""
    from ..track import arkit_csv, rhubarb, visemes_csv

    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise FaceLibError(f"{path}: cannot read ({e})", "input.unreadable") from e
    if fmt == "arkit-csv":
        return arkit_csv.load(path, text, fps=fps, head_units=head_units)
    if fmt == "rhubarb-tsv":
        return rhubarb.load_tsv(path, text)
    if fmt == "rhubarb-json":
        return rhubarb.load_json(path, text)
    return visemes_csv.load(path, text)


def export_doc(doc: dict, fmt: str, fps: float = 60.0, head_units: str = "radians") -> str:
    from ..track import arkit_csv, rhubarb, visemes_csv

    try:
        if fmt == "arkit-csv":
            return arkit_csv.export(doc, fps=fps, head_units=head_units)
        if fmt == "rhubarb-tsv":
            return rhubarb.export_tsv(doc)
        if fmt == "rhubarb-json":
            return rhubarb.export_json(doc)
        return visemes_csv.export(doc)
    except (StopIteration, KeyError, IndexError) as e:
        raise FaceLibError(f"this track has no channel that {fmt} can hold ({type(e).__name__}: {e})",
                           "track.export") from e


@click.group("track")
def cli():
    """Import animation tracks from capture and lip-sync formats, or export them back."""


@cli.command("import")
@click.argument("file", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", required=True, type=click.Choice(FORMATS))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="track.json to write")
@click.option("--fps", default=60.0, show_default=True, type=click.FloatRange(1, 1000),
              help="frame rate of HH:MM:SS:FF timecodes (arkit-csv)")
@click.option("--head-units", default="radians", show_default=True, type=click.Choice(["radians", "degrees"]),
              help="unit of head/eye rotation columns (arkit-csv)")
@click.option("--json", "as_json", is_flag=True, help="summary as JSON on stdout")
def import_cmd(file, fmt, out, fps, head_units, as_json):
    """Read FILE (ARKit CSV, Rhubarb TSV/JSON, 15-viseme CSV) and write a track."""
    from ..track.model import write_track

    doc = import_file(file, fmt, fps, head_units)
    write_track(doc, out)
    keys = sum(len(c["keys"]) for c in doc["channels"])
    summary = {"track": str(out), "format": fmt, "duration": doc["duration"], "keys": keys,
               "channels": [c["name"] for c in doc["channels"]]}
    if as_json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        click.echo(f"{file} ({fmt}): {keys} keys in {len(doc['channels'])} channel(s), "
                   f"{doc['duration']:.3f} s -> {out}", err=True)


@cli.command("export")
@click.argument("track", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", required=True, type=click.Choice(FORMATS))
@click.option("--out", required=True, type=click.Path(dir_okay=False))
@click.option("--fps", default=60.0, show_default=True, type=click.FloatRange(1, 1000))
@click.option("--head-units", default="radians", show_default=True, type=click.Choice(["radians", "degrees"]))
def export_cmd(track, fmt, out, fps, head_units):
    """Write TRACK (made by `track import`) back in FORMAT."""
    import os

    from ..track.model import read_track

    text = export_doc(read_track(track), fmt, fps, head_units)
    p = Path(out)
    tmp = p.with_name(f".{p.name}.tmp{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, p)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise FaceLibError(f"{out}: cannot write ({e.strerror or e})", "output.unwritable") from e
    click.echo(f"{track} -> {out} ({fmt})", err=True)
