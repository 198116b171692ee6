#!/usr/bin/env bash
# The main job on the built-in default face: generate it, place muscles, bake, check, preview, render.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-build/demo}
BAKE=.venv/bin/facelib-bake
rm -rf "$OUT"; mkdir -p "$OUT"
$BAKE demo-face --out "$OUT/face"
$BAKE validate "$OUT/face/neutral.obj" --map-size 512 || true
$BAKE bake "$OUT/face/neutral.obj" --blendshapes "$OUT/face/targets" --out "$OUT/demo.facepkg"
$BAKE check "$OUT/demo.facepkg"
echo "demo: package at $OUT/demo.facepkg"
