"""Surface textures a package carries: the colour map and the tangent-space normal map.

Where they come from, first match wins: the user's `--color-map` / `--normal-map`; images
embedded in a glb (the skin material's baseColorTexture / normalTexture, glTF 2.0 §3.9);
the OBJ's .mtl (map_Kd; norm, map_Bump or bump). Normal maps are stored in the OpenGL
convention (+Y: green points along B = the UV's v up); `normal_y="down"` (DirectX) flips
green while copying. Each choice goes into the report's notes.
"""
from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np

from .errors import FaceLibError

NEUTRAL_SKIN = (196, 152, 128)
# zlib level of the PNGs the bake draws (default albedo, wrinkle maps): 3 writes a 1024² map
# ~3x faster than PIL's default 6 for ~14% more bytes; the pixels are the same
PNG_LEVEL = 3


def _glb_images(path: Path) -> dict[str, bytes]:
    """{'color': bytes, 'normal': bytes} of the images a glb embeds for its first material
    that has them (bufferView images; data: URIs are not read)."""
    try:
        data = path.read_bytes()
        magic, _, _ = struct.unpack_from("<III", data, 0)
        jlen, _ = struct.unpack_from("<II", data, 12)
        doc = json.loads(data[20:20 + jlen])
        pos = 20 + jlen
        blen, _ = struct.unpack_from("<II", data, pos)
        binc = data[pos + 8:pos + 8 + blen]
    except (OSError, struct.error, ValueError):
        return {}
    if magic != 0x46546C67:
        return {}

    def image_bytes(tex_ref):
        try:
            img = doc["images"][doc["textures"][tex_ref["index"]]["source"]]
            view = doc["bufferViews"][img["bufferView"]]
            start = view.get("byteOffset", 0)
            return binc[start:start + view["byteLength"]]
        except (KeyError, IndexError, TypeError):
            return None

    out = {}
    for mat in doc.get("materials", []):
        for key, ref in (("color", (mat.get("pbrMetallicRoughness") or {}).get("baseColorTexture")),
                         ("normal", mat.get("normalTexture"))):
            if ref is not None and key not in out:
                b = image_bytes(ref)
                if b:
                    out[key] = b
    return out


def _mtl_maps(mesh_path: Path) -> dict[str, Path]:
    """{'color': path, 'normal': path} named by the OBJ's .mtl files (first material naming one)."""
    out: dict[str, Path] = {}
    try:
        libs = [ln.split(None, 1)[1].strip() for ln in mesh_path.read_text(errors="replace").splitlines()
                if ln.startswith("mtllib ")]
    except OSError:
        return out
    for lib in libs:
        mtl = mesh_path.parent / lib
        try:
            lines = mtl.read_text(errors="replace").splitlines()
        except OSError:
            continue
        for ln in lines:
            parts = ln.strip().split()
            if len(parts) < 2:
                continue
            key = {"map_kd": "color", "norm": "normal", "map_bump": "normal", "bump": "normal"}.get(parts[0].lower())
            f = mtl.parent / parts[-1]          # options (-bm 1.0 ...) come before the file name
            if key and key not in out and f.is_file():
                out[key] = f
    return out


def _open(src, what: str):
    from PIL import Image, UnidentifiedImageError

    try:
        im = Image.open(io.BytesIO(src) if isinstance(src, bytes) else src)
        im.load()
        return im.convert("RGB")
    except (OSError, UnidentifiedImageError) as e:
        name = "the embedded image" if isinstance(src, bytes) else str(src)
        raise FaceLibError(f"{what}: cannot read {name} ({e})", "texture.unreadable") from e


def check_normal_map(rgb: np.ndarray, where: str) -> None:
    """A tangent-space normal map points out of the surface: decoded z > 0 almost everywhere.
    An object-space map (or a height map) does not; baking it as one would shade nonsense."""
    z = rgb[:, :, 2].astype(np.float64) / 127.5 - 1.0
    if float(np.mean(z > 0.2)) < 0.9:
        raise FaceLibError(f"{where}: not a tangent-space normal map (blue channel: only "
                           f"{100 * float(np.mean(z > 0.2)):.0f}% of texels point out of the surface)",
                           "texture.not_tangent_normal")


def texture_sources(mesh, skin_parts, color=None):
    """(embedded glb images, .mtl maps, the colour map's source or None: the bake paints the
    default albedo). Reads the model's file once; the bake hands the answer to write_textures."""
    src_path = Path(mesh.source)
    embedded = _glb_images(src_path) if src_path.suffix.lower() in (".glb",) else {}
    mtl = _mtl_maps(src_path) if src_path.suffix.lower() == ".obj" else {}
    return embedded, mtl, color or embedded.get("color") or _part_texture(mesh, skin_parts) or mtl.get("color")


def default_albedo_png(mesh, skin_parts, landmarks: dict | None = None) -> bytes:
    """The default skin albedo (1024²) as PNG bytes: a plausible skin (issue 11: lips,
    cheeks, brows from the landmarks), not flat pink. The bake paints it beside its maps."""
    from PIL import Image

    from .albedo import default_albedo
    from .parts.materials import kind_of
    skin = [p for p in mesh.parts if kind_of(p) == "skin"] or list(skin_parts)
    buf = io.BytesIO()
    img = Image.fromarray(default_albedo(mesh, skin, landmarks or {}, size=1024))
    img.save(buf, format="PNG", compress_level=PNG_LEVEL)
    return buf.getvalue()


def write_textures(w, mesh, skin_parts, notes: list[str], color=None, normal=None, normal_y: str = "up",
                   landmarks: dict | None = None, albedo=None, sources=None) -> dict:
    """Write textures/color.png (always) and textures/normal.png (when the model has one);
    returns the manifest's `textures` object. `albedo`: the default albedo being painted
    already (anything with .result() -> default_albedo_png's bytes), used when no colour map is found;
    `sources`: texture_sources' answer when the caller has it."""
    from PIL import Image

    embedded, mtl, col_src = sources or texture_sources(mesh, skin_parts, color)
    textures = {}

    dst = w.path("textures/color.png")
    im = _found(col_src, color, "colour map", notes)
    if im is not None:
        im.save(dst)
        notes.append("textures/color.png from " + _describe(col_src, color, "baseColorTexture"))
    else:
        dst.write_bytes(albedo.result() if albedo is not None else default_albedo_png(mesh, skin_parts, landmarks))
        notes.append("the mesh names no colour texture; textures/color.png is the default skin albedo (1024², "
                     + ("lips, cheeks and brows from the landmarks)" if landmarks else "no landmarks: tone only)"))
    textures["color"] = "textures/color.png"

    nrm_src = normal or embedded.get("normal") or mtl.get("normal")
    im = _found(nrm_src, normal, "normal map", notes)
    if im is not None:
        rgb = np.asarray(im).copy()
        if normal_y == "down":
            rgb[:, :, 1] = 255 - rgb[:, :, 1]
        check_normal_map(rgb, _describe(nrm_src, normal, "normalTexture"))
        Image.fromarray(rgb).save(w.path("textures/normal.png"))
        notes.append("textures/normal.png (tangent space, OpenGL +Y, on TEXCOORD_0) from "
                     + _describe(nrm_src, normal, "normalTexture") + (" (green flipped: DirectX -Y)" if normal_y == "down" else ""))
        textures["normal"] = "textures/normal.png"
    return textures


def _found(src, given, what: str, notes: list[str]):
    """The image, or None; an unreadable file the user named is an error, one the mesh named a note."""
    if src is None:
        return None
    try:
        return _open(src, what)
    except FaceLibError as e:
        if given is not None:
            raise
        notes.append(f"{e} — left out")
        return None


def _part_texture(mesh, skin_parts):
    """The map_Kd of the skin part with the most faces (mesh.textures, from the loader)."""
    for part in sorted(skin_parts, key=lambda p: -len(mesh.part_faces([p]))):
        if mesh.textures.get(part):
            return Path(mesh.textures[part])
    return next((Path(t) for t in mesh.textures.values() if t), None)


def _describe(src, given, gltf_key: str) -> str:
    if isinstance(src, bytes):
        return f"the glb's embedded {gltf_key}"
    return f"{Path(src).name}" + (" (given)" if given is not None else "")
