"""Tiny constructed meshes for the validate/unwrap tests, written as OBJ (or glb) files.

`face_grid` is a flat "face" in the XY plane looking down +Z (Y up), with two eye holes and
a mouth hole cut out, planar UVs in the unit tile: it validates clean, and each test bends
one thing about it to trigger one finding.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def grid(n: int = 24, size: float = 20.0):
    """(n+1)² vertices over [-size/2, size/2]² (z = 0), 2·n² CCW triangles seen from +Z, uv in [0, 1]."""
    t = np.linspace(0.0, 1.0, n + 1)
    u, v = np.meshgrid(t, t)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    pos = np.concatenate([(uv - 0.5) * size, np.zeros((len(uv), 1))], axis=1)
    faces = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            faces += [(a, b, c), (a, c, d)]
    return pos, np.array(faces), uv


def face_grid(n: int = 24, size: float = 20.0, holes: bool = True):
    """A flat face with eye and mouth holes (faces removed), bulged forward in the middle."""
    pos, faces, uv = grid(n, size)
    pos[:, 2] = 3.0 * np.exp(-(pos[:, 0] ** 2 + pos[:, 1] ** 2) / (0.3 * size) ** 2)
    if holes:
        c = pos[faces].mean(axis=1)
        eye = lambda x0: ((c[:, 0] - x0) / 1.8) ** 2 + ((c[:, 1] - 2.5) / 1.0) ** 2 < 1.0
        mouth = ((c[:, 0]) / 2.6) ** 2 + ((c[:, 1] + 4.0) / 0.6) ** 2 < 1.0
        faces = faces[~(eye(-3.2) | eye(3.2) | mouth)]
    return pos, faces, uv


def write_obj(path: Path, pos, faces, uv=None, parts=None, face_uv=None, with_mtl=True) -> Path:
    """OBJ with optional `vt` (per vertex, or per corner with face_uv=(F,3) vt indices) and
    `usemtl` parts (parts: (F,) names); with_mtl=False names the .mtl but does not write it."""
    lines = []
    if parts is not None:   # trimesh names parts by material only when the .mtl defines them
        mtl = path.with_suffix(".mtl")
        if with_mtl:
            mtl.write_text("".join(f"newmtl {p}\nKd 0.8 0.8 0.8\n" for p in dict.fromkeys(parts)))
        lines.append(f"mtllib {mtl.name}")
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in pos]
    if uv is not None:
        lines += [f"vt {a:.9g} {b:.9g}" for a, b in uv]
    current = None
    for k, f in enumerate(faces):
        if parts is not None and parts[k] != current:
            current = parts[k]
            lines.append(f"usemtl {current}")
        if uv is None:
            lines.append("f " + " ".join(str(i + 1) for i in f))
        else:
            t = face_uv[k] if face_uv is not None else f
            lines.append("f " + " ".join(f"{i + 1}/{j + 1}" for i, j in zip(f, t)))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_glb(path: Path, pos, faces, uv) -> Path:
    """A glb through trimesh; `uv` in our convention (v up): trimesh stores it per the glTF spec."""
    import trimesh
    from trimesh.visual.texture import TextureVisuals
    m = trimesh.Trimesh(pos, faces, visual=TextureVisuals(uv=uv), process=False)
    path.write_bytes(m.export(file_type="glb"))
    return path


def tube(a, b, radius: float, n: int = 16, rings: int = 6):
    """An open cylinder from point a to point b (both ends open: two boundary loops), outward faces."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ax = (b - a) / np.linalg.norm(b - a)
    u = np.cross(ax, [0.0, 0.0, 1.0] if abs(ax[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(ax, u)
    t = np.linspace(0, 1, rings + 1)
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = (a + t[:, None, None] * (b - a) + radius * (np.cos(ang)[None, :, None] * u + np.sin(ang)[None, :, None] * v))
    pos = pos.reshape(-1, 3)
    faces = []
    for r in range(rings):
        for k in range(n):
            i, j = r * n + k, r * n + (k + 1) % n
            faces += [(i, j, j + n), (i, j + n, i + n)]
    return pos, np.array(faces)


def character(face_obj: Path, out: Path, scale: float = 0.1, face: bool = True) -> Path:
    """A whole character in decimetres (scale = 0.1 for a face in cm): the face on top of a
    body of open tubes (torso, arms in a T-pose, legs: their open ends are holes of like size,
    left and right of the midline), a helper tube beside the head and a hidden one inside the
    torso; OBJ without its .mtl. face=False leaves the head out (a body with no face)."""
    import trimesh
    pieces = []
    if face:
        head = trimesh.load(str(face_obj), process=False, force="mesh")
        pieces.append(("skin", np.asarray(head.vertices) * scale, np.asarray(head.faces)))
    body = [tube([0, -1.9, -0.3], [0, -7.5, -0.3], 1.5), tube([1.5, -3.0, -0.3], [7.0, -3.0, -0.3], 0.4),
            tube([-1.5, -3.0, -0.3], [-7.0, -3.0, -0.3], 0.4), tube([0.8, -7.5, -0.3], [0.8, -16.0, -0.3], 0.6),
            tube([-0.8, -7.5, -0.3], [-0.8, -16.0, -0.3], 0.6)]
    pieces += [("body", p, f) for p, f in body]
    pieces.append(("helper", *tube([4.0, 0.0, -0.3], [4.0, 0.0, 0.3], 0.15)))      # a locator beside the head
    pieces.append(("hidden", *tube([0.3, -4.0, -0.6], [-0.3, -4.0, -0.6], 0.12)))   # a proxy inside the torso
    pos, faces, parts, off = [], [], [], 0
    for name, p, f in pieces:
        pos.append(p)
        faces.append(f + off)
        parts += [name] * len(f)
        off += len(p)
    return write_obj(out, np.concatenate(pos), np.concatenate(faces), parts=parts, with_mtl=False)
