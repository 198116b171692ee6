"""Lip-sync measured on the runtime's displaced geometry.

`facelib-render PACKAGE --track T --probe-vertices … --probe-out F.csv` plays the track
through libfacelib (fl_face_play, GL or CPU path) and writes the displaced LOD-0 positions
of the probed vertices per frame. The lips are the inner lips (iBUG 61-63 upper over 67-65
lower; 62/66 the midpoints) and the mouth corners (48, 54), each the package vertex nearest
the landmark.
Run as a script for the figures: python tests/authoring/lipsync.py PACKAGE LANDMARKS.json TEXT
[--interior] (--interior: the mouth-inside pixels seen at each p/b/m and open vowel instead)
"""
from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
RENDER = ROOT / "build/bin/facelib-render"
LIPS = (62, 66, 48, 54, 61, 63, 65, 67)
PAIRS = ((61, 67), (62, 66), (63, 65))   # upper over lower inner lip, left to right
BILABIAL = {"p", "b", "m"}
OPEN_VOWELS = {"a", "A:", "aI", "aU", "0", "V", "A@", "aI@", "aU@"}
ROUNDED = {"u:", "U", "oU", "O:", "O", "OI", "U@", "u"}


def package_vertices(pkg: Path, points: dict[int, np.ndarray]) -> dict[int, int]:
    """LOD-0 vertex nearest each landmark position (at rest the package has the mesh's positions)."""
    from facelib_bake.package.glb import read_glb

    attrs, _, _ = read_glb(pkg / "geometry/lod0.glb")
    pos = attrs["POSITION"]
    return {k: int(np.argmin(np.linalg.norm(pos - np.asarray(p, float), axis=1))) for k, p in points.items()}


def rest_positions(pkg: Path, verts: dict[int, int]) -> dict[int, np.ndarray]:
    from facelib_bake.package.glb import read_glb

    attrs, _, _ = read_glb(pkg / "geometry/lod0.glb")
    return {k: attrs["POSITION"][v] for k, v in verts.items()}


def probe(pkg: Path, track: Path, verts: dict[int, int], out_csv: Path, fps: float = 30.0, backend: str = "osmesa"):
    """(times (F,), {landmark: (F, 3) displaced positions})."""
    order = list(verts)
    cmd = [str(RENDER), str(pkg), "--track", str(track), "--fps", str(fps), "--backend", backend, "--size", "64x64",
           "--probe-vertices", ",".join(str(verts[k]) for k in order), "--probe-out", str(out_csv)]
    env = dict(os.environ, MESA_SHADER_CACHE_DISABLE="true")
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr}"
    rows = list(csv.reader(out_csv.open()))[1:]
    data = np.array([[float(x) for x in row] for row in rows])
    return data[:, 1], {k: data[:, 2 + 3 * i:5 + 3 * i] for i, k in enumerate(order)}


def measure(times, pos, rest, phonemes, fps: float = 30.0) -> dict:
    """Per phoneme class: lip gap (|62 − 66|) and mouth width (|48 − 54|) at the frame nearest
    each phoneme's midpoint, against the rest face (gap_rel: 0 = rest, 1 = the widest
    opening of the utterance); peak_rel: the widest gap of the frames inside the phoneme;
    vgap: the widest vertical (+Y) opening over the three inner-lip pairs (≤ 0: the lips meet)."""
    gap = np.linalg.norm(pos[62] - pos[66], axis=1)
    width = np.linalg.norm(pos[48] - pos[54], axis=1)
    gap0 = float(np.linalg.norm(rest[62] - rest[66]))
    width0 = float(np.linalg.norm(rest[48] - rest[54]))
    span = float(gap.max() - gap0)
    vgap = np.max([pos[u][:, 1] - pos[l][:, 1] for u, l in PAIRS], axis=0)
    out = {"rest_vgap": float(max(rest[u][1] - rest[l][1] for u, l in PAIRS)), "rest_gap": gap0, "max_gap": float(gap.max()), "rest_width": width0, "bilabial": [], "open": [], "rounded": []}
    for p in phonemes:
        mid = p["start"] + 0.5 * p["duration"]
        f = int(round(mid * fps))
        if f >= len(times):
            continue
        lo, hi = max(0, f - 1), min(len(times), f + 2)
        inside = (times >= p["start"] - 0.5 / fps) & (times <= p["start"] + p["duration"] + 0.5 / fps)
        peak = float(gap[inside].max()) if inside.any() else float(gap[f])
        row = {"symbol": p["symbol"], "stress": p.get("stress", 0), "t": round(mid, 3), "frame": f, "gap": float(gap[f]),
               "gap_rel": float((gap[f] - gap0) / span) if span > 0 else 0.0,
               "min_gap_rel_pm1": float((gap[lo:hi].min() - gap0) / span) if span > 0 else 0.0,
               "peak_rel": float((peak - gap0) / span) if span > 0 else 0.0,
               "width_rel": float(width[f] / width0), "vgap": float(vgap[f])}
        if p["symbol"] in BILABIAL:
            out["bilabial"].append(row)
        elif p["symbol"] in OPEN_VOWELS:
            out["open"].append(row)
        elif p["symbol"] in ROUNDED:
            out["rounded"].append(row)
    return out


def interior_pixels(pkg: Path, track: Path, focus, out: Path, fps: float = 30.0, size: int = 96, zoom: float = 5.0,
                    quality: int = 0, frames: str | None = None) -> dict[int, int]:
    """{frame: pixels of the mouth's inside seen}: the track rendered zoomed on `focus` (the
    mouth) with the parts (teeth, gums, tongue, cavity) on and off; where the two differ, the
    inside shows through the lips."""
    env = dict(os.environ, MESA_SHADER_CACHE_DISABLE="true")
    for parts in ("on", "off"):
        (out / parts).mkdir(parents=True, exist_ok=True)
        cmd = [str(RENDER), str(pkg), "--track", str(track), "--fps", str(fps), "--size", f"{size}x{size}",
               "--quality", str(quality), "--zoom", str(zoom), "--focus", ",".join(f"{x:.6f}" for x in focus),
               "--parts", parts, "--out", f"{out / parts}/"] + (["--frames", frames] if frames else [])
        r = subprocess.run(cmd, capture_output=True, text=True, env=env)
        assert r.returncode == 0, f"{' '.join(cmd)}\n{r.stderr}"
    from PIL import Image

    seen = {}
    for f in sorted((out / "on").glob("frame-*.png")):
        a = np.asarray(Image.open(f).convert("RGB"), dtype=int)
        b = np.asarray(Image.open(out / "off" / f.name).convert("RGB"), dtype=int)
        seen[int(f.stem.split("-")[1])] = int((np.abs(a - b).sum(axis=2) > 24).sum())
    return seen


def speak(pkg: Path, text: str, workdir: Path, **opts) -> tuple[Path, Path, list[dict]]:
    from facelib_bake.cli import main

    track, wav, ph = workdir / "track.json", workdir / "speech.wav", workdir / "phonemes.json"
    args = ["speak", str(pkg), text, "--out", str(track), "--wav", str(wav), "--phonemes", str(ph)]
    for k, v in opts.items():
        args += [f"--{k}", str(v)]
    assert main(args) == 0
    return track, wav, json.loads(ph.read_text())["phonemes"]


if __name__ == "__main__":
    import tempfile

    sys.path.insert(0, str(ROOT / "authoring"))
    pkg, lm_file, text = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
    lm = json.loads(lm_file.read_text())
    pts = lm["landmarks"]["points"] if "landmarks" in lm else lm
    with tempfile.TemporaryDirectory() as d:
        track, _, phon = speak(pkg, text, Path(d))
        if "--interior" in sys.argv[4:]:
            seen = interior_pixels(pkg, track, (np.asarray(pts["48"]) + np.asarray(pts["54"])) / 2, Path(d), size=128)
            at = lambda p: seen[min(len(seen) - 1, int(round((p["start"] + 0.5 * p["duration"]) * 30)))]
            print(json.dumps({"of": "128x128, zoom 5 on the mouth",
                              "bilabial": [[p["symbol"], round(p["start"], 3), at(p)] for p in phon if p["symbol"] in BILABIAL],
                              "open": [[p["symbol"], round(p["start"], 3), at(p)] for p in phon if p["symbol"] in OPEN_VOWELS]}))
            sys.exit(0)
        verts = package_vertices(pkg, {k: np.asarray(pts[str(k)]) for k in LIPS})
        t, pos = probe(pkg, track, verts, Path(d) / "probe.csv")
        print(json.dumps(measure(t, pos, rest_positions(pkg, verts), phon), indent=1))
