"""One weight-name rule in Python (facelib_bake/names.py) and C (fl_package_find_map), on a
mixed package (the default face's blend shapes plus its muscles, as `make demo` bakes it):
ARKit names resolve to the blend shape of that name first, then to a muscle's arkit field."""
from __future__ import annotations

import ctypes
import json
from pathlib import Path

import pytest

from facelib_bake.names import canonical, resolve_map

LIB = Path(__file__).resolve().parents[2] / "build/lib/libfacelib.so"

NAMES = ["eyeBlinkLeft", "EyeBlinkRight", "eyeBlink_L", "mouthSmileLeft", "jawOpen", "browInnerUp",
         "browOuterUpLeft", "mouthPucker", "mouthFunnel", "mouthPressLeft", "eyeWideRight", "zygomaticus_major_L",
         "noseSneerRight", "tongueOut", "mouthRollLower", "cheekPuff"]


def test_canonical_forms():
    assert canonical("eyeBlinkLeft") == canonical("eyeBlink_L") == canonical("EyeBlinkLeft") == "eyeblink<l"
    assert canonical("jawOpen") == "jawopen"


def test_blend_shape_before_muscle(demo_muscle_package):
    maps = json.loads((demo_muscle_package / "package.json").read_text())["maps"]
    by = lambda n: maps[resolve_map(maps, n)]
    assert by("eyeBlinkLeft")["name"] == "eyeBlink_L"          # not orbicularis_oculi_palpebral_upper_L
    assert by("eyeBlinkLeft")["source"] == "blendshape"
    assert by("mouthSmileRight")["name"] == "mouthSmile_R"
    assert by("browOuterUpLeft")["name"] == "frontalis_lateral_L"   # no such blend shape: the muscle
    assert by("mouthFunnel")["name"] == "orbicularis_oris_funnel"
    assert resolve_map(maps, "tongueOut") == -1


def test_python_and_c_agree(demo_muscle_package):
    if not LIB.exists():
        pytest.fail(f"{LIB} is missing: build the runtime first (make runtime)")
    lib = ctypes.CDLL(str(LIB))
    lib.fl_package_load.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_void_p)]
    lib.fl_package_find_map.argtypes = [ctypes.c_void_p, ctypes.c_char_p]
    lib.fl_package_free.argtypes = [ctypes.c_void_p]
    lib.fl_last_error.restype = ctypes.c_char_p
    pkg = ctypes.c_void_p()
    assert lib.fl_package_load(str(demo_muscle_package).encode(), ctypes.byref(pkg)) == 0, lib.fl_last_error()
    try:
        maps = json.loads((demo_muscle_package / "package.json").read_text())["maps"]
        names = NAMES + [m["name"] for m in maps] + [a for m in maps for a in (m.get("arkit") or "").split("+") if a]
        for n in names:
            assert lib.fl_package_find_map(pkg, n.encode()) == resolve_map(maps, n), n
    finally:
        lib.fl_package_free(pkg)
