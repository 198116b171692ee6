#!/usr/bin/env bash
# The main job on the built-in default face: generate it, place muscles, bake, check, preview, render.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-build/demo}
BAKE=.venv/bin/facelib-bake
rm -rf "$OUT"; mkdir -p "$OUT"
$BAKE demo-face --out "$OUT/face"
$BAKE validate "$OUT/face/neutral.obj" --map-size 512 || true
$BAKE muscles "$OUT/face/neutral.obj" --out "$OUT/face/muscles.json" --picture "$OUT/muscles.png"
$BAKE bake "$OUT/face/neutral.obj" --blendshapes "$OUT/face/targets" --muscles "$OUT/face/muscles.json" --out "$OUT/demo.facepkg"
$BAKE check "$OUT/demo.facepkg"
echo "demo: package at $OUT/demo.facepkg"
