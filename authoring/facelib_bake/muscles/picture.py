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


def _arrow(d, a0, a1, col, width, size, min_len=0.0):
    """Line a0 -> a1 with an arrowhead at a1 (stretched to min_len pixels when shorter)."""
    v = np.asarray(a1, float) - np.asarray(a0, float)
    n = np.linalg.norm(v)
    if n < 1e-6:
        return
    if n < min_len:
        v, n = v / n * min_len, min_len
    a1 = a0 + v
    d.line([tuple(a0), tuple(a1)], fill=col, width=width)
    h = min(size * 0.012, 0.5 * n)
    u = v / n
    nrm = np.array([-u[1], u[0]]) * h * 0.5
    d.polygon([tuple(a1 + u * h * 0.3), tuple(a1 - u * h + nrm), tuple(a1 - u * h - nrm)], fill=col)


def draw_placement(skin: Skin, rig: dict, fields: dict[str, np.ndarray], out_path, face_px: int = 1400,
                   color=None) -> None:
    """Draw to out_path (PNG). The canvas is scaled so the face (the landmarks' UV extent) spans
    about face_px pixels; line widths and text follow face_px, so every face reads alike."""
    mesh = skin.mesh
    if mesh.uv is None:
        raise FaceLibError("the mesh has no UVs: cannot draw the placement in texture space (run `facelib-bake unwrap`)",
                           "muscles.no_uv")
    faces = skin.render_faces
    uv = mesh.uv
    tile = np.floor(np.median(uv[faces.ravel()], axis=0))
    fr_z = np.asarray(rig["frame"]["z"])
    lm_uv = skin.uv_of(np.array(list(rig["landmarks"]["points"].values())), fr_z, 0.3 * rig["frame"]["iod"])
    span = float(np.max(lm_uv.max(0) - lm_uv.min(0)))
    size = int(np.clip(face_px / max(span * 1.6, 1e-3), 1024, 8192))
    ref = face_px * 1.6            # the visual scale: what 'size' was for a face filling the tile
    def px(u):   # UV (OBJ convention) -> pixel, on the skin's tile
        u = np.atleast_2d(u) - tile
        return np.stack([u[:, 0] * size, (1.0 - u[:, 1]) * size], axis=1)

    tex = color or next((mesh.textures.get(p) for p in skin.parts if mesh.textures.get(p)), None)
    if tex:
        try:
            img = Image.open(tex).convert("RGB").resize((size, size))
        except OSError as e:
            raise FaceLibError(f"{tex}: cannot read the colour map ({e})", "input.unreadable") from e
        img = Image.blend(img, Image.new("RGB", img.size, (255, 255, 255)), 0.35)
    else:
        img = Image.new("RGB", (size, size), (250, 250, 250))
        d = ImageDraw.Draw(img)
        P = px(uv[faces.ravel()]).reshape(-1, 3, 2)
        for tri in P:
            d.polygon([tuple(x) for x in tri], outline=(200, 200, 200))
    # PIL replaces (does not blend) RGBA pixels it draws: fills, outlines and arrows each get a layer
    layers = [Image.new("RGBA", img.size, (0, 0, 0, 0)) for _ in range(3)]
    fill_d, line_d, d = (ImageDraw.Draw(x) for x in layers)
    font = _font(max(10, int(ref // 120)))

    lookup = np.full(int(mesh.weld.max()) + 1, -1, dtype=np.int64)
    lookup[skin.wid] = np.arange(len(skin.wid))
    fl = lookup[mesh.weld[faces]]                       # skin render triangles -> local welded ids
    frame_iod = rig["frame"]["iod"]
    fr_axes = np.array([rig["frame"]["x"], rig["frame"]["y"], rig["frame"]["z"]])
    by_name = {m["name"]: m for m in rig["muscles"]}

    def uv_of(points):   # skin UV under points, looking at the face from the front
        return skin.uv_of(points, fr_axes[2], 0.3 * frame_iod)
    names = list(fields)
    labels, boxes, zone_px = [], [], []
    for j, name in enumerate(names):
        f = fields[name]
        mag = np.linalg.norm(f, axis=1)
        if mag.max() <= 0:
            continue
        inzone = mag >= ZONE_FRACTION * mag.max()
        tri = inzone[fl].all(axis=1)
        if tri.any():
            zone_px.append(px(uv[np.unique(faces[tri])]))
        r, g, b = (int(255 * c) for c in colorsys.hsv_to_rgb((j * 0.618034) % 1.0, 0.85, 0.8))
        for t in np.nonzero(tri)[0]:
            fill_d.polygon([tuple(x) for x in px(uv[faces[t]])], fill=(r, g, b, 40))
        # zone outline: edges used by exactly one zone triangle
        e = np.sort(np.concatenate([faces[tri][:, [0, 1]], faces[tri][:, [1, 2]], faces[tri][:, [2, 0]]]), axis=1)
        ue, cnt = np.unique(e, axis=0, return_counts=True)
        for a, c in ue[cnt == 1]:
            line_d.line([tuple(px(uv[a])[0]), tuple(px(uv[c])[0])], fill=(r, g, b, 255), width=max(1, int(ref // 700)))
        # direction, drawn through the surface's UVs: the muscle line (linear), the band's pull
        # (sheet), the ring and its contraction (sphincter), the motion of the peak (lid, jaw)
        col = (r, g, b, 255)
        m = by_name[name]
        geo = m["geometry"]
        lw = max(2, int(ref // 500))
        if m["type"] == "linear":
            a0, a1 = (px(x)[0] for x in uv_of(np.array([geo["insertion"], geo["attachment"]])))
            _arrow(d, a0, a1, col, lw, ref)
            away = a0 - a1
        elif m["type"] == "sheet":
            ins = np.asarray(geo["insertion"])
            a0, a1 = (px(x)[0] for x in uv_of(np.array([ins, ins + np.asarray(geo["direction"]) * geo["length"] * 0.6])))
            _arrow(d, a0, a1, col, lw, ref)
            away = a0 - a1
        elif m["type"] == "sphincter":
            c = np.asarray(geo["centre"]); lx, ly = geo["semi_axes"]
            t = np.linspace(0, 2 * np.pi, 49)
            ring = c + 0.8 * (np.outer(lx * np.cos(t), fr_axes[0]) + np.outer(ly * np.sin(t), fr_axes[1]))
            ring_px = px(uv_of(ring))
            d.line([tuple(x) for x in ring_px], fill=col, width=lw)
            gx, gy, gz = geo["gain"]
            for k, gain in ((0, gx), (12, gy), (24, gx), (36, gy)):
                if gain > 0:
                    tip = c + 0.8 * (1 - 0.5 * gain) * (ring[k] - c)
                    _arrow(d, ring_px[k], px(uv_of(tip[None]))[0], col, lw, ref)
            a0 = px(uv_of(c[None]))[0]
            if gz > 0:   # forward: a circled dot, "out of the picture"
                rr = ref / 120
                d.ellipse([tuple(a0 - rr), tuple(a0 + rr)], outline=col, width=lw)
            a0 = ring_px[12]
            away = ring_px[12] - a0 + (ring_px[12] - px(uv_of(c[None]))[0])
        else:
            i = int(np.argmax(mag))
            p0 = skin.P[i]
            a0, a1 = (px(x)[0] for x in uv_of(np.stack([p0, p0 + f[i] / mag[i] * 0.2 * frame_iod])))
            _arrow(d, a0, a1, col, lw, ref, min_len=ref * 0.03)
            away = a0 - a1
        d.ellipse([tuple(a0 - ref / 300), tuple(a0 + ref / 300)], fill=col)
        tail = a0 - away
        boxes.append([*np.minimum(a0, tail), *np.maximum(a0, tail)])
        labels.append((a0, away, name, (r, g, b)))
    img = img.convert("RGBA")
    for layer in layers:
        img = Image.alpha_composite(img, layer)
    d = ImageDraw.Draw(img)
    placed = []
    for a0, away, name, col in labels:     # behind the arrow's tail, nudged until labels do not overlap
        w, h = d.textbbox((0, 0), name, font=font)[2:]
        n = np.linalg.norm(away)
        u = away / n if n > 1e-6 else np.array([0.0, -1.0])
        c = a0 + u * (0.5 * abs(u[0]) * w + 0.5 * abs(u[1]) * h + ref / 200)
        x, y = c[0] - w / 2, c[1] - h / 2
        for _ in range(40):
            box = (x, y, x + w, y + h)
            if not any(not (box[2] < b[0] or box[0] > b[2] or box[3] < b[1] or box[1] > b[3]) for b in placed):
                break
            y += h * 0.9
        placed.append(box)
        boxes.append(list(box))
        d.rectangle(box, fill=(255, 255, 255, 170))
        d.text((x, y), name, fill=col + (255,), font=font)
    # crop to the bulk of the zones and the labels, so the face fills the picture (stray UV
    # islands, e.g. the inside of the lids, may fall outside)
    if zone_px:   # the middle of the zones
        zp = np.concatenate(zone_px)
        boxes.append([*np.percentile(zp, 10, axis=0), *np.percentile(zp, 90, axis=0)])
    if boxes:
        bb = np.array(boxes)
        m = ref * 0.05
        x0, y0 = max(0, bb[:, 0].min() - m), max(0, bb[:, 1].min() - m)
        x1, y1 = min(size, bb[:, 2].max() + m), min(size, bb[:, 3].max() + m)
        img = img.crop((int(x0), int(y0), int(x1), int(y1)))
    out_path = Path(out_path)
    tmp = out_path.with_name(out_path.name + ".tmp.png")
    img.convert("RGB").save(tmp)
    tmp.replace(out_path)
