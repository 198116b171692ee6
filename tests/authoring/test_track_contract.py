"""The track contract on both sides: facelib_bake.track.model.check_track (the JSON Schema plus
increasing key times) and the C loader (fl_track_parse) accept and refuse the same documents,
over a few hundred mutations of a valid track."""
from __future__ import annotations

import copy
import ctypes
import json
import random
from pathlib import Path

import pytest

from facelib_bake.errors import FaceLibError
from facelib_bake.track.model import check_track

LIB = Path(__file__).resolve().parents[2] / "build/lib/libfacelib.so"
FL_OK = 0

BASE = {"format": "facelib-track", "version": 1, "duration": 1.5, "audio": "speech.wav", "source": {"tool": "t", "seed": 1},
        "channels": [
            {"name": "speech", "kind": "speech", "interpolation": "catmull-rom", "gain": 1.0, "keys": [
                {"t": 0.0, "weights": {"jawOpen": 0.2}},
                {"t": 0.5, "weights": {"eyeBlinkLeft": 1.0}, "expressions": [{"name": "viseme_aa", "amount": 0.5}]},
                {"t": 1.0, "weights": {}}]},
            {"name": "head", "kind": "head", "keys": [{"t": 0.0, "pose": [1, 2, 3]}, {"t": 1.0, "pose": [0, 0, 0], "gaze": [1, 2]}]}]}

BAD_VALUES = [None, True, "x", -1, 5, 1e9, [], {}, [1, 2], float("nan")]


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _mutations(seed=7, n=300):
    rng = random.Random(seed)
    paths = [p for p in _paths(BASE) if p]
    out = [copy.deepcopy(BASE)]
    for _ in range(n):
        doc = copy.deepcopy(BASE)
        p = rng.choice(paths)
        parent = doc
        for k in p[:-1]:
            parent = parent[k]
        op = rng.randrange(3)
        if op == 0 and isinstance(parent, dict):
            del parent[p[-1]]
        elif op == 1 and isinstance(parent, dict):
            parent["extra_" + str(rng.randrange(3))] = 1
        else:
            parent[p[-1]] = rng.choice(BAD_VALUES)
        out.append(doc)
    t = copy.deepcopy(BASE)
    t["channels"][0]["keys"][2]["t"] = 0.5          # times not increasing
    out.append(t)
    return out


@pytest.fixture(scope="module")
def c_parse(demo_muscle_package):
    if not LIB.exists():
        pytest.fail(f"{LIB} is missing: build the runtime first (make runtime)")
    lib = ctypes.CDLL(str(LIB))
    lib.fl_package_load.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_void_p)]
    lib.fl_track_parse.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p, ctypes.c_void_p,
                                   ctypes.POINTER(ctypes.c_void_p)]
    lib.fl_track_free.argtypes = [ctypes.c_void_p]
    lib.fl_package_free.argtypes = [ctypes.c_void_p]
    lib.fl_last_error.restype = ctypes.c_char_p
    pkg = ctypes.c_void_p()
    assert lib.fl_package_load(str(demo_muscle_package).encode(), ctypes.byref(pkg)) == FL_OK

    def parse(text: str):
        out = ctypes.c_void_p()
        data = text.encode()
        st = lib.fl_track_parse(data, len(data), b"t.json", pkg, ctypes.byref(out))
        lib.fl_track_free(out)
        return st, lib.fl_last_error().decode()

    yield parse
    lib.fl_package_free(pkg)


def test_python_and_c_agree_on_tracks(c_parse):
    docs = _mutations()
    disagree, refused = [], 0
    for doc in docs:
        text = json.dumps(doc)                     # NaN becomes the token NaN: invalid JSON on both sides
        try:
            check_track(json.loads(text))
            py_ok = True
        except (FaceLibError, ValueError):
            py_ok = False
        st, msg = c_parse(text)
        refused += not py_ok
        if py_ok != (st == FL_OK):
            disagree.append((text, py_ok, st, msg))
    assert not disagree, disagree[:3]
    assert 50 < refused < len(docs)                 # the mutations do exercise both answers
