"""The talking head, measured: lips close on every p/b/m, open on open vowels and round on
/u/ /o/, on the runtime's displaced geometry (tests/authoring/lipsync.py), on the default
face and on ICT-FaceKit; and audio and video stay in sync (ffprobe)."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import lipsync

TEXT = "Mom, Bob and Pam bought a blue boat by the pool."
FPS = 30.0
CLOSED = 0.05    # a closed mouth: the lip gap within 5% of the way from rest to the widest opening
OPEN = 0.35      # an open vowel's widest frame: at least 35% of that way stressed, 20% unstressed
ROUND = 0.985    # a rounded vowel: the mouth at most 98.5% of its rest width
SEALED = 0.005   # p/b/m: no inner-lip pair open by more than 0.5% of the mouth's width (0.25 mm on 49 mm)


def _check(pkg, points, tmp_path, label):
    track, _, phon = lipsync.speak(pkg, TEXT, tmp_path)
    verts = lipsync.package_vertices(pkg, {k: np.asarray(points[k]) for k in lipsync.LIPS})
    t, pos = lipsync.probe(pkg, track, verts, tmp_path / "probe.csv", fps=FPS)
    m = lipsync.measure(t, pos, lipsync.rest_positions(pkg, verts), phon, fps=FPS)
    print(f"{label}: rest gap {m['rest_gap']:.3f} (vertical {m['rest_vgap']:.3f}), widest {m['max_gap']:.3f}; "
          + "; ".join(f"{r['symbol']}@{r['t']}s gap {r['gap_rel']:+.3f} vertical {r['vgap']:+.4f}" for r in m["bilabial"])
          + "; open peaks " + ", ".join(f"{r['symbol']}{'*' * r['stress']} {r['peak_rel']:.2f}" for r in m["open"])
          + "; rounded width " + ", ".join(f"{r['symbol']} {r['width_rel']:.3f}" for r in m["rounded"]))
    assert len(m["bilabial"]) >= 6 and len(m["open"]) >= 3 and len(m["rounded"]) >= 3
    assert m["max_gap"] > m["rest_gap"] + 0.1 * m["rest_width"]    # the mouth does open
    for r in m["bilabial"]:      # at the frame nearest the phoneme's midpoint (within half a frame)
        assert r["gap_rel"] <= CLOSED, (label, r)
        assert r["vgap"] <= SEALED * m["rest_width"], (label, r)   # absolute: sealed, not only narrower than rest
    for r in m["open"]:
        assert r["peak_rel"] >= (OPEN if r["stress"] else 0.2), (label, r)
    for r in m["rounded"]:
        assert r["width_rel"] <= ROUND, (label, r)
    return track


def test_lips_default_face(demo_muscle_package, tmp_path):
    rig = json.loads((demo_muscle_package / "muscles.json").read_text())
    pts = {int(k): v for k, v in rig["landmarks"]["points"].items()}
    _check(demo_muscle_package, pts, tmp_path, "default face")


def test_teeth_hidden_behind_closed_lips(demo_muscle_package, tmp_path):
    """Rendered: at every p/b/m no pixel of the mouth's inside (teeth, gums, cavity) shows
    through the lips (parts on vs off, zoomed on the mouth); on the open vowel it does."""
    rig = json.loads((demo_muscle_package / "muscles.json").read_text())["landmarks"]["points"]
    focus = (np.asarray(rig["48"]) + np.asarray(rig["54"])) / 2
    track, _, phon = lipsync.speak(demo_muscle_package, "Bob, Pam.", tmp_path)
    seen = lipsync.interior_pixels(demo_muscle_package, track, focus, tmp_path / "mouth", size=64)
    at = lambda p: seen[min(len(seen) - 1, int(round((p["start"] + 0.5 * p["duration"]) * FPS)))]
    closed = [(p["symbol"], at(p)) for p in phon if p["symbol"] in lipsync.BILABIAL]
    opened = [(p["symbol"], at(p)) for p in phon if p["symbol"] in lipsync.OPEN_VOWELS]
    print("inside seen (of 64², zoom 5 on the mouth): p/b/m", closed, "open", opened)
    assert len(closed) >= 3 and all(n <= 2 for _, n in closed), closed
    assert opened and max(n for _, n in opened) > 200, opened


@pytest.mark.shared_data
def test_lips_ict(ict_pkg, ict_dir, tmp_path):
    from facelib_bake.mesh.load import load_mesh
    from facelib_bake.muscles.landmarks import read_landmarks

    mesh = load_mesh(ict_dir / "generic_neutral_mesh.obj")
    pts = read_landmarks(ict_dir / "vertex_indices.json", mesh)
    _check(ict_pkg, pts, tmp_path, "ICT-FaceKit")


def _duration(path, stream):
    r = subprocess.run(["ffprobe", "-v", "error", "-select_streams", stream, "-show_entries",
                        "stream=codec_name,duration,pix_fmt", "-of", "json", str(path)],
                       capture_output=True, text=True, check=True)
    s = json.loads(r.stdout)["streams"]
    assert len(s) == 1, r.stdout
    return s[0]


def test_video_with_sound_in_sync(demo_muscle_package, tmp_path):
    track, wav, _ = lipsync.speak(demo_muscle_package, "Bob.", tmp_path)
    out = tmp_path / "talk.mp4"
    cmd = [str(lipsync.RENDER), str(demo_muscle_package), "--track", str(track), "--fps", "30", "--size", "96x96",
           "--out", str(out), "--audio", str(wav)]
    r = subprocess.run(cmd, capture_output=True, text=True, env={"MESA_SHADER_CACHE_DISABLE": "true", "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert "fps" in r.stderr                                    # the progress line
    v, a = _duration(out, "v:0"), _duration(out, "a:0")
    assert v["codec_name"] == "h264" and v["pix_fmt"] == "yuv420p" and a["codec_name"] == "aac"
    assert abs(float(v["duration"]) - float(a["duration"])) <= 1 / 30, (v, a)
    doc = json.loads(track.read_text())
    assert abs(float(v["duration"]) - doc["duration"]) <= 1 / 30
    # frames come from track time: a second render is the same video
    frames = tmp_path / "frames/"
    r2 = subprocess.run(cmd[:-4] + ["--out", str(frames) + "/"], capture_output=True, text=True)
    assert r2.returncode == 0, r2.stderr
    assert len(list(frames.glob("frame-*.png"))) == round(doc["duration"] * 30)
    # a bad audio file: exit 2, no video left behind
    bad = tmp_path / "bad.mp4"
    r3 = subprocess.run(cmd[:-4] + ["--out", str(bad), "--audio", str(tmp_path / "none.wav")], capture_output=True, text=True)
    assert r3.returncode == 2 and not bad.exists()
