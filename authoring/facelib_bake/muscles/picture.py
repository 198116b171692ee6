"""The placement drawn in texture space (the paper's fig. 7): over the colour map (or the UV
layout when there is none), each muscle's zone (where its field moves the skin by at least
10% of its peak) outlined and lightly filled, an arrow from its peak along its pull, and its
name. Drawn on the skin's UV tile; v grows upward (the image is flipped accordingly).
"""
from __future__ import annotations

import colorsys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..errors import FaceLibError
from .skin import Skin

ZONE_FRACTION = 0.10


def _font(size):
    for f in ("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",):
        if Path(f).is_file():
            return ImageFont.truetype(f, size)
    return ImageFont.load_default(size=size)


def draw_placement(skin: Skin, rig: dict, fields: dict[str, np.ndarray], out_path, size: int = 2048) -> None:
    mesh = skin.mesh
    if mesh.uv is None:
        raise FaceLibError("the mesh has no UVs: cannot draw the placement in texture space (run `facelib-bake unwrap`)",
                           "muscles.no_uv")
    faces = skin.render_faces
    uv = mesh.uv
    tile = np.floor(np.median(uv[faces.ravel()], axis=0))
    def px(u):   # UV (OBJ convention) -> pixel, on the skin's tile
        u = np.atleast_2d(u) - tile
        return np.stack([u[:, 0] * size, (1.0 - u[:, 1]) * size], axis=1)

    tex = next((mesh.textures.get(p) for p in skin.parts if mesh.textures.get(p)), None)
    if tex:
        img = Image.open(tex).convert("RGB").resize((size, size))
        img = Image.blend(img, Image.new("RGB", img.size, (255, 255, 255)), 0.35)
    else:
        img = Image.new("RGB", (size, size), (250, 250, 250))
        d = ImageDraw.Draw(img)
        P = px(uv[faces.ravel()]).reshape(-1, 3, 2)
        for tri in P:
            d.polygon([tuple(x) for x in tri], outline=(200, 200, 200))
    over = Image.new("RGBA", img.size, (0, 0, 0, 0))
    d = ImageDraw.Draw(over)
    font = _font(max(10, size // 120))

    lookup = np.full(int(mesh.weld.max()) + 1, -1, dtype=np.int64)
    lookup[skin.wid] = np.arange(len(skin.wid))
    fl = lookup[mesh.weld[faces]]                       # skin render triangles -> local welded ids
    frame_iod = rig["frame"]["iod"]
    names = list(fields)
    labels, boxes = [], []
    for j, name in enumerate(names):
        f = fields[name]
        mag = np.linalg.norm(f, axis=1)
        if mag.max() <= 0:
            continue
        inzone = mag >= ZONE_FRACTION * mag.max()
        tri = inzone[fl].all(axis=1)
        if tri.any():
            zp = px(uv[faces[tri].ravel()])
            boxes.append([*zp.min(0), *zp.max(0)])
        r, g, b = (int(255 * c) for c in colorsys.hsv_to_rgb((j * 0.618034) % 1.0, 0.85, 0.8))
        for t in np.nonzero(tri)[0]:
            d.polygon([tuple(x) for x in px(uv[faces[t]])], fill=(r, g, b, 28))
        # zone outline: edges used by exactly one zone triangle
        e = np.sort(np.concatenate([faces[tri][:, [0, 1]], faces[tri][:, [1, 2]], faces[tri][:, [2, 0]]]), axis=1)
        ue, cnt = np.unique(e, axis=0, return_counts=True)
        for a, c in ue[cnt == 1]:
            d.line([tuple(px(uv[a])[0]), tuple(px(uv[c])[0])], fill=(r, g, b, 255), width=max(1, size // 700))
        # direction: arrow from the peak along the displacement, drawn through the surface's UVs
        i = int(np.argmax(mag))
        p0 = skin.P[i]
        step = f[i] / mag[i] * 0.15 * frame_iod
        u0, u1 = skin.uv_of(np.stack([p0, p0 + step]))
        a0, a1 = px(u0)[0], px(u1)[0]
        v = a1 - a0
        if np.linalg.norm(v) > 1:
            v = v / np.linalg.norm(v) * size * 0.04
            a1 = a0 + v
            d.line([tuple(a0), tuple(a1)], fill=(r, g, b, 255), width=max(2, size // 400))
            nrm = np.array([-v[1], v[0]]) * 0.35
            d.polygon([tuple(a1 + v * 0.4), tuple(a1 + nrm), tuple(a1 - nrm)], fill=(r, g, b, 255))
        d.ellipse([tuple(a0 - size / 300), tuple(a0 + size / 300)], fill=(r, g, b, 255))
        labels.append((a0, name, (r, g, b)))
    img = Image.alpha_composite(img.convert("RGBA"), over)
    d = ImageDraw.Draw(img)
    placed = []
    for a0, name, col in labels:          # nudge labels down until they do not overlap
        x, y = a0 + np.array([size / 250, -size / 120])
        w, h = d.textbbox((0, 0), name, font=font)[2:]
        for _ in range(40):
            box = (x, y, x + w, y + h)
            if not any(not (box[2] < b[0] or box[0] > b[2] or box[3] < b[1] or box[1] > b[3]) for b in placed):
                break
            y += h * 0.9
        placed.append(box)
        boxes.append(list(box))
        d.rectangle(box, fill=(255, 255, 255, 200))
        d.text((x, y), name, fill=col + (255,), font=font)
    # crop to the zones, so the face fills the picture
    if boxes:
        bb = np.array(boxes)
        m = size * 0.03
        x0, y0 = max(0, bb[:, 0].min() - m), max(0, bb[:, 1].min() - m)
        x1, y1 = min(size, bb[:, 2].max() + m), min(size, bb[:, 3].max() + m)
        img = img.crop((int(x0), int(y0), int(x1), int(y1)))
    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".tmp.png")
    img.convert("RGB").save(tmp)
    tmp.replace(out_path)
