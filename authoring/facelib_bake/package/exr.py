"""Deformation maps as EXR files (docs/CONTRACTS.md): scanline, channels R, G, B, A (stored
sorted A, B, G, R), all HALF or all FLOAT, ZIP, data window = display window = the map size.
Row 0 is the top row (v = 1)."""
from __future__ import annotations

import os

import numpy as np

from ..errors import FaceLibError

DTYPES = {"half": np.float16, "float": np.float32}


def write_map(path: str | os.PathLike, rgba: np.ndarray, precision: str = "half") -> None:
    """Write rgba (H, W, 4) as an EXR map; NaN/Inf are refused (a map must be finite)."""
    import OpenEXR

    if precision not in DTYPES:
        raise FaceLibError(f"unknown precision {precision!r} (half, float)", "usage")
    rgba = np.asarray(rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(f"write_map: expected (H, W, 4), got {rgba.shape}")
    if not np.isfinite(rgba).all():
        raise FaceLibError(f"{path}: map holds NaN or Inf", "bake.nonfinite")
    if rgba.dtype == DTYPES[precision]:      # stored already (the bake's maps): no copy, checked above
        data = np.ascontiguousarray(rgba)
    else:
        data = np.ascontiguousarray(rgba.astype(DTYPES[precision]))
    if precision == "half" and rgba.dtype != DTYPES[precision] and not np.isfinite(data).all():
        raise FaceLibError(f"{path}: values exceed the half range (max 65504); use --precision float",
                           "bake.half_overflow")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGBA": data}).write(str(path))


def read_map(path: str | os.PathLike) -> tuple[np.ndarray, str]:
    """Read an EXR map -> (rgba (H, W, 4) float32, precision 'half'|'float')."""
    import OpenEXR

    try:
        f = OpenEXR.File(str(path))
        ch = f.channels()
    except Exception as e:
        raise FaceLibError(f"{path}: not a readable EXR ({e})", "exr.unreadable") from e
    if "RGBA" in ch:
        px = np.asarray(ch["RGBA"].pixels)
    elif all(c in ch for c in "RGB"):
        planes = [np.asarray(ch[c].pixels) for c in "RGB"]
        planes.append(np.asarray(ch["A"].pixels) if "A" in ch else np.ones_like(planes[0]))
        px = np.stack(planes, axis=-1)
    else:
        raise FaceLibError(f"{path}: EXR has no R, G, B channels (has {sorted(ch)})", "exr.channels")
    precision = "half" if px.dtype == np.float16 else "float"
    if px.ndim == 2:
        px = px[:, :, None]
    if px.shape[2] == 3:
        px = np.concatenate([px, np.ones_like(px[:, :, :1])], axis=2)
    return px.astype(np.float32), precision
