#!/usr/bin/env bash
# The main job on the built-in default face: generate it, place muscles, bake, check, preview, render.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-build/demo}
BAKE=.venv/bin/facelib-bake
rm -rf "$OUT"; mkdir -p "$OUT"
$BAKE demo-face --out "$OUT/face"
$BAKE validate "$OUT/face/neutral.obj" --map-size 512 --blendshapes "$OUT/face/targets"
$BAKE muscles "$OUT/face/neutral.obj" --out "$OUT/face/muscles.json" --picture "$OUT/muscles.png"
$BAKE bake "$OUT/face/neutral.obj" --blendshapes "$OUT/face/targets" --muscles "$OUT/face/muscles.json" --out "$OUT/demo.facepkg"
$BAKE check "$OUT/demo.facepkg"
$BAKE preview "$OUT/demo.facepkg" --out "$OUT/maps.png"
echo "demo: package at $OUT/demo.facepkg"
# A few frames through libfacelib (OSMesa): neutral, jaw open, smile, and the jaw opening
# under the skin simulation (frames 4 and 12 of the step change).
RENDER=build/bin/facelib-render
if [ -x "$RENDER" ]; then
  for shot in neutral:jawOpen=0:0 jawOpen:jawOpen=1:0 smile:mouthSmile_L=1,mouthSmile_R=1:0 \
              jaw-sim4:jawOpen=1:4 jaw-sim12:jawOpen=1:12; do
    IFS=: read -r name weights steps <<< "$shot"
    MESA_SHADER_CACHE_DISABLE=true "$RENDER" "$OUT/demo.facepkg" --weights "$weights" --sim-steps "$steps" \
      --size 384x384 --backend osmesa --out "$OUT/frame-$name.png"
  done
  echo "demo: frames at $OUT/frame-*.png"
fi
