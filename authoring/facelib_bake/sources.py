"""The bake's other sources (paper §4.4): sculpted vector displacement maps, painted
weight masks, and targets re-meshed with a different topology but matching UVs.

Each gives what the baker bakes: a source `(name, displacement (N, 3) model space per
render vertex, meta)` (docs/CONTRACTS.md), or for a mask the weight per vertex.

Vector displacement maps (VDM). ZBrush, Mudbox and Blender export the displacement of a
sculpt as an RGB float image over the mesh's UVs (TEXCOORD_0, one tile, u right, v up, row
0 of the file the top row, as in our maps). The tangent convention assumed by default,
`axes="T,B,N"`, is ours (docs/DESIGN.md §2.5): R along the tangent T (direction of growing u), G
along the bitangent B = w·(N × T) (growing v), B along the normal N, in model units, zero
meaning rest. That is Blender's "Tangent" vector displacement bake and Mudbox's "Relative
Tangent" export. Exports that differ name their mapping with `axes`: a sign flips an axis
and the order permutes them, e.g. "T,-B,N" for a map made with Y (G) pointing down
(DirectX-style, ZBrush with Flip G), "T,N,B" for Y-up exports that put the normal in G
(ZBrush's defaults vary by version: check one known stroke). `scale` converts the sculpting
app's units to the model's; `mid` is the value that means "no displacement" (0 for float
EXRs, 0.5 for maps stored in [0, 1]). An A channel, where the file has one, weights the
displacement (A·RGB, as in our own maps); without one the weight is 1 everywhere the map
is defined — the baker adds A.

Masks. A greyscale PNG (8 or 16 bit; a colour PNG is read as its luminance) over
TEXCOORD_0, white = 1: the weight the baker stores as A for one map, e.g. painted black on
the right half to make a left-only shape out of a symmetric one.

Re-topologised targets. A target with other vertices and triangles but the neutral's UV
layout (a re-meshed scan, a subdivided sculpt) cannot be subtracted vertex by vertex; it is
baked through texture space: the target's position field over its UV triangles minus the
neutral's, evaluated at the neutral's UVs. The neutral's own field at its own vertex UV is
the vertex itself, and the target's is read exactly (the target triangle under that UV,
barycentric), which is what a position map of the target would give at infinite
resolution: no resampling error is added before the bake's own fit.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .errors import FaceLibError
from .mesh.load import FaceMesh

MAX_UNCOVERED = 0.05      # fraction of a re-topologised target's vertices that may fall in gaps

AXES_PRESETS = {
    "blender": "T,B,N", "mudbox": "T,B,N", "tbn": "T,B,N",
    "flip-y": "T,-B,N", "directx": "T,-B,N",
}


def parse_axes(axes: str) -> np.ndarray:
    """'T,-B,N' -> (3, 3) matrix M with model-space d = M-weighted frame axes: row c says which
    frame axis (T, B, N) and sign channel c (R, G, B) stands for."""
    spec = AXES_PRESETS.get(axes.strip().lower(), axes)
    parts = [p.strip().upper() for p in spec.split(",")]
    M = np.zeros((3, 3))
    seen = set()
    if len(parts) != 3:
        raise FaceLibError(f"VDM axes {axes!r}: expected three of T, B, N (e.g. 'T,-B,N') or one of "
                           f"{', '.join(sorted(AXES_PRESETS))}", "usage")
    for c, p in enumerate(parts):
        sign = -1.0 if p.startswith("-") else 1.0
        ax = p.lstrip("+-")
        if ax not in ("T", "B", "N") or ax in seen:
            raise FaceLibError(f"VDM axes {axes!r}: each of T, B, N exactly once, optionally signed", "usage")
        seen.add(ax)
        M[c, "TBN".index(ax)] = sign
    return M


def read_exr_rgba(path: str | os.PathLike) -> tuple[np.ndarray, bool]:
    """Any scanline/tiled EXR with R, G, B (A optional), any size and pixel type ->
    ((H, W, 4) float64, has_alpha). Row 0 = top row of the display window."""
    import OpenEXR

    p = Path(path)
    if not p.is_file():
        raise FaceLibError(f"{p}: no such file", "input.missing")
    try:
        f = OpenEXR.File(str(p))
        ch = f.channels()
    except Exception as e:  # the binding raises plain exceptions for broken files
        raise FaceLibError(f"{p}: not a readable EXR ({e})", "vdm.unreadable") from e
    planes = {}
    for key, c in ch.items():
        px = np.asarray(c.pixels)
        if px.ndim == 3:       # interleaved group, e.g. "RGB" / "RGBA"
            for i, letter in enumerate(key[-px.shape[2]:] if len(key) >= px.shape[2] else "RGBA"[:px.shape[2]]):
                planes[letter] = px[:, :, i]
        else:
            planes[key.split(".")[-1]] = px
    if not all(k in planes for k in "RGB"):
        raise FaceLibError(f"{p}: a vector displacement map needs R, G and B channels (has {', '.join(sorted(planes))})",
                           "vdm.channels")
    H, W = planes["R"].shape
    out = np.ones((H, W, 4))
    for i, k in enumerate("RGB"):
        out[:, :, i] = planes[k]
    has_a = "A" in planes
    if has_a:
        out[:, :, 3] = planes["A"]
    if not np.isfinite(out).all():
        raise FaceLibError(f"{p}: holds NaN or infinite values", "vdm.nonfinite")
    return out, has_a


def _in_tile(uv: np.ndarray) -> np.ndarray:
    return np.isfinite(uv).all(1) & (uv >= 0.0).all(1) & (uv <= 1.0).all(1)


def _vertex_uv(mesh: FaceMesh, uv, what: str) -> np.ndarray:
    uv = mesh.uv if uv is None else np.asarray(uv, dtype=np.float64)
    if uv is None:
        raise FaceLibError(f"{what} is addressed by TEXCOORD_0, and {mesh.source or 'the mesh'} has no UVs", "uv.missing")
    if uv.shape != (mesh.n_vertices, 2):
        raise FaceLibError(f"{what}: one UV per render vertex needed", "usage")
    return uv


def _vertex_mask(mesh: FaceMesh, parts) -> np.ndarray:
    if parts is None:
        return np.ones(mesh.n_vertices, bool)
    unknown = [p for p in parts if p not in mesh.parts]
    if unknown:
        raise FaceLibError(f"no such material: {', '.join(unknown)} (have {', '.join(mesh.parts)})", "usage")
    return np.isin(mesh.vertex_part(), [mesh.parts.index(p) for p in parts])


def vdm_source(name: str, exr_path, mesh: FaceMesh, frames, uv=None, axes: str = "T,B,N",
               scale: float = 1.0, mid: float = 0.0, flip_v: bool = False, parts=None):
    """A tangent-space vector displacement map (EXR) as a per-vertex source.

    frames: (T, B, N, ...) per render vertex following TEXCOORD_0, as the sculpting app
    computed them (frames.tangent_frames over mesh.uv); the result is in model space, and the
    baker takes it into the package's own frames like any other source. Vertices whose UV
    lies outside the 0..1 tile (other UDIM tiles) or outside `parts` get no displacement."""
    from .frames import from_tangent
    from .raster import sample_bilinear

    uv = _vertex_uv(mesh, uv, f"--vdm {name}")
    M = parse_axes(axes)
    img, has_a = read_exr_rgba(exr_path)
    rgb = (img[:, :, :3] - mid) * float(scale)
    if has_a:
        rgb = rgb * img[:, :, 3:4]
    if flip_v:
        rgb = rgb[::-1]
    use = _in_tile(uv) & _vertex_mask(mesh, parts)
    chan = np.zeros((mesh.n_vertices, 3))
    chan[use] = sample_bilinear(rgb, uv[use])
    disp = from_tangent(chan @ M, frames)
    disp[~use] = 0.0
    meta = {"source": "vdm", "file": Path(exr_path).name, "axes": axes,
            "resolution": [int(img.shape[1]), int(img.shape[0])], "vertices_outside_tile": int((~use).sum())}
    return name, disp, meta


def mask_weight(png_path, mesh: FaceMesh, uv=None, outside: float = 1.0) -> np.ndarray:
    """(N,) weight in [0, 1] painted in a greyscale PNG over TEXCOORD_0 (white = 1), bilinear.
    Vertices whose UV is outside the 0..1 tile keep `outside` (the mask paints one tile)."""
    from PIL import Image, UnidentifiedImageError

    from .raster import sample_bilinear

    uv = _vertex_uv(mesh, uv, "--mask")
    p = Path(png_path)
    if not p.is_file():
        raise FaceLibError(f"{p}: no such file", "input.missing")
    try:
        with Image.open(p) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I;16L", "I"):
                a = np.asarray(im, dtype=np.float64) / (65535.0 if im.mode.startswith("I;16") or
                                                         np.asarray(im).max() > 255 else 255.0)
            elif im.mode == "F":
                a = np.asarray(im, dtype=np.float64)
            else:
                a = np.asarray(im.convert("L"), dtype=np.float64) / 255.0
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise FaceLibError(f"{p}: not a readable image ({e})", "mask.unreadable") from e
    if a.ndim != 2 or min(a.shape) < 1:
        raise FaceLibError(f"{p}: expected a greyscale image", "mask.unreadable")
    w = np.full(mesh.n_vertices, float(outside))
    inside = _in_tile(uv)
    w[inside] = sample_bilinear(a, uv[inside])
    return np.clip(w, 0.0, 1.0)


def retopo_source(name: str, target_path, mesh: FaceMesh, uv=None, parts=None, tolerance: float = 2e-3):
    """A target with another topology but the neutral's UVs, baked through texture space.

    Each neutral render vertex reads the target's surface at its own UV: the target triangle
    under that UV (within the part of the same name when the target has it; the 3D distance
    breaks ties where UVs overlap) gives the point by barycentric interpolation.
    A vertex farther than `tolerance` (UV units) from every target triangle is uncovered and
    takes the displacement of the nearest covered vertex of its part; if more than 5% of the
    vertices are uncovered, the target's UVs do not match and the bake stops."""
    from .lods import locate
    from .mesh.load import load_mesh

    uv = _vertex_uv(mesh, uv, f"--retopo-target {name}")
    target = load_mesh(target_path, uv_convention=mesh.uv_convention)
    if target.uv is None:
        raise FaceLibError(f"{target_path}: the target has no UVs; a re-topologised target is matched by its UVs",
                           "target.no_uv")
    want = _vertex_mask(mesh, parts)
    vpart = mesh.vertex_part()
    disp = np.zeros((mesh.n_vertices, 3))
    found = np.zeros(mesh.n_vertices, bool)
    groups = []
    shared = [p for p in mesh.parts if p in target.parts]
    for pi, pname in enumerate(mesh.parts):
        sel = want & (vpart == pi)
        if not sel.any():
            continue
        tf = target.part_faces([pname]) if pname in shared else np.arange(len(target.faces))
        if pname not in shared and shared:
            continue           # the target names its parts and this one is not among them: at rest
        groups.append((sel, tf))
    for sel, tf in groups:
        q = np.nonzero(sel)[0]
        f, b = locate(uv[q], mesh.positions[q], target.uv, target.positions, target.faces[tf], k=16)
        tri = target.faces[tf][f]
        got_uv = (target.uv[tri] * b[:, :, None]).sum(1)
        ok = np.linalg.norm(got_uv - uv[q], axis=1) <= tolerance
        pos = (target.positions[tri] * b[:, :, None]).sum(1)
        disp[q[ok]] = pos[ok] - mesh.positions[q[ok]]
        found[q[ok]] = True
    considered = np.zeros(mesh.n_vertices, bool)
    for sel, _ in groups:
        considered |= sel
    gap = considered & ~found
    uncovered = int(gap.sum())
    if considered.any() and uncovered > MAX_UNCOVERED * considered.sum():
        raise FaceLibError(f"{target_path}: {uncovered} of {int(considered.sum())} neutral vertices have no target "
                           f"triangle under their UV (tolerance {tolerance:g}); the target's UVs do not match the "
                           f"neutral's", "target.uv_mismatch")
    if uncovered:
        # small gaps (a re-meshed scan stops short of a chart border or an eyelid slit):
        # take the displacement of the nearest covered vertex of the same part
        from scipy.spatial import cKDTree
        for pi in np.unique(vpart[gap]):
            have = found & (vpart == pi)
            hole = gap & (vpart == pi)
            if have.any():
                _, near = cKDTree(mesh.positions[have]).query(mesh.positions[hole])
                disp[hole] = disp[have][near]
    meta = {"source": "blendshape", "arkit": name, "via": "texture space (re-topologised target)",
            "target_vertices": int(target.n_vertices), "uncovered": uncovered}
    return name, disp, meta
