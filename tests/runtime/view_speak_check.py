"""facelib-view --speak under xvfb-run: the mouth moves with the sentence, in track time.

The viewer speaks "Bob" through `facelib-bake speak` and saves every scripted frame (frame i
at i/fps). This script asks `facelib-bake speak` for the same sentence's phonemes (same
defaults: same track), picks the frames nearest the centres of the vowel and of the two b's,
and checks that the open-vowel frame differs from both closed frames, and that the change is
the mouth's: its pixels sit low and central on the head, not spread over it (head motion or
a blink would be), while the two closed frames are alike there.

usage: view_speak_check.py FACELIB-VIEW PACKAGE FACELIB-BAKE OUT-DIR"""
import json
import os
import subprocess
import sys
import time

import numpy as np
from PIL import Image

FPS = 10
TEXT = "Bob"


def main(view, package, bake, out):
    os.makedirs(out, exist_ok=True)
    for f in os.listdir(out):
        if f.startswith("speak-") and f.endswith(".png"):
            os.remove(os.path.join(out, f))
    t0 = time.time()
    subprocess.run([bake, "speak", package, TEXT, "--out", f"{out}/speak-track.json",
                    "--phonemes", f"{out}/speak-phonemes.json"], check=True, capture_output=True)
    ph = json.load(open(f"{out}/speak-phonemes.json"))["phonemes"]
    centre = [(p["viseme"], p["start"] + p["duration"] / 2) for p in ph]
    closed = [round(c * FPS) for v, c in centre if v == "PP"]
    opened = [round(c * FPS) for v, c in centre if v == "aa"]
    assert len(closed) == 2 and len(opened) == 1, centre
    frames = max(closed + opened) + 1
    env = dict(os.environ, MESA_SHADER_CACHE_DISABLE="true", FACELIB_BAKE=bake)
    r = subprocess.run(["timeout", "300", "xvfb-run", "-a", view, package, "--size", "160x160", "--quality", "0",
                        "--fps", str(FPS), "--frames", str(frames), "--speak", TEXT,
                        "--screenshot", f"{out}/speak-%02d.png"], env=env, capture_output=True, text=True)
    log = r.stdout + r.stderr
    assert r.returncode == 0, log
    assert "audio off" in log, log   # xvfb, scripted: silent, and it says so
    shot = {i: np.asarray(Image.open(f"{out}/speak-{i:02d}.png").convert("RGB")).astype(int) for i in range(frames)}
    bg = shot[0][0, 0]
    ys, xs = np.nonzero(np.abs(shot[closed[0]] - bg).sum(2) > 30)
    top, bottom, left, right = ys.min(), ys.max(), xs.min(), xs.max()

    def change(a, b):
        yy, xx = np.nonzero(np.abs(shot[a] - shot[b]).sum(2) > 60)
        return len(yy), ((yy.mean() - top) / (bottom - top) if len(yy) else -1), \
            ((xx.mean() - left) / (right - left) if len(xx) else -1)

    o = opened[0]
    for c in closed:
        n, fy, fx = change(o, c)
        print(f"view --speak: frame {o} (open vowel) vs {c} (b): {n} px changed, centroid at "
              f"{fy:.2f} of the head's height, {fx:.2f} of its width")
        assert n >= 100, "the mouth does not open on the vowel"
        assert 0.5 < fy < 0.9 and 0.4 < fx < 0.6, "the change is not at the mouth"
    n_cc, _, _ = change(closed[0], closed[1])
    n_oc, _, _ = change(o, closed[0])
    print(f"view --speak: the two b frames differ in {n_cc} px; {frames} frames, {time.time() - t0:.1f} s")
    assert n_cc < n_oc / 3, "the closed frames are not alike"


if __name__ == "__main__":
    main(*sys.argv[1:])
