"""Identity-like variants of a face, for testing that the muscle template holds on faces it was
not tuned on (issue 10): smooth warps of the neutral in its face frame, each a few factors of
±10-15% — face width, jaw width, jaw depth (chin forward/back), nose size, lip size. The
artist's expression deltas, added unchanged to the warped neutral, serve as the truth.

Every warp is smooth (products of smoothsteps and Gaussians in frame units), so the mesh stays
a plausible face: no fold, no tear, the eye and mouth openings keep their topology.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frame import FaceFrame


@dataclass(frozen=True)
class Variant:
    name: str
    face_width: float = 0.0    # relative change of every x (whole head wider / narrower)
    jaw_width: float = 0.0     # extra relative x change below the mouth
    jaw_depth: float = 0.0     # chin forward (+) / back (-), in IOD, below the mouth
    nose: float = 0.0          # relative size of the nose about its tip
    lips: float = 0.0          # relative size of the lips about the mouth centre

    def describe(self) -> str:
        return (f"{self.name}: face width {self.face_width:+.0%}, jaw width {self.jaw_width:+.0%}, "
                f"jaw depth {self.jaw_depth:+.2f} IOD, nose {self.nose:+.0%}, lips {self.lips:+.0%}")


def random_variants(n: int, seed: int = 10, lo: float = 0.10, hi: float = 0.15) -> list[Variant]:
    """n variants, each factor of magnitude in [lo, hi] with a random sign."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        f = rng.uniform(lo, hi, 5) * rng.choice([-1.0, 1.0], 5)
        out.append(Variant(f"variant{i + 1}", *map(float, f)))
    return out


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def warp(P: np.ndarray, v: Variant, frame: FaceFrame, lm: dict[int, np.ndarray]) -> np.ndarray:
    """The warped positions (model units) of points P, for variant v of the face with frame and
    landmarks lm (needs the nose tip 30 and the mouth 60-67)."""
    q = frame.to_frame(P)
    nose = frame.to_frame(lm[30])
    mouth = frame.to_frame(np.mean([lm[i] for i in range(60, 68)], axis=0))
    out = q.copy()
    # nose and lips: scale about their centre, fading out with a Gaussian (sigma in IOD)
    for c, s, sig in ((nose, v.nose, np.array([0.28, 0.35, 0.35])), (mouth, v.lips, np.array([0.45, 0.22, 0.35]))):
        r = (q - c) / sig
        g = np.exp(-0.5 * (r * r).sum(1))
        out += (s * g)[:, None] * (q - c)
    # jaw: below the mouth, wider and the chin forward/back, fading in over 0.6 IOD
    below = _smoothstep(mouth[1], mouth[1] - 0.6, q[:, 1])
    out[:, 0] *= 1.0 + v.jaw_width * below
    out[:, 2] += v.jaw_depth * below * _smoothstep(-1.0, 0.2, q[:, 2])   # the front moves, the neck's back less
    out[:, 0] *= 1.0 + v.face_width
    return frame.to_model(out)
