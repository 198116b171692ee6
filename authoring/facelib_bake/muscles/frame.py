"""The face frame every template geometry is written in (docs/FACS-MUSCLES.md, "Frame").

Origin between the eyes (midpoint of the centroids of landmarks 36-41 and 42-47), unit = the
inter-ocular distance (IOD) between those centroids; x toward the subject's left, y up (from
the mouth toward the eyes, orthogonalised), z = x × y out of the face. Template offsets are
(lat, up, fwd) with lat > 0 away from the midline, so one set of numbers serves both sides.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import FaceLibError

EYE_R = list(range(36, 42))
EYE_L = list(range(42, 48))
MOUTH = list(range(48, 68))
SIDE_SIGN = {"R": -1.0, "L": 1.0, "M": 1.0}   # sign of x for lat > 0 on each side


@dataclass
class FaceFrame:
    origin: np.ndarray   # (3,) model units
    axes: np.ndarray     # (3, 3) rows x, y, z (unit, right-handed)
    iod: float           # model units per frame unit

    def to_frame(self, p) -> np.ndarray:
        return (np.asarray(p, dtype=np.float64) - self.origin) @ self.axes.T / self.iod

    def to_model(self, q) -> np.ndarray:
        return self.origin + self.iod * (np.asarray(q, dtype=np.float64) @ self.axes)

    def vec_to_model(self, q) -> np.ndarray:
        """A direction/offset in frame units -> model-space vector (scaled by IOD)."""
        return self.iod * (np.asarray(q, dtype=np.float64) @ self.axes)

    def side_offset(self, offset, side: str) -> np.ndarray:
        """(lat, up, fwd) with lat outward -> model-space vector for `side` (R, L or M)."""
        lat, up, fwd = offset
        return self.vec_to_model([SIDE_SIGN[side] * lat, up, fwd])

    def to_json(self) -> dict:
        return {"origin": self.origin.tolist(), "x": self.axes[0].tolist(), "y": self.axes[1].tolist(),
                "z": self.axes[2].tolist(), "iod": float(self.iod)}

    @classmethod
    def from_json(cls, d: dict) -> "FaceFrame":
        return cls(np.asarray(d["origin"], float), np.asarray([d["x"], d["y"], d["z"]], float), float(d["iod"]))


def fit_frame(landmarks: dict[int, np.ndarray]) -> FaceFrame:
    """Fit the frame to landmarks (index -> model position). Needs both eyes and the mouth."""
    missing = [i for i in EYE_R + EYE_L if i not in landmarks]
    mouth = [i for i in MOUTH if i in landmarks]
    if missing or not mouth:
        need = missing + ([] if mouth else ["any of 48-67"])
        raise FaceLibError(f"the face frame needs landmarks {need}", "muscles.landmarks_missing")
    e_r = np.mean([landmarks[i] for i in EYE_R], axis=0)
    e_l = np.mean([landmarks[i] for i in EYE_L], axis=0)
    m = np.mean([landmarks[i] for i in mouth], axis=0)
    x = e_l - e_r
    iod = float(np.linalg.norm(x))
    if iod <= 0 or not np.isfinite(iod):
        raise FaceLibError("the two eyes' landmarks coincide: cannot fit the face frame", "muscles.landmarks_degenerate")
    x /= iod
    origin = 0.5 * (e_r + e_l)
    y = origin - m
    y -= x * (y @ x)
    if np.linalg.norm(y) < 1e-6 * iod:
        raise FaceLibError("the mouth lies on the line through the eyes: cannot fit the face frame", "muscles.landmarks_degenerate")
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    return FaceFrame(origin, np.stack([x, y, z]), iod)
