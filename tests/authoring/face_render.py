"""A tiny orthographic z-buffer renderer (numpy + Pillow) to look at meshes in tests.

Not part of the product: the runtime renders for real. This only lets a test (and a
person) see the default face and its blend shapes as PNGs.

    python tests/authoring/face_render.py OUT_DIR   renders the default face and its shapes
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def _rot(yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return rx @ ry


def render(positions, faces, size=360, yaw=0.0, pitch=0.0, extent=None, center=None,
           colors=None, wire=False) -> Image.Image:
    """Lambert-shaded orthographic view looking down -Z (after rotating the mesh by yaw/pitch).

    colors: optional (F, 3) per-face base colour in [0, 1]."""
    p = np.asarray(positions, dtype=np.float64) @ _rot(yaw, pitch).T
    if center is None:
        center = (p.min(axis=0) + p.max(axis=0)) / 2
    if extent is None:
        extent = (p.max(axis=0) - p.min(axis=0))[:2].max() * 1.08
    scale = size / extent
    sx = (p[:, 0] - center[0]) * scale + size / 2
    sy = size / 2 - (p[:, 1] - center[1]) * scale
    f = np.asarray(faces)
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
    light = np.array([0.35, 0.45, 0.82])
    light /= np.linalg.norm(light)
    shade = 0.18 + 0.82 * np.clip(n @ light, 0, 1)
    base = np.ones((len(f), 3)) * np.array([0.86, 0.72, 0.64]) if colors is None else np.asarray(colors)
    back = n[:, 2] <= 0
    img = np.zeros((size, size, 3)) + np.array([0.16, 0.17, 0.2])
    zbuf = np.full((size, size), -np.inf)
    for i in np.nonzero(~back)[0]:
        a, b, c = f[i]
        xs = np.array([sx[a], sx[b], sx[c]])
        ys = np.array([sy[a], sy[b], sy[c]])
        x0, x1 = max(int(np.floor(xs.min())), 0), min(int(np.ceil(xs.max())), size - 1)
        y0, y1 = max(int(np.floor(ys.min())), 0), min(int(np.ceil(ys.max())), size - 1)
        if x1 < x0 or y1 < y0:
            continue
        gx, gy = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        den = (ys[1] - ys[2]) * (xs[0] - xs[2]) + (xs[2] - xs[1]) * (ys[0] - ys[2])
        if abs(den) < 1e-12:
            continue
        l0 = ((ys[1] - ys[2]) * (gx - xs[2]) + (xs[2] - xs[1]) * (gy - ys[2])) / den
        l1 = ((ys[2] - ys[0]) * (gx - xs[2]) + (xs[0] - xs[2]) * (gy - ys[2])) / den
        l2 = 1 - l0 - l1
        m = (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        if not m.any():
            continue
        z = l0 * p[a, 2] + l1 * p[b, 2] + l2 * p[c, 2]
        sub = zbuf[y0:y1 + 1, x0:x1 + 1]
        m &= z > sub
        sub[m] = z[m]
        img[y0:y1 + 1, x0:x1 + 1][m] = base[i] * shade[i]
    out = Image.fromarray((np.clip(img, 0, 1) * 255).astype(np.uint8))
    if wire:
        d = ImageDraw.Draw(out)
        for i in np.nonzero(~back)[0]:
            a, b, c = f[i]
            d.line([(sx[a], sy[a]), (sx[b], sy[b]), (sx[c], sy[c]), (sx[a], sy[a])], fill=(40, 40, 40))
    return out


def sheet(images, labels, cols=4) -> Image.Image:
    w, h = images[0].size
    rows = (len(images) + cols - 1) // cols
    out = Image.new("RGB", (cols * w, rows * (h + 16)), (20, 20, 24))
    d = ImageDraw.Draw(out)
    for k, (im, lab) in enumerate(zip(images, labels)):
        x, y = (k % cols) * w, (k // cols) * (h + 16)
        out.paste(im, (x, y + 16))
        d.text((x + 4, y + 2), lab, fill=(230, 230, 230))
    return out


def main(out_dir: str) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "authoring"))
    from facelib_bake.demo_face import build_face

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from facelib_bake.demo_face import color_map

    face = build_face()
    P, F = face.positions, face.faces_v
    tex = color_map(face, 512).astype(np.float64) / 255.0
    c = face.uv[face.faces_uv].mean(axis=1)
    cols = tex[np.clip(((1 - c[:, 1]) * 512).astype(int), 0, 511), np.clip((c[:, 0] * 512).astype(int), 0, 511)]
    views = [render(P, F, yaw=0, colors=cols), render(P, F, yaw=90, colors=cols), render(P, F, yaw=35, colors=cols),
             render(P, F, yaw=180, colors=cols), render(P, F, yaw=0, pitch=-60, colors=cols)]
    sheet(views, ["front", "left side (+X)", "3/4", "back", "from below"], cols=5).save(out / "neutral.png")
    render(P, F, yaw=0, wire=True, size=900).save(out / "neutral_wire.png")
    ims, labs = [render(P, F, yaw=20)], ["neutral"]
    for name, T in face.targets.items():
        ims.append(render(T, F, yaw=20))
        labs.append(name)
    sheet(ims, labs, cols=4).save(out / "shapes.png")
    side = [render(face.targets["jawOpen"], F, yaw=90), render(P, F, yaw=90)]
    sheet(side, ["jawOpen side", "neutral side"], cols=2).save(out / "jaw_side.png")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "build/demo_face")
