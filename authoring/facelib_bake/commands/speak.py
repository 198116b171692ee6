"""`facelib-bake speak PACKAGE "text" --out track.json --wav speech.wav`: a talking-head
track for PACKAGE from text.

espeak-ng speaks the text (phonemes with their times, and the audio); each phoneme's viseme
comes from the package's viseme library (expressions.json `viseme_XX.jaw` / `.lips`, written
by the bake) or from `--visemes FILE.json`; coarticulation (speech/coarticulation.py) makes
the jaw and lip channels; the ambient expression, brow raises on stressed syllables, blinks
and head motion are added from one seeded generator (`--seed`): the same inputs give the
same track and sound."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from ..errors import FaceLibError

ARKIT_ROLES = {"smileL": "mouthSmileLeft", "smileR": "mouthSmileRight", "browInner": "browInnerUp",
               "browOuterL": "browOuterUpLeft", "browOuterR": "browOuterUpRight",
               "blinkL": "eyeBlinkLeft", "blinkR": "eyeBlinkRight"}


def package_maps_and_expressions(package) -> tuple[list[dict], list[dict]]:
    from ..package.read import MANIFEST, open_package, read_json, resolve_inside

    root = open_package(package)
    manifest, why = read_json(root / MANIFEST)
    if why or not isinstance(manifest, dict) or not isinstance(manifest.get("maps"), list):
        raise FaceLibError(f"{root / MANIFEST}: {why or 'not a package manifest'}", "input.unreadable")
    exprs = []
    if isinstance(manifest.get("expressions"), str):
        p, escape, missing = resolve_inside(root, manifest["expressions"])
        if p is not None and not escape and not missing:
            doc, _ = read_json(p)
            exprs = doc.get("expressions", []) if isinstance(doc, dict) else []
    return manifest["maps"], exprs


def viseme_vectors(maps, exprs, visemes_file=None) -> tuple[dict, str]:
    """vectors[viseme][jaw|lips] = {map name: weight}, and where they came from."""
    from ..speech.visemes import VISEMES, library_for, load_library

    by_name = {e["name"]: e["weights"] for e in exprs}
    if visemes_file is None and all(f"viseme_{v}.{p}" in by_name for v in VISEMES for p in ("jaw", "lips")):
        return {v: {p: dict(by_name[f"viseme_{v}.{p}"]) for p in ("jaw", "lips")} for v in VISEMES}, \
            "the package's expressions.json"
    lib = load_library(visemes_file)
    entries, _ = library_for(maps, lib)
    got = {e["name"]: e["weights"] for e in entries}
    src = str(visemes_file) if visemes_file else "the default library (the package has no viseme expressions)"
    return {v: {p: got[f"viseme_{v}.{p}"] for p in ("jaw", "lips")} for v in VISEMES}, src


def make_track(maps, vectors, speech, text, voice, rate, seed, jaw=1.0, lips=1.0, audio=None) -> dict:
    import numpy as np

    from ..names import resolve_map
    from ..speech import ambient
    from ..speech.coarticulation import segments, speech_channels
    from ..track.model import new_track

    names = {role: n for role, n in ARKIT_ROLES.items() if resolve_map(maps, n) >= 0}
    rng = np.random.default_rng(seed)
    dur = speech.duration
    segs = segments(speech.phonemes)
    chans = speech_channels(segs, dur, vectors, jaw=jaw, lips=lips)
    chans.append(ambient.ambient_channel(dur, names, rng))
    chans.append(ambient.brow_channel(segs, dur, names))
    chans.append(ambient.blink_channel(dur, names, rng))
    chans.append(ambient.head_channel(segs, dur, rng))
    src = {"tool": "facelib-bake speak", "text": text, "voice": voice, "rate_wpm": rate, "seed": seed,
           "phonemes": " ".join(f"{p.symbol}{'*' * p.stress}" for p in speech.phonemes)[:4000]}
    return new_track(dur, chans, src, audio=audio)


@click.command("speak")
@click.argument("package", type=click.Path())
@click.argument("text")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="track.json to write")
@click.option("--wav", "wav", type=click.Path(dir_okay=False), help="speech.wav to write (16-bit mono)")
@click.option("--voice", default="en-us", show_default=True, help="espeak-ng voice")
@click.option("--rate", default=150, show_default=True, type=click.IntRange(80, 450), help="words per minute")
@click.option("--visemes", "visemes_file", type=click.Path(dir_okay=False),
              help="viseme library (templates/visemes.json format) instead of the package's")
@click.option("--seed", default=1, show_default=True, type=int, help="blinks, head motion and ambient drift")
@click.option("--jaw", default=1.0, show_default=True, type=click.FloatRange(0, 2), help="jaw scale (JALI's JA)")
@click.option("--lips", default=1.0, show_default=True, type=click.FloatRange(0, 2), help="lip scale (JALI's LI)")
@click.option("--phonemes", "phonemes_out", type=click.Path(dir_okay=False),
              help="also write the phonemes (symbol, start, duration, stress, viseme) as JSON")
@click.option("--json", "as_json", is_flag=True, help="summary as JSON on stdout")
def cli(package, text, out, wav, voice, rate, visemes_file, seed, jaw, lips, phonemes_out, as_json):
    """Speak TEXT with PACKAGE's face: write a track (and the sound)."""
    from ..speech.phonemes import synthesize
    from ..speech.visemes import phoneme_viseme
    from ..track.model import write_track

    maps, exprs = package_maps_and_expressions(package)
    vectors, vsrc = viseme_vectors(maps, exprs, visemes_file)
    speech = synthesize(text, voice=voice, rate_wpm=rate)
    doc = make_track(maps, vectors, speech, text, voice, rate, seed, jaw, lips,
                     audio=os.path.basename(wav) if wav else None)
    tmp_wav = None
    if wav:
        wp = Path(wav)
        tmp_wav = wp.with_name(f".{wp.name}.tmp{os.getpid()}")
        try:
            wp.parent.mkdir(parents=True, exist_ok=True)
            speech.write_wav(tmp_wav)
        except OSError as e:
            tmp_wav.unlink(missing_ok=True)
            raise FaceLibError(f"{wav}: cannot write ({e.strerror or e})", "output.unwritable") from e
    try:
        write_track(doc, out)
        if phonemes_out:
            rows = [{"symbol": p.symbol, "start": round(p.start, 4), "duration": round(p.duration, 4),
                     "stress": p.stress, "viseme": phoneme_viseme(p.symbol)} for p in speech.phonemes]
            Path(phonemes_out).write_text(json.dumps({"phonemes": rows}, indent=1) + "\n")
        if tmp_wav:
            os.replace(tmp_wav, wav)
    finally:
        if tmp_wav and tmp_wav.exists():
            tmp_wav.unlink()
    keys = sum(len(c["keys"]) for c in doc["channels"])
    summary = {"track": str(out), "wav": wav, "duration": round(speech.duration, 4), "phonemes": len(speech.phonemes),
               "keys": keys, "visemes_from": vsrc}
    if as_json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        click.echo(f"spoke {len(speech.phonemes)} phonemes in {speech.duration:.2f} s ({voice}, {rate} wpm); "
                   f"{keys} keys in {len(doc['channels'])} channels -> {out}" + (f", {wav}" if wav else "")
                   + f"; visemes from {vsrc}", err=True)
