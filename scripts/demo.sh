#!/usr/bin/env bash
# The main job on the built-in default face: generate it, place muscles, bake (blend shapes and
# muscles, with the viseme library), check, speak a sentence and render the talking head to
# out/demo.mp4 with its sound. Prints where everything is and how long each step took.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-build/demo}
VIDEO=${VIDEO:-out/demo.mp4}
TEXT=${TEXT:-"Hello! I am FaceLib. Bob, please bring me a blue balloon."}
SIZE=${SIZE:-384x384}
# The best skin shading (quality 3: normal map and wrinkles, shadows, subsurface scattering) at
# texture/shadow sizes that keep a few minutes on 2 CPU cores (llvmpipe); RENDER_OPTS to change.
RENDER_OPTS=${RENDER_OPTS:---quality 3 --texture-size 256 --shadow-size 512}
SIM=${SIM-}   # SIM=--simulate turns the skin simulation on (several times slower on a CPU rasteriser)
BAKE=.venv/bin/facelib-bake
RENDER=build/bin/facelib-render
export MESA_SHADER_CACHE_DISABLE=true
rm -rf "$OUT"; mkdir -p "$OUT" "$(dirname "$VIDEO")"
TIMES=()
step() {   # step NAME COMMAND...: run it, remember how long it took
  local name=$1; shift
  local t0; t0=$(date +%s%N)
  "$@"
  local ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  TIMES+=("$(printf '%-8s %4d.%d s' "$name" $((ms / 1000)) $((ms % 1000 / 100)))")
}
T0=$(date +%s%N)
step face     $BAKE demo-face --out "$OUT/face"
step validate $BAKE validate "$OUT/face/neutral.obj" --map-size 512 --blendshapes "$OUT/face/targets"
step muscles  $BAKE muscles "$OUT/face/neutral.obj" --out "$OUT/face/muscles.json" --picture "$OUT/muscles.png"
step bake     $BAKE bake "$OUT/face/neutral.obj" --blendshapes "$OUT/face/targets" --muscles "$OUT/face/muscles.json" \
                    --out "$OUT/demo.facepkg" -q
step check    $BAKE check "$OUT/demo.facepkg"
step preview  $BAKE preview "$OUT/demo.facepkg" --out "$OUT/maps.png"
step speak    $BAKE speak "$OUT/demo.facepkg" "$TEXT" --out "$OUT/talk.json" --wav "$OUT/speech.wav" \
                    --phonemes "$OUT/phonemes.json"
step render   "$RENDER" "$OUT/demo.facepkg" --track "$OUT/talk.json" --fps 30 --size "$SIZE" $RENDER_OPTS $SIM \
                    --audio "$OUT/speech.wav" --out "$VIDEO"
echo
echo "demo: package      $OUT/demo.facepkg (maps: $OUT/maps.png, muscles: $OUT/muscles.png)"
echo "demo: speech       $OUT/talk.json + $OUT/speech.wav (\"$TEXT\")"
echo "demo: talking head $VIDEO ($(ffprobe -v error -show_entries format=duration -of csv=p=0 "$VIDEO") s, H.264 + AAC)"
printf 'demo: %s\n' "${TIMES[@]}"
ms=$(( ($(date +%s%N) - T0) / 1000000 ))
printf 'demo: total    %4d.%d s\n' $((ms / 1000)) $((ms % 1000 / 100))
