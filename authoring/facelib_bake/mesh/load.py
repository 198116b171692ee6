"""Loading a face mesh: any format trimesh reads, parts by material, one flat triangle list.

Returns a `FaceMesh`, the one mesh type the whole authoring side works on. Vertices are
*render vertices*: trimesh splits a position wherever its UVs differ (a UV seam), exactly
as a glb stores it; `weld` maps each render vertex to its welded position within its part,
which is what topology checks and the skin need. Loading a blend-shape target the same way
gives the same vertex order, so `target.positions - neutral.positions` is the displacement.

UV convention: `uv` is always OBJ/OpenGL (v up). glTF stores v down and trimesh flips it
on import; `uv_convention="obj"` undoes that for files in the wild that ignore the spec
(Lee Perry-Smith, see shared/data/lee-perry-smith/SOURCE.md).
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import FaceLibError

GLTF_SUFFIXES = {".glb", ".gltf"}


@dataclass
class FaceMesh:
    positions: np.ndarray            # (N, 3) float64 render-vertex positions, model units
    faces: np.ndarray                # (F, 3) int64 triangles (quads are split by trimesh)
    uv: np.ndarray | None            # (N, 2) float64 TEXCOORD_0, OBJ convention (v up); None = no UVs
    face_part: np.ndarray            # (F,) int32 index into `parts`
    parts: list[str]                 # part (material) names, in load order
    weld: np.ndarray                 # (N,) int64 welded-vertex id (same part + same position)
    textures: dict[str, str] = field(default_factory=dict)   # part -> colour texture path, when the mesh names one
    source: str = ""
    uv_convention: str = "auto"

    @property
    def n_vertices(self) -> int:
        return len(self.positions)

    def vertex_part(self) -> np.ndarray:
        """(N,) part index of each render vertex (from the faces that use it; -1 = unused)."""
        vp = np.full(self.n_vertices, -1, dtype=np.int32)
        vp[self.faces.ravel()] = np.repeat(self.face_part, 3)
        return vp

    def part_faces(self, names) -> np.ndarray:
        """Indices of the faces whose part is in `names`."""
        ids = [i for i, p in enumerate(self.parts) if p in set(names)]
        return np.nonzero(np.isin(self.face_part, ids))[0]

    def submesh(self, names) -> tuple["FaceMesh", np.ndarray]:
        """The parts `names` alone, and the indices of its vertices in this mesh (so a target's
        positions[used] give the submesh's target)."""
        f = self.part_faces(names)
        used, inv = np.unique(self.faces[f], return_inverse=True)
        sub = replace(self, positions=self.positions[used], faces=inv.reshape(-1, 3),
                      uv=None if self.uv is None else self.uv[used], face_part=self.face_part[f],
                      weld=np.unique(self.weld[used], return_inverse=True)[1])
        return sub, used


def _weld(positions: np.ndarray, vertex_part: np.ndarray) -> np.ndarray:
    key = np.concatenate([positions, vertex_part[:, None].astype(np.float64)], axis=1)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


def load_mesh(path: str | os.PathLike, uv_convention: str = "auto") -> FaceMesh:
    """Load `path` as one FaceMesh. Raises FaceLibError (exit 2) for unreadable input.

    uv_convention: "auto" (the file's own: glTF files per spec), "gltf" or "obj" (the file's
    TEXCOORD_0 already has v up, despite being glTF)."""
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise FaceLibError(f"{p}: no such file", "input.missing")
    if p.stat().st_size == 0:
        raise FaceLibError(f"{p}: file is empty", "input.empty")
    if uv_convention not in ("auto", "gltf", "obj"):
        raise FaceLibError(f"unknown UV convention {uv_convention!r} (auto, gltf, obj)", "usage")
    try:
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(str(p), process=False)
    except Exception as e:  # trimesh raises many types for broken files
        raise FaceLibError(f"{p}: cannot be read as a mesh ({type(e).__name__}: {e})", "input.unreadable") from e

    if isinstance(loaded, trimesh.Trimesh):
        geoms = [(getattr(getattr(loaded.visual, "material", None), "name", None) or p.stem, loaded, np.eye(4))]
    elif isinstance(loaded, trimesh.Scene):
        geoms = []
        for node in loaded.graph.nodes_geometry:
            transform, gname = loaded.graph[node]
            g = loaded.geometry[gname]
            if not isinstance(g, trimesh.Trimesh):
                continue
            mat = getattr(getattr(g, "visual", None), "material", None)
            geoms.append((getattr(mat, "name", None) or gname, g, transform))
    else:
        raise FaceLibError(f"{p}: holds no triangle mesh (got {type(loaded).__name__})", "input.not_a_mesh")
    geoms = [g for g in geoms if len(g[1].faces) > 0]
    if not geoms:
        raise FaceLibError(f"{p}: holds no faces", "input.not_a_mesh")
    text = None
    if p.suffix.lower() == ".obj":   # the OBJ's text, read once for its usemtl names and its .mtl maps
        try:
            text = p.read_text(errors="replace")
        except OSError:
            text = None
        geoms = _names_from_usemtl(p, geoms, text)

    positions, faces, uvs, face_part, parts, textures = [], [], [], [], [], {}
    kd = _texture_paths(p, text)        # once: one scan of the OBJ per part cost seconds
    has_uv = all(getattr(g.visual, "uv", None) is not None and len(g.visual.uv) == len(g.vertices) for _, g, _ in geoms)
    offset = 0
    for name, g, transform in geoms:
        v = np.asarray(g.vertices, dtype=np.float64)
        if not np.allclose(transform, np.eye(4)):
            v = trimesh.transformations.transform_points(v, transform)
        if name in parts:
            name = f"{name}.{len(parts)}"
        parts.append(name)
        positions.append(v)
        faces.append(np.asarray(g.faces, dtype=np.int64) + offset)
        face_part.append(np.full(len(g.faces), len(parts) - 1, dtype=np.int32))
        if has_uv:
            uvs.append(np.asarray(g.visual.uv, dtype=np.float64))
        img = getattr(getattr(g.visual, "material", None), "image", None)
        tex = kd.get(name)
        if tex:
            textures[name] = tex
        elif img is not None:
            textures[name] = ""  # embedded image, see package writer
        offset += len(v)

    uv = np.concatenate(uvs) if has_uv else None
    is_gltf = p.suffix.lower() in GLTF_SUFFIXES
    if uv is not None and is_gltf and uv_convention == "obj":
        uv = uv.copy()
        uv[:, 1] = 1.0 - uv[:, 1]   # trimesh applied the spec's flip; this file did not need it
    mesh = FaceMesh(
        positions=np.concatenate(positions), faces=np.concatenate(faces), uv=uv,
        face_part=np.concatenate(face_part), parts=parts, weld=np.zeros(0, dtype=np.int64),
        textures=textures, source=str(p), uv_convention=uv_convention,
    )
    mesh.weld = _weld(mesh.positions, mesh.vertex_part())
    return mesh


def declared_units(mesh_path: str | os.PathLike) -> str:
    """The model's unit when the file says so: an OBJ comment naming a unit, or a model we
    know (ICT-FaceKit is in centimetres); else 'unit'."""
    mesh_path = Path(mesh_path)
    if mesh_path.suffix.lower() != ".obj":
        return "unit"
    try:
        with open(mesh_path, "r", errors="replace") as fh:
            head = [next(fh, "") for _ in range(40)]
    except OSError:
        return "unit"
    text = " ".join(line for line in head if line.startswith("#")).lower()
    for word, unit in (("millimet", "mm"), ("centimet", "cm"), ("units: cm", "cm"), ("units: mm", "mm"),
                       ("units: m", "m"), ("meters", "m"), ("ict facekit", "cm")):
        if word in text:
            return unit
    return "unit"


def obj_mtl_files(path: Path) -> tuple[list[str], list[str]]:
    """(.mtl files the OBJ's mtllib lines name, those of them that do not exist beside it)."""
    named, missing = [], []
    with open(path, "r", errors="replace") as fh:
        for line in fh:
            if line.startswith("mtllib"):
                for name in line.split()[1:]:
                    named.append(name)
                    if not (path.parent / name).is_file():
                        missing.append(name)
    return named, missing


def obj_usemtl_groups(path: Path) -> list[tuple[str, int, np.ndarray]]:
    """Per `usemtl` name, in file order: (name, triangles once fans are split, [min xyz, max xyz]
    of the vertices its faces use)."""
    V = obj_positions(path)
    tris: dict[str, int] = {}
    used: dict[str, list[int]] = {}
    cur = None
    with open(path, "r", errors="replace") as fh:
        for line in fh:
            if line.startswith("usemtl"):
                cur = line.split(None, 1)[1].strip() if len(line.split()) > 1 else None
            elif line.startswith("f ") and cur is not None:
                ids = [int(t.split("/")[0]) for t in line.split()[1:]]
                tris[cur] = tris.get(cur, 0) + max(len(ids) - 2, 0)
                used.setdefault(cur, []).extend(i - 1 if i > 0 else len(V) + i for i in ids)
    out = []
    for name, n in tris.items():
        P = V[np.unique(np.asarray(used[name]))]
        out.append((name, n, np.concatenate([P.min(0), P.max(0)])))
    return out


# what str.splitlines ends a line at; what re's ^ and $ (re.M) take for one
_LINE_BREAK = re.compile("[\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029]")
_NEWLINE = re.compile("\n")


def _word_lines(text: str, word: str, breaks: re.Pattern) -> list[tuple[int, int]]:
    """[start, end) of each line of `text` (lines ended by `breaks`) that starts with `word`, found
    by searching for the word: a Python loop over an OBJ's 100k lines costs more than the rest."""
    out, i = [], text.find(word)
    while i >= 0:
        if i == 0 or breaks.match(text, i - 1):
            end = breaks.search(text, i)
            out.append((i, end.start() if end else len(text)))
        i = text.find(word, i + len(word))
    return out


def obj_usemtl_names(path: Path, text: str | None = None) -> set[str]:
    """The `usemtl` names that faces follow: obj_usemtl_groups' names, without parsing faces
    (`text`: the OBJ's, when the caller has read it)."""
    text = Path(path).read_text(errors="replace") if text is None else text
    found = _word_lines(text, "usemtl", _NEWLINE)
    out = set()
    for k, (i, j) in enumerate(found):
        words = text[i:j].split(None, 1)
        end = found[k + 1][0] if k + 1 < len(found) else len(text)
        if len(words) > 1 and text.find("\nf ", j, end) >= 0:
            out.add(words[1].strip())
    return out


def check_obj_materials(mesh: FaceMesh) -> list:
    """validate: an OBJ whose mtllib names a missing .mtl (its parts are then named from the
    `usemtl` lines; colour textures are lost)."""
    from ..findings import Finding
    path = Path(mesh.source)
    if path.suffix.lower() != ".obj" or not path.is_file():
        return []
    _, missing = obj_mtl_files(path)
    if not missing:
        return []
    return [Finding("mesh.mtl_missing", "warning",
                    f"the material library {', '.join(missing)} named by the OBJ is not beside it: part names come "
                    f"from its usemtl lines ({', '.join(mesh.parts[:6])}{' ...' if len(mesh.parts) > 6 else ''}), "
                    "colour textures are not found",
                    f"copy {missing[0]} next to {path.name} (or remove the mtllib line if the OBJ has no materials)",
                    file=missing[0])]


def _names_from_usemtl(path: Path, geoms, text: str | None = None):
    """trimesh names an OBJ's groups material_0, material_1, ... when their .mtl is missing;
    the `usemtl` lines still say what each group is (M_Teeth, M_GumsTongue ...). Each group
    is matched by its triangle count and bounding box, exactly (a part always keeps both)."""
    names = [g[0] for g in geoms]
    try:
        if set(names) <= obj_usemtl_names(path, text):   # the .mtl was there (or nothing to name): no face parse
            return geoms
        groups = obj_usemtl_groups(path)
    except (OSError, ValueError):
        return geoms
    if not groups or set(names) <= {g[0] for g in groups}:
        return geoms
    free = list(groups)
    out = []
    for name, g, tf in geoms:
        box = np.concatenate([np.asarray(g.vertices).min(0), np.asarray(g.vertices).max(0)])
        cand = [k for k in free if k[1] == len(g.faces)]
        if cand:
            best = min(cand, key=lambda k: float(np.abs(k[2] - box).max()))
            if np.abs(best[2] - box).max() <= 1e-6 * max(1.0, float(np.abs(box).max())):
                free.remove(best)
                name = best[0]
        out.append((name, g, tf))
    return out




def _texture_paths(mesh_path: Path, text: str | None) -> dict[str, str]:
    """{material: its map_Kd} from the OBJ's .mtl files, where it names a file that exists
    (the first such, in mtllib and file order); `text`: the OBJ's (None: not an OBJ, or unreadable)."""
    out: dict[str, str] = {}
    if text is None:
        return out
    for i, j in _word_lines(text, "mtllib", _LINE_BREAK):
        line = text[i:j]
        mtl = mesh_path.parent / line.split(None, 1)[1].strip()
        if not mtl.is_file():
            continue
        current = None
        for ml in mtl.read_text(errors="replace").splitlines():
            ml = ml.strip()
            if ml.startswith("newmtl"):
                current = ml.split(None, 1)[1].strip()
            elif ml.startswith("map_Kd") and current is not None and current not in out:
                f = mtl.parent / ml.split()[-1]
                if f.is_file():
                    out[current] = str(f)
    return out


def obj_positions(path: str | os.PathLike) -> np.ndarray:
    """The `v` lines of an OBJ in file order, (P, 3): what OBJ vertex indices (e.g. a landmark
    file's) refer to. Render vertices are found from these by position."""
    rows = []
    with open(path, "r", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                rows.append(line.split()[1:4])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def load_target(path: str | os.PathLike, neutral: FaceMesh) -> FaceMesh:
    """Load a blend-shape target and check it has the neutral's topology."""
    try:
        t = load_mesh(path, uv_convention=neutral.uv_convention)
    except FaceLibError as e:
        if isinstance(e.__cause__, IndexError) and Path(path).suffix.lower() == ".obj":
            # trimesh's own words for faces that name vertices the file lacks: a target with
            # vertices cut off (a truncated export) is the usual cause, so say that
            with open(path, "rb") as f:
                n_v = sum(1 for ln in f if ln.startswith(b"v "))
            raise FaceLibError(
                f"{path}: its faces name vertices it does not have ({n_v} `v` lines; {e.__cause__}): "
                "a blend-shape target must hold every vertex of the neutral (a truncated export?)",
                "target.topology") from e
        raise
    if t.faces.shape != neutral.faces.shape or not np.array_equal(t.faces, neutral.faces):
        raise FaceLibError(
            f"{path}: topology differs from the neutral ({len(t.positions)} vertices / {len(t.faces)} faces "
            f"vs {len(neutral.positions)} / {len(neutral.faces)}); bake it through texture space with --retopo-target",
            "target.topology")
    return t
