"""Speech from text: espeak-ng's phoneme events, the viseme library the bake writes, and
coarticulation (dominance model, anticipation, bilabials held closed, jaw/lips apart)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from facelib_bake.speech.coarticulation import Segment, blend, speech_channels
from facelib_bake.speech.phonemes import synthesize
from facelib_bake.speech.visemes import VISEMES, phoneme_viseme

TEXT = "Mom, Bob and Pam bought a blue boat."


def test_phonemes_have_times_and_audio():
    s = synthesize(TEXT)
    syms = [p.symbol for p in s.phonemes]
    assert syms.count("m") >= 2 and syms.count("b") >= 3 and "p" in syms
    starts = [p.start for p in s.phonemes]
    assert starts == sorted(starts) and all(p.duration >= 0 for p in s.phonemes)
    assert s.rate == 22050 and 1.0 < s.duration < 5.0
    assert abs(s.phonemes[-1].start + s.phonemes[-1].duration - s.duration) < 0.01
    assert any(p.stress == 2 for p in s.phonemes)               # stress from espeak_TextToPhonemes
    assert np.abs(s.samples).max() > 1000                       # real sound
    again = synthesize(TEXT)
    assert [(p.symbol, p.start) for p in again.phonemes] == [(p.symbol, p.start) for p in s.phonemes]
    assert np.array_equal(again.samples, s.samples)


def test_phoneme_viseme_table():
    assert {phoneme_viseme(x) for x in "pbm"} == {"PP"}
    assert phoneme_viseme("f") == phoneme_viseme("v") == "FF"
    assert phoneme_viseme("u:") == "ou" and phoneme_viseme("oU") == "oh" and phoneme_viseme("A:") == "aa"
    assert phoneme_viseme("_:") == "sil"


def _vectors():
    v = {x: {"jaw": {"jawOpen": 0.0}, "lips": {}} for x in VISEMES}
    v["aa"]["jaw"] = {"jawOpen": 0.6}
    v["PP"]["lips"] = {"press": 0.5}
    v["ou"]["lips"] = {"pucker": 0.8}
    return v


def test_coarticulation_anticipates_and_closes():
    segs = [Segment("aa", 0.0, 0.2, 2), Segment("PP", 0.2, 0.26), Segment("aa", 0.26, 0.45, 2)]
    jaw, lips = speech_channels(segs, 0.45, _vectors())
    jk = {k["t"]: k["weights"].get("jawOpen", 0.0) for k in jaw["keys"]}
    lk = {k["t"]: k["weights"].get("press", 0.0) for k in lips["keys"]}
    # closed, exactly, over the whole /p/
    for t in (0.2, 0.23, 0.26):
        assert jk[t] == 0.0 and lk[t] == pytest.approx(0.5)
    # anticipation: at the centre of the vowel before, the press has begun and the jaw is less open
    w = blend(segs, np.array([0.1, 0.16]), "lips")[:, 1]
    assert 0 < w[0] < w[1] < 1
    assert jk[0.1] < 0.6 * 1.1
    assert jaw["interpolation"] == lips["interpolation"] == "hermite"


def test_rounding_spreads_to_neighbours():
    segs = [Segment("SS", 0.0, 0.1), Segment("ou", 0.1, 0.3, 2), Segment("nn", 0.3, 0.4)]
    w = blend(segs, np.array([0.05, 0.35]), "lips")
    assert (w[:, 1] > 0.3).all()              # the rounded vowel dominates the /s/ and /n/ around it


def test_bake_writes_viseme_library(demo_muscle_package):
    exprs = {e["name"]: e for e in json.loads((demo_muscle_package / "expressions.json").read_text())["expressions"]}
    maps = {m["name"] for m in json.loads((demo_muscle_package / "package.json").read_text())["maps"]}
    for v in VISEMES:
        for suffix in ("", ".jaw", ".lips"):
            e = exprs[f"viseme_{v}{suffix}"]
            assert e["kind"] == "viseme" and set(e["weights"]) <= maps
    assert exprs["viseme_aa.jaw"]["weights"] == {"jawOpen": pytest.approx(0.62)}
    assert exprs["viseme_PP.lips"]["weights"].get("orbicularis_oris_tighten", 0) > 0   # mouthPress -> the muscle
    ou = exprs["viseme_ou.lips"]["weights"]
    assert ou.get("orbicularis_oris_funnel", 0) > 0
    assert ou.get("incisivus_superior_R") == ou.get("incisivus_superior_L") > 0     # mouthPucker: both sides


def test_speak_is_reproducible(demo_muscle_package, tmp_path):
    from facelib_bake.cli import main

    docs = []
    for i, seed in enumerate((3, 3, 4)):
        out = tmp_path / f"t{i}.json"
        assert main(["speak", str(demo_muscle_package), "Hello there.", "--out", str(out), "--seed", str(seed)]) == 0
        docs.append(json.loads(out.read_text()))
    assert docs[0] == docs[1]
    kinds = {c["name"]: c["kind"] for c in docs[0]["channels"]}
    assert kinds == {"jaw": "speech", "lips": "speech", "ambient": "emotion", "brows": "emotion",
                     "blinks": "blinks", "head": "head"}
    by = lambda d: {c["name"]: c for c in d["channels"]}
    assert by(docs[0])["jaw"] == by(docs[2])["jaw"] and by(docs[0])["head"] != by(docs[2])["head"]


def test_speak_errors(demo_muscle_package, tmp_path):
    from facelib_bake.cli import main

    out = tmp_path / "t.json"
    assert main(["speak", str(demo_muscle_package), "  ", "--out", str(out)]) == 2
    assert main(["speak", str(demo_muscle_package), "hi", "--out", str(out), "--voice", "xx-nope"]) == 2
    bad = tmp_path / "v.json"
    bad.write_text(json.dumps({"visemes": {"aa": {"jaw": {}, "lips": {}}}}))
    assert main(["speak", str(demo_muscle_package), "hi", "--out", str(out), "--visemes", str(bad)]) == 2
    assert not out.exists()



def _lips(gap, down, jaw=2.0, side=0.25):
    """Inner lips 61-63 over 67-65, `gap` apart at the middle (side pairs `side` of the way
    nearer); map "press" moves the upper lip down by `down` at the middle only, "jawOpen"
    moves the lower lip down by `jaw` everywhere."""
    pos = np.zeros((6, 3))
    pos[:, 0] = [-1, 0, 1, -1, 0, 1]
    pos[:3, 1] = [gap * (1 - side), gap, gap * (1 - side)]
    D = np.zeros((2, 6, 3))
    D[0, 1, 1] = -down
    D[1, 3:, 1] = -jaw
    lm = {k: pos[i] for i, k in enumerate((61, 62, 63, 67, 66, 65))}
    return pos, D, lm


def test_bilabial_closure_is_fitted_to_the_face():
    from facelib_bake.speech.closure import J_MAX, close_bilabials, closure_fit

    names = ["press", "jawOpen"]
    pos, D, lm = _lips(0.6, 0.4)          # parted at rest; press closes only the middle: the jaw must rise
    j, s, facts = closure_fit({}, {"press": 0.9}, "jawOpen", names, D, pos, lm)
    assert facts["gap_before"] > 0.4 and -J_MAX <= j < 0 and facts["gap_after"] <= 1e-9
    assert facts["overlap_after"] > -0.3                   # closed, not pressed through each other
    pos2, D2, lm2 = _lips(0.1, 0.4, side=1.0)              # the library's weights already close: kept
    assert closure_fit({}, {"press": 0.9}, "jawOpen", names, D2, pos2, lm2)[:2] == (0.0, 1.0)
    pos3, D3, lm3 = _lips(3.0, 0.4)                        # too far apart: the jaw stops at J_MAX, still open
    j3, _, f3 = closure_fit({}, {"press": 0.9}, "jawOpen", names, D3, pos3, lm3)
    assert j3 == -J_MAX and f3["gap_after"] > 0
    assert closure_fit({}, {"press": 0.9}, "jawOpen", names, D, pos, {})[:2] == (0.0, 1.0)   # no landmarks
    exprs = [{"name": "viseme_PP", "weights": {"press": 0.9}}, {"name": "viseme_PP.jaw", "weights": {}},
             {"name": "viseme_PP.lips", "weights": {"press": 0.9}}, {"name": "viseme_aa.jaw", "weights": {"jawOpen": 0.6}}]
    out, note = close_bilabials(exprs, names, D, pos, lm)
    got = {e["name"]: e["weights"] for e in out}
    assert got["viseme_PP.jaw"]["jawOpen"] == pytest.approx(j, abs=1e-6) == got["viseme_PP"]["jawOpen"]
    assert got["viseme_PP.lips"]["press"] == pytest.approx(0.9 * s, abs=1e-6) and "jawOpen" in note


def test_closure_pairs_span_the_mouth_opening():
    from facelib_bake.speech.closure import _loop_pairs

    th = np.linspace(0, 2 * np.pi, 24, endpoint=False)          # an elliptic slit, corners at x = ±2
    pos = np.c_[2 * np.cos(th), 0.3 * np.sin(th), np.zeros_like(th)]
    pairs = _loop_pairs(pos, np.arange(24))
    assert len(pairs) >= 8
    for u, l in pairs:
        assert pos[u, 1] > 0 > pos[l, 1] and abs(pos[u, 0] - pos[l, 0]) < 0.3 and abs(pos[u, 0]) <= 1.8
