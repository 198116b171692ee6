"""Contact sheet of a package: every deformation map and every expression, in texture space.

Each tile shows the tangent-space displacement A·RGB as three panels, d_T (R), d_B (G) and
d_N (B), on one diverging scale symmetric about 0 (blue negative, light grey zero, red
positive, the tile's own ±max), and a fourth panel: the weight A for a map, |E| for an
expression. Texels that no map defines are dark. Expressions are composed exactly as the
runtime's first stage does (docs/DESIGN.md §4.1, eq. 7): E = Σ a_i · A_i · D_i over their weights.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# diverging ramp: blue -> light grey -> red (values at -1, 0, +1)
_NEG = np.array([0.23, 0.30, 0.75])
_ZERO = np.array([0.92, 0.92, 0.92])
_POS = np.array([0.71, 0.02, 0.15])
_EMPTY = np.array([0.10, 0.10, 0.12])
BG = (24, 24, 28)
FG = (230, 230, 230)
DIM = (150, 150, 160)


def diverging(x: np.ndarray, vmax: float, defined: np.ndarray) -> np.ndarray:
    """(H, W) values -> (H, W, 3) float colours in [0, 1]."""
    t = np.clip(x / vmax, -1.0, 1.0)[..., None] if vmax > 0 else np.zeros(x.shape + (1,))
    col = np.where(t < 0, _ZERO + (_NEG - _ZERO) * (-t), _ZERO + (_POS - _ZERO) * t)
    col[~defined] = _EMPTY
    return col


def sequential(x: np.ndarray, vmax: float, defined: np.ndarray) -> np.ndarray:
    """(H, W) values >= 0 -> dark-to-light grey-yellow, (H, W, 3)."""
    t = np.clip(x / vmax, 0.0, 1.0)[..., None] if vmax > 0 else np.zeros(x.shape + (1,))
    col = np.array([0.18, 0.18, 0.22]) + t * np.array([0.80, 0.76, 0.50])
    col[~defined] = _EMPTY
    return col


def robust_max(d: np.ndarray) -> float:
    """The colour scale of a tile: the 99.5th percentile of |component| over the texels that
    move, so a few fitted texels in an eyelid slit (which no vertex samples alone) do not
    wash out the rest; the largest value is printed on the tile as well."""
    a = np.abs(d[np.abs(d).max(axis=-1) > 0])
    return float(np.percentile(a, 99.5)) if a.size else 0.0


def _shrink(img: np.ndarray, size: int) -> np.ndarray:
    """Area-average (H, W, C) float down to (size, size, C) (box filter, Pillow per channel)."""
    from PIL import Image

    if img.shape[0] == size and img.shape[1] == size:
        return img
    chans = [np.asarray(Image.fromarray(img[:, :, c].astype(np.float32), mode="F").resize((size, size), Image.BOX))
             for c in range(img.shape[2])]
    return np.stack(chans, axis=-1)


@dataclass
class Tile:
    title: str
    subtitle: str
    d: np.ndarray            # (H, W, 3) displacement A·RGB, tangent space, model units
    fourth: np.ndarray       # (H, W) weight A (map) or |E| (expression)
    fourth_label: str
    defined: np.ndarray      # (H, W) texels any map defines
    error: str | None = None


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:        # Pillow without FreeType
        return ImageFont.load_default()


def _fit(draw, text: str, font, width: int) -> str:
    """`text` cut with an ellipsis to fit `width` pixels."""
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…"


def render_tile(t: Tile, panel: int):
    """One tile: title line, 2x2 panels (d_T, d_B / d_N, fourth), a scale line."""
    from PIL import Image, ImageDraw

    head, foot, gap = 34, 16, 2
    w = 2 * panel + gap
    img = Image.new("RGB", (w, head + 2 * panel + gap + foot), BG)
    d = ImageDraw.Draw(img)
    f1, f2 = _font(13), _font(10)
    d.text((3, 2), _fit(d, t.title, f1, w - 6), fill=FG, font=f1)
    d.text((3, 19), _fit(d, t.subtitle, f2, w - 6), fill=DIM, font=f2)
    if t.error:
        d.text((6, head + 8), t.error, fill=(240, 120, 110), font=f2)
        return img
    small = _shrink(np.concatenate([t.d, t.fourth[..., None], t.defined[..., None].astype(np.float64)], axis=2), panel)
    dd, four, defined = small[..., :3], small[..., 3], small[..., 4] > 0.5
    vmax = robust_max(t.d)
    panels = [diverging(dd[..., k], vmax, defined) for k in range(3)]
    fmax = float(t.fourth.max())
    panels.append(sequential(four, fmax if fmax > 0 else 1.0, defined))
    labels = ["d_T (R)", "d_B (G)", "d_N (B)", t.fourth_label]
    for k, (pnl, lab) in enumerate(zip(panels, labels)):
        x, y = (k % 2) * (panel + gap), head + (k // 2) * (panel + gap)
        img.paste(Image.fromarray((pnl * 255).astype(np.uint8)), (x, y))
        tw = int(d.textlength(lab, font=f2)) + 6
        d.rectangle([x, y, x + tw, y + 13], fill=(0, 0, 0))
        d.text((x + 3, y + 1), lab, fill=FG, font=f2)
    d.text((3, head + 2 * panel + gap + 2), f"colour ±{vmax:.3g} (99.5th pct of |component|)", fill=DIM, font=f2)
    return img


def legend(width: int, title: str, info: str):
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, 58), BG)
    d = ImageDraw.Draw(img)
    d.text((8, 6), title, fill=FG, font=_font(16))
    d.text((8, 28), info, fill=DIM, font=_font(11))
    ramp = np.linspace(-1, 1, 160)[None, :].repeat(10, axis=0)
    col = diverging(ramp, 1.0, np.ones_like(ramp, bool))
    d.text((8, 42), "-max", fill=DIM, font=_font(10))
    img.paste(Image.fromarray((col * 255).astype(np.uint8)), (40, 44))
    d.text((206, 42), "+max     dark: no map defines the texel", fill=DIM, font=_font(10))
    return img


def contact_sheet(sections: list[tuple[str, list[Tile]]], title: str, info: str, panel: int = 112, columns: int = 6):
    """Tiles in rows under section headings, a legend on top -> PIL image."""
    from PIL import Image, ImageDraw

    tiles = [(name, [render_tile(t, panel) for t in ts]) for name, ts in sections]
    tw, th = (2 * panel + 2), None
    for _, ims in tiles:
        if ims:
            th = ims[0].size[1]
            break
    th = th or 40
    pad = 8
    width = columns * (tw + pad) + pad
    height = 58
    for name, ims in tiles:
        rows = (len(ims) + columns - 1) // columns
        height += 26 + rows * (th + pad)
    sheet = Image.new("RGB", (width, height), BG)
    sheet.paste(legend(width, title, info), (0, 0))
    d = ImageDraw.Draw(sheet)
    y = 58
    for name, ims in tiles:
        d.text((pad, y + 5), f"{name} ({len(ims)})", fill=FG, font=_font(14))
        y += 26
        for k, im in enumerate(ims):
            sheet.paste(im, (pad + (k % columns) * (tw + pad), y + (k // columns) * (th + pad)))
        y += ((len(ims) + columns - 1) // columns) * (th + pad)
    return sheet


def _active_box(loaded: dict, margin: int = 4):
    """Square texel box (y0, y1, x0, x1) around every defined texel of every map: all tiles
    show the same crop, so they compare; None when nothing is defined."""
    if not loaded:
        return None
    any_def = None
    for rgba in loaded.values():
        m = (rgba[..., 3] > 0) | (np.abs(rgba[..., :3]).max(axis=2) > 0)
        any_def = m if any_def is None else any_def | m
    if not any_def.any():
        return None
    h, w = any_def.shape
    ys, xs = np.nonzero(any_def)
    y0, y1, x0, x1 = ys.min() - margin, ys.max() + 1 + margin, xs.min() - margin, xs.max() + 1 + margin
    side = min(max(y1 - y0, x1 - x0), h, w)
    cy, cx = (y0 + y1) // 2, (x0 + x1) // 2
    y0 = int(np.clip(cy - side // 2, 0, h - side))
    x0 = int(np.clip(cx - side // 2, 0, w - side))
    return y0, y0 + side, x0, x0 + side


def package_tiles(root: Path, manifest: dict, expressions: dict | None, read_map):
    """Map tiles and expression tiles for a package (read_map: path -> (rgba, precision))."""
    units = manifest.get("units", "")
    maps, loaded, errors = [], {}, []
    for e in manifest.get("maps", []):
        name = e.get("name", "?")
        try:
            rgba, _ = read_map(root / e["file"])
            rgba = np.nan_to_num(rgba.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        except Exception as ex:  # noqa: BLE001 - shown on the tile, reported by the caller
            errors.append(f"map {name}: {ex}")
            maps.append(Tile(name, "", np.zeros((1, 1, 3)), np.zeros((1, 1)), "A", np.zeros((1, 1), bool),
                             error="unreadable (run facelib-bake check)"))
            continue
        loaded[name] = rgba
        d = rgba[..., :3] * rgba[..., 3:4]
        defined = (rgba[..., 3] > 0) | (np.abs(rgba[..., :3]).max(axis=2) > 0)
        mx = float(np.linalg.norm(d, axis=2).max())
        md = e.get("max_displacement")
        src = e.get("source", "")
        arkit = e.get("arkit")
        shown = md if isinstance(md, (int, float)) else mx
        sub = f"max |d| {shown:.3g} {units} (texels {mx:.3g}) · {src}{' ' + arkit if arkit and arkit != name else ''}"
        maps.append(Tile(name, sub, d, rgba[..., 3], "A (weight)", defined))
    exprs = []
    crop = _active_box(loaded)
    if crop is not None:
        y0, y1, x0, x1 = crop
        for t in maps:
            if t.error is None:
                t.d, t.fourth, t.defined = t.d[y0:y1, x0:x1], t.fourth[y0:y1, x0:x1], t.defined[y0:y1, x0:x1]
        loaded = {k: v[y0:y1, x0:x1] for k, v in loaded.items()}
    shape = next(iter(loaded.values())).shape[:2] if loaded else None
    any_defined = None
    if loaded:
        any_defined = np.zeros(shape, bool)
        for rgba in loaded.values():
            any_defined |= (rgba[..., 3] > 0) | (np.abs(rgba[..., :3]).max(axis=2) > 0)
    for ex in (expressions or {}).get("expressions", []):
        if shape is None:
            break
        E = np.zeros(shape + (3,))
        used, unknown = [], []
        for mname, a in (ex.get("weights") or {}).items():
            if mname not in loaded or not a:
                unknown += [mname] if mname not in loaded else []
                continue
            rgba = loaded[mname]
            E += float(a) * rgba[..., 3:4] * rgba[..., :3]
            used.append(f"{mname} {a:g}")
        mag = np.linalg.norm(E, axis=2)
        desc = ", ".join(used[:3]) + (f" +{len(used) - 3}" if len(used) > 3 else "")
        sub = f"{ex.get('kind', '')} · max |E| {mag.max():.3g} {units} · {desc}"
        if unknown:
            sub += f" · unknown: {', '.join(unknown[:2])}"
        exprs.append(Tile(ex.get("name", "?"), sub, E, mag, "|E|", any_defined))
    return maps, exprs, errors
