"""`facelib-bake bake MESH --blendshapes DIR|FILE... --out NAME.facepkg`: write a package.

Gathers the sources (OBJ/glb blend-shape targets, glTF morph targets, muscles, vector
displacement maps, re-topologised targets), then hands them to `bake_package`
(facelib_bake/bake.py), which fits, measures and writes the package atomically.
"""
from __future__ import annotations

import json
import operator
import re
import sys
import warnings
from pathlib import Path

import click
import numpy as np

from ..errors import EXIT_FINDINGS, EXIT_OK, FaceLibError
from ..workers import Workers

MESH_SUFFIXES = {".obj", ".glb", ".gltf", ".ply", ".off", ".stl"}


def __getattr__(name):
    """bake_package, the core others plug into, re-exported here; imported only when asked
    (cli starts reading the targets before the bake's own imports)."""
    if name == "bake_package":
        from ..bake import bake_package
        return bake_package
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _units(mesh_path: Path) -> str:
    from ..mesh.load import declared_units
    return declared_units(mesh_path)


def _shape_files(items: tuple[str, ...], neutral: Path) -> list[Path]:
    files = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in MESH_SUFFIXES and q.resolve() != neutral.resolve())
            if not found:
                raise FaceLibError(f"{p}: no mesh files in this directory", "input.missing")
            files.extend(found)
        elif p.is_file():
            files.append(p)
        else:
            raise FaceLibError(f"{p}: no such file or directory", "input.missing")
    return files


# An OBJ `v` line's fields, and the lines a target's key leaves out (`v` lines, comments,
# blank lines: bytes.strip's whitespace), each matched from the newline before it (the text
# gets one in front): a literal first character lets the regex engine skip ahead, 5x faster
# than ^ in MULTILINE mode.
_V_LINE = re.compile(rb"\nv ([^\n]*)")
_REST_DROP = re.compile(rb"\n(?:v [^\n]*|#[^\n]*|[ \t\x0b\x0c]*)(?=\n|\Z)")
# a face line's vertex indices: the first number of each `v`, `v/vt`, `v//vn`, `v/vt/vn` token
_USEMTL_OR_F = re.compile(rb"\n(usemtl|f)[ \t]([^\n]*)")
_F_TOKEN = re.compile(rb"[ \t](-?\d+)(?:/(-?\d*))?")
_VT_LINE = re.compile(rb"\nvt ([^\n]*)")
_USEMTL = re.compile(rb"\nusemtl[ \t]([^\n]*)")
_F_LINE = re.compile(rb"\nf[ \t]")
_DIGITS = b"0123456789"


def _lf(text: bytes) -> bytes:
    """Line ends made \\n (CRLF and CR, the ends bytes.splitlines knows)."""
    return text.replace(b"\r\n", b"\n").replace(b"\r", b"\n") if b"\r" in text else text


def _v_block(text: bytes, kind: bytes = b"v ") -> tuple[int, int] | None:
    """[start, end) of the text's `v` lines (`kind`: b"vt " for the UVs') when they are one run
    of lines (ICT-FaceKit's and most exporters' layout), else None."""
    nk = b"\n" + kind
    i0 = 0 if text.startswith(kind) else text.find(nk) + 1
    if i0 == 0 and not text.startswith(kind):
        return None
    i1 = text.find(b"\n", text.rfind(nk) + 1)
    i1 = len(text) if i1 < 0 else i1
    if text.count(b"\n", i0, i1) != text.count(nk, i0, i1):
        return None
    return i0, i1


class _ObjTargets:
    """Fast path for OBJ targets that repeat the neutral's every non-`v` line (same faces,
    same UVs, same materials: ICT-FaceKit's 57 shapes): only their `v` lines are parsed, and
    of those only the lines whose text differs from the neutral's (the rest are the neutral's
    numbers, bit for bit). Reading a target's positions (`positions`) needs no mesh, so it
    can run while the neutral loads; `bind(mesh)` then says which OBJ vertex each render
    vertex is: by position and part, where those tell them apart (ICT has 468 coincident
    vertices, lash roots on skin, that targets move apart: they lie in different parts), else
    by loading, once, a copy of the neutral whose `v` lines hold their own index. Anything
    else goes through the full loader (load_target)."""

    def __init__(self, neutral_path: Path):
        self.ok = False
        self.path = neutral_path
        if neutral_path.suffix.lower() != ".obj":
            return
        try:
            text = neutral_path.read_bytes()
        except OSError:
            return
        text = self.text = _lf(text)
        v, self.key = self._split(text)
        self.P = self._v(v)
        if len(self.P) == 0:
            return
        self.block = _v_block(text)
        if self.block is not None:
            i0, i1 = self.block
            self.head, self.tail = text[:i0], text[i1:]
            self.lines = text[i0:i1].split(b"\n")
            if len(self.lines) != len(self.P):
                self.block = None
        self.ok = True

    def bind(self, mesh, indexed=None) -> bool:
        """Which OBJ vertex each of `mesh`'s render vertices is (False: no fast path).
        `indexed`: index_mesh(path) being loaded already (a workers.Task), or None."""
        if not self.ok:
            return False
        self.ok = False
        index = self._index_by_part(mesh) if indexed is None else None
        if index is None:
            im = indexed.result() if indexed is not None else self.index_mesh(self.path)
            if im is None or im.faces.shape != mesh.faces.shape or not np.array_equal(im.faces, mesh.faces):
                return False
            index = np.rint(im.positions[:, 0]).astype(np.int64)
        if index.min() < 0 or index.max() >= len(self.P) or not np.array_equal(self.P[index], mesh.positions):
            return False
        self.index, self.neutral, self.ok = index, mesh.positions, True
        return True

    def uses(self):
        """The (`v`, `vt`) pairs the faces use, per `usemtl` group: (v, vt or None, group id per
        pair, group names, the `vt` coordinates or None), 0-based; None where the faces are not
        all in named groups or use relative indices. Needs no mesh: read_early works it out
        beside the neutral's loading."""
        if hasattr(self, "_uses"):
            return self._uses
        self._uses = self._uses_runs()
        if self._uses is not None:
            return self._uses
        names: dict[bytes, int] = {}
        groups: dict[int, list[bytes]] = {}
        cur = None
        for kind, rest in _USEMTL_OR_F.findall(b"\n" + self.text):
            if kind == b"usemtl":
                cur = names.setdefault(rest.strip(), len(names))
            elif cur is None:
                return None
            else:
                groups.setdefault(cur, []).append(rest)
        if not groups:
            return None
        cols, group = [], []
        for q, lines in groups.items():
            tok = _F_TOKEN.findall(b" " + b" ".join(lines))
            cols += tok
            group.append(np.full(len(tok), q, dtype=np.int64))
        tok = np.array(cols, dtype=bytes).reshape(-1, 2)
        v = tok[:, 0].astype(np.int64) - 1
        if v.min() < 0 or v.max() >= len(self.P):        # relative (negative) indices: the loader
            return None
        t = VT = None
        vt_text = _VT_LINE.findall(b"\n" + self.text)
        if vt_text and not (tok[:, 1] == b"").any():
            t, VT = tok[:, 1].astype(np.int64) - 1, self._v(vt_text, 2)
            if t.min() < 0 or t.max() >= len(VT):
                t = VT = None
        self._uses = (v, t, np.concatenate(group), [n.decode(errors="replace") for n in names], VT)
        return self._uses

    def _uses_runs(self):
        """uses() where every `usemtl` is followed by a run of `f` lines of v/vt tokens alone
        (ICT-FaceKit's layout): each run's numbers in one parse, the `vt` block likewise.
        The same arrays as the general parse; None where the layout is any other."""
        text = b"\n" + self.text
        marks = list(_USEMTL.finditer(text))
        if not marks or _F_LINE.search(text, 0, marks[0].start()):
            return None
        names: dict[bytes, int] = {}
        runs: dict[int, list] = {}
        for k, m in enumerate(marks):
            end = marks[k + 1].start() if k + 1 < len(marks) else len(text)
            run = text[m.end():end].rstrip(b"\n")    # its lines, each with its \n in front
            q = names.setdefault(m.group(1).strip(), len(names))
            if not run:
                continue
            if run.count(b"\n") != run.count(b"\nf ") or not run.startswith(b"\nf "):
                return None
            # every token v/vt, one space before each: without its digits the text is " /" per token
            body = run.replace(b"\nf ", b" ")
            n = body.count(b"/")
            if (body.translate(None, _DIGITS) != b" /" * n or b" /" in body or b"/ " in body or b"//" in body
                    or body.endswith(b"/")):
                return None
            pairs = np.fromstring(body.replace(b"/", b" "), dtype=np.int64, sep=" ")
            if len(pairs) != 2 * n:
                return None
            runs.setdefault(q, []).append(pairs.reshape(-1, 2))
        if not runs:
            return None
        vt_block = _v_block(self.text, b"vt ")
        if vt_block is None:
            return None
        tok = np.concatenate([p for q in runs for p in runs[q]]) - 1
        group = np.concatenate([np.full(sum(len(p) for p in runs[q]), q, dtype=np.int64) for q in runs])
        v, t = tok[:, 0], tok[:, 1]
        if v.min() < 0 or v.max() >= len(self.P):
            return None
        VT = self._v([ln[3:] for ln in self.text[vt_block[0]:vt_block[1]].split(b"\n")], 2)
        if t.min() < 0 or t.max() >= len(VT):
            t = VT = None
        return (v, t, group, [n.decode(errors="replace") for n in names], VT)

    def corners(self):
        """uses()' (v, vt or None, group) face corners, each distinct one once (ICT: 105k
        corners, 29k distinct): all _index_by_part needs of them, a quarter of the rows for
        its sort. Like uses(), worked out beside the neutral's loading (read_early)."""
        if not hasattr(self, "_corners"):
            v, t, group = self.uses()[:3]
            cols = [v, group] if t is None else [v, t, group]
            span = [int(c.max()) + 1 for c in cols]
            if np.prod(span, dtype=np.float64) < 2.0 ** 62:       # one int64 key per corner
                key = np.ravel_multi_index(cols, span)
                _, first = np.unique(key, return_index=True)
            else:
                _, first = np.unique(np.stack(cols, axis=1), axis=0, return_index=True)
            self._corners = (v[first], None if t is None else t[first], group[first])
        return self._corners

    def _index_by_part(self, mesh) -> np.ndarray | None:
        """The OBJ vertex of each render vertex, from its position, UV and part: the faces of
        each `usemtl` group name the (`v`, `vt`) pairs that part's render vertices are; a
        render vertex is the one pair of its part with its position and UV (None where two
        `v` share all three, or the groups are not the mesh's parts)."""
        uses = self.uses()
        if uses is None:
            return None
        _, _, _, names, VT = uses
        v, t, group = self.corners()
        part_of = {p: i for i, p in enumerate(mesh.parts)}
        if any(n not in part_of for n in names):
            return None
        part = np.array([part_of[n] for n in names], dtype=np.int64)[group]
        keys = [part]
        if mesh.uv is not None:
            if t is None:
                return None
            keys = [VT[t] + 0.0, part]
        obj = np.c_[(self.P[v] + 0.0, *keys)]               # + 0.0: -0 and 0 the same bytes
        ren = np.c_[(mesh.positions + 0.0, *([mesh.uv + 0.0] if mesh.uv is not None else []), mesh.vertex_part())]
        rows = np.ascontiguousarray(np.r_[obj, ren]).view(np.dtype((np.void, 8 * obj.shape[1]))).ravel()
        _, first, inv = np.unique(rows, return_index=True, return_inverse=True)
        inv = inv.ravel()
        of = np.full(len(first), -1, dtype=np.int64)
        of[inv[:len(v)]] = v
        if (of[inv[:len(v)]] != v).any():                   # two `v` with one key
            return None
        index = of[inv[len(v):]]
        return None if (index < 0).any() else index

    @staticmethod
    def index_mesh(neutral_path: Path):
        """The neutral loaded with each `v` line holding its own index (None if it does not load)."""
        import shutil
        import tempfile

        from ..mesh.load import load_mesh

        try:
            text = neutral_path.read_bytes()
        except OSError:
            return None
        lines, k = [], 0
        for ln in text.splitlines():
            if ln.startswith(b"v "):
                lines.append(b"v %d 0 0" % k)
                k += 1
            else:
                lines.append(ln)
        with tempfile.TemporaryDirectory(prefix="facelib-objmap-") as tmp:
            for ln in text.splitlines():
                if ln.startswith(b"mtllib"):
                    mtl = neutral_path.parent / ln.split(None, 1)[1].strip().decode(errors="replace")
                    if mtl.is_file():
                        shutil.copy(mtl, Path(tmp) / mtl.name)
            idx_path = Path(tmp) / neutral_path.name
            idx_path.write_bytes(b"\n".join(lines) + b"\n")
            try:
                return load_mesh(idx_path)
            except FaceLibError:
                return None

    @staticmethod
    def _split(text: bytes):
        """(the `v` lines' fields, a key of every other line but comments and blank ones).
        Regular expressions, not a Python loop over lines: 57 ICT targets hold 4.7 M lines."""
        if b"\r" in text:                  # the line ends bytes.splitlines knows
            text = text.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        text = b"\n" + text
        return _V_LINE.findall(text), hash(_REST_DROP.sub(b"", text))

    @staticmethod
    def _v(text_or_lines, k: int = 3) -> np.ndarray:
        """The first k numbers of each line (`v` lines' fields), as (lines, k)."""
        v = text_or_lines if isinstance(text_or_lines, list) else _ObjTargets._split(text_or_lines)[0]
        if not v:
            return np.zeros((0, k))
        with warnings.catch_warnings(record=True) as bad:    # numpy warns where a token is no number
            warnings.simplefilter("always")
            vals = np.fromstring(b" ".join(v), dtype=np.float64, sep=" ")
        if bad or len(vals) != k * len(v):     # bad tokens, extra columns (vertex colours): line by line
            vals = np.array([ln.split()[0:k] for ln in v], dtype=np.float64).ravel()
        return vals.reshape(-1, k)

    @classmethod
    def _changed(cls, lines: list) -> np.ndarray:
        """_v of whole `v` lines: one parse of their text with the `v`s blanked (no number
        holds a v), line by line where that does not give 3 numbers a line."""
        with warnings.catch_warnings(record=True) as bad:
            warnings.simplefilter("always")
            vals = np.fromstring(b" ".join(lines).replace(b"v ", b"  "), dtype=np.float64, sep=" ")
        if bad or len(vals) != 3 * len(lines):
            return cls._v([ln[2:] for ln in lines])
        return vals.reshape(-1, 3)

    def _same_frame(self, text: bytes) -> bool:
        """The text is the neutral's head, then a run of `v` lines, then the neutral's tail:
        what _v_block finds in it, then compared, without searching the text for its `v`s."""
        if self.block is None:
            return False
        i0, i1 = len(self.head), len(text) - len(self.tail)
        return (i1 > i0 and text.startswith(self.head) and text.endswith(self.tail) and text.startswith(b"v ", i0)
                and text.count(b"\n", i0, i1) == text.count(b"\nv ", i0, i1))

    def positions(self, path: Path) -> np.ndarray | None:
        """The target's `v` positions in OBJ order, or None when the fast path does not apply
        (no mesh needed: this can run before bind)."""
        if not self.ok or path.suffix.lower() != ".obj":
            return None
        try:
            text = path.read_bytes()
        except OSError:
            return None
        text = _lf(text)
        try:
            if self._same_frame(text):
                lines = text[len(self.head):len(text) - len(self.tail)].split(b"\n")
                if len(lines) != len(self.lines):
                    return None
                changed = np.flatnonzero(np.fromiter(map(operator.ne, lines, self.lines), bool, len(lines)))
                P = self.P.copy()
                if len(changed):
                    P[changed] = self._changed([lines[i] for i in changed])
            else:                          # comments or blank lines moved: the regex key decides
                v, key = self._split(text)
                if key != self.key:
                    return None
                P = self._v(v)
        except ValueError:
            return None
        if len(P) != len(self.P) or not np.isfinite(P).all():
            return None
        return P

    def displacement(self, path: Path, positions=None) -> np.ndarray | None:
        """target − neutral per render vertex, or None when the fast path does not apply.
        `positions`: self.positions(path), read already."""
        P = self.positions(path) if positions is None else positions
        if P is None or not self.ok:
            return None
        d = np.take(P, self.index, axis=0)           # one new array per target, subtracted in place
        np.subtract(d, self.neutral, out=d)
        return d


def _glb_morph_targets(path: Path, mesh) -> list:
    """Read morph target POSITION deltas from a .glb (our own minimal reader of the JSON and BIN
    chunks; accessors may be sparse or strided) and map them onto the mesh's render vertices."""
    import struct

    data = path.read_bytes()
    if len(data) < 20 or struct.unpack_from("<I", data, 0)[0] != 0x46546C67:
        raise FaceLibError(f"{path}: morph targets are read from .glb files only", "usage")
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jlen])
    binc = b""
    pos = 20 + jlen
    if pos + 8 <= len(data):
        blen = struct.unpack_from("<I", data, pos)[0]
        binc = data[pos + 8:pos + 8 + blen]
    comp = {5126: ("<f4", 4), 5125: ("<u4", 4), 5123: ("<u2", 2), 5121: ("u1", 1)}
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}

    def read(ai):
        acc = doc["accessors"][ai]
        k = width[acc["type"]]
        dt, sz = comp[acc["componentType"]]
        out = np.zeros((acc["count"], k))
        if "bufferView" in acc:
            bv = doc["bufferViews"][acc["bufferView"]]
            stride = bv.get("byteStride", k * sz)
            start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
            raw = np.frombuffer(binc, dtype=np.uint8, count=stride * (acc["count"] - 1) + k * sz, offset=start)
            rows = np.lib.stride_tricks.as_strided(raw, (acc["count"], k * sz), (stride, 1))
            out = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype=dt).reshape(acc["count"], k).astype(float)
        if "sparse" in acc:
            sp_ = acc["sparse"]
            ib = doc["bufferViews"][sp_["indices"]["bufferView"]]
            idt, _ = comp[sp_["indices"]["componentType"]]
            idx = np.frombuffer(binc, dtype=idt, count=sp_["count"],
                                offset=ib.get("byteOffset", 0) + sp_["indices"].get("byteOffset", 0))
            vb = doc["bufferViews"][sp_["values"]["bufferView"]]
            vals = np.frombuffer(binc, dtype=dt, count=sp_["count"] * k,
                                 offset=vb.get("byteOffset", 0) + sp_["values"].get("byteOffset", 0)).reshape(-1, k)
            out[idx.astype(np.int64)] = vals
        return out

    from scipy.spatial import cKDTree
    sources = []
    tree = cKDTree(mesh.positions)
    for mi, m in enumerate(doc.get("meshes", [])):
        names = (m.get("extras") or {}).get("targetNames") or []
        for prim in m.get("primitives", []):
            targets = prim.get("targets") or []
            if not targets:
                continue
            base = read(prim["attributes"]["POSITION"])
            dist, near = tree.query(base)
            if dist.max() > 1e-5 * max(1.0, float(np.abs(mesh.positions).max())):
                raise FaceLibError(f"{path}: morph target base mesh does not match the neutral's vertices", "target.topology")
            for ti, t in enumerate(targets):
                if "POSITION" not in t:
                    continue
                delta = read(t["POSITION"])
                d = np.zeros((mesh.n_vertices, 3))
                d[near] = delta
                nm = names[ti] if ti < len(names) else f"morph{mi}_{ti}"
                sources.append((nm, d, {"source": "blendshape", "arkit": nm}))
    # one primitive per node, several primitives of one mesh: merge by name
    merged = {}
    for nm, d, meta in sources:
        if nm in merged:
            merged[nm][1][np.abs(d).sum(1) > 0] = d[np.abs(d).sum(1) > 0]
        else:
            merged[nm] = (nm, d, meta)
    return list(merged.values())


def _kv(items, what):
    out = []
    for it in items:
        if "=" not in it:
            raise FaceLibError(f"--{what} {it!r}: expected NAME=FILE", "usage")
        k, v = it.split("=", 1)
        if not Path(v).is_file():
            raise FaceLibError(f"--{what} {it}: no such file {v}", "input.missing")
        out.append((k, Path(v)))
    return out


def load_blendshapes(items, mesh_path: Path, fm, workers=None, early=None) -> list:
    """`--blendshapes` (OBJ/glb files, directories of them but the neutral) as bake sources:
    (name, target − neutral per render vertex, meta). Also what `validate --blendshapes` reads.
    `workers` (workers.Workers): the files the fast path does not read are read in its
    processes, the sources come back in file order; `early`: read_early(...)'s result, the
    OBJ targets' positions read while the neutral loaded."""
    from ..mesh.load import load_target

    files = _shape_files(tuple(items), mesh_path)
    fast, got = early.result() if early is not None else (None, {})
    if fast is None and any(f.suffix.lower() == ".obj" for f in files):
        fast = _ObjTargets(mesh_path)
    if fast is not None:
        fast.bind(fm)

    def read(f):
        if f.suffix.lower() in (".glb", ".gltf"):
            return _glb_morph_targets(f, fm)
        d = fast.displacement(f, got.get(f)) if fast is not None else None
        if d is not None:
            return [(f.stem, d, {"source": "blendshape", "arkit": f.stem})]
        t = load_target(f, fm)
        return [(f.stem, t.positions - fm.positions, {"source": "blendshape", "arkit": f.stem})]

    per_file = [None] * len(files)
    slow = []
    for i, f in enumerate(files):
        if fast is not None and fast.ok and got.get(f) is not None:
            per_file[i] = read(f)      # positions read already: a subtraction
        else:
            slow.append(i)
    if workers is None:
        for i in slow:
            per_file[i] = read(files[i])
    else:
        for k, got_k in workers.map(read, [files[i] for i in slow], "targets"):
            per_file[slow[k]] = got_k
    return [src for got_f in per_file for src in got_f]


def read_early(items, mesh_path: Path):
    """(_ObjTargets of the neutral, {file: its OBJ positions}) for the OBJ targets among
    `items`, read without the neutral's mesh (so beside its loading); (None, {}) if none."""
    if mesh_path.suffix.lower() != ".obj":
        return None, {}
    try:
        files = [f for f in _shape_files(tuple(items), mesh_path) if f.suffix.lower() == ".obj"]
    except FaceLibError:
        return None, {}              # load_blendshapes says so
    if not files:
        return None, {}
    fast = _ObjTargets(mesh_path)
    got = {f: fast.positions(f) for f in files} if fast.ok else {}
    if fast.ok and fast.uses() is not None:
        fast.corners()             # the faces' side of bind(), here rather than after the loading
    return fast, {f: P for f, P in got.items() if P is not None}


@click.command("bake")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option("--blendshapes", "-b", multiple=True, help="OBJ targets (files or a directory) or a glb with morph targets")
@click.option("--out", "-o", required=True, type=click.Path(), help="NAME.facepkg directory to write")
@click.option("--map-size", default=512, show_default=True, type=click.IntRange(4, 8192))
@click.option("--precision", default="half", show_default=True, type=click.Choice(["half", "float"]))
@click.option("--name", default=None, help="package name (default: from --out)")
@click.option("--units", default=None, type=click.Choice(["mm", "cm", "dm", "m", "in", "unit"]),
              help="model units (default: from the mesh if known, else 'unit': then the scale in mm is "
                   "estimated from the inter-ocular distance, 63 mm, and recorded in the manifest; dm: MakeHuman)")
@click.option("--uv-convention", default="auto", show_default=True, type=click.Choice(["auto", "gltf", "obj"]))
@click.option("--skin-material", multiple=True, help="materials the maps deform (default: every part a target moves)")
@click.option("--expressions", "expressions_file", type=click.Path(dir_okay=False), help="extra expressions (expressions.json format)")
@click.option("--visemes", "visemes_file", type=click.Path(dir_okay=False),
              help="viseme library (templates/visemes.json format) to write into expressions.json instead of the default")
@click.option("--muscles", "muscles_file", type=click.Path(dir_okay=False), help="muscle rig JSON (facelib-bake muscles) to bake")
@click.option("--lods", default=1, show_default=True, type=click.IntRange(1, 8), help="levels of detail to write")
@click.option("--vdm", multiple=True, help="NAME=FILE.exr tangent-space vector displacement map")
@click.option("--vdm-axes", default="T,B,N", show_default=True,
              help="what the VDM's R,G,B mean in the tangent frame, e.g. T,-B,N (Y down), or a preset: "
                   "blender, mudbox, flip-y (see facelib_bake/sources.py)")
@click.option("--mask", multiple=True, help="NAME=FILE.png weight painted onto map NAME")
@click.option("--retopo-target", multiple=True, help="NAME=FILE target with other topology but matching UVs")
@click.option("--atlas", is_flag=True, help="always build a deformation atlas (TEXCOORD_1)")
@click.option("--parts", "parts_file", type=click.Path(dir_okay=False),
              help="JSON overriding the placement of the library's parts ({\"parts\": [{\"name\": \"eye_left\", \"matrix\": [16]}]})")
@click.option("--no-parts", is_flag=True, help="do not add the library's eyes, teeth, tongue and mouth cavity")
@click.option("--landmarks", "landmarks_file", type=click.Path(dir_okay=False),
              help="68 iBUG landmarks for placing the parts (default: the muscle rig's, else found from the openings)")
@click.option("--color-map", type=click.Path(dir_okay=False), help="colour texture on TEXCOORD_0 (default: the glb's "
              "embedded baseColorTexture or the .mtl's map_Kd)")
@click.option("--normal-map", type=click.Path(dir_okay=False), help="tangent-space normal map on TEXCOORD_0 (default: "
              "the glb's embedded normalTexture or the .mtl's norm/map_Bump)")
@click.option("--normal-map-y", default="up", show_default=True, type=click.Choice(["up", "down"]),
              help="green of the normal map: up = OpenGL (+Y), down = DirectX (flipped while copying)")
@click.option("--wrinkles", default="auto", show_default=True, type=click.Choice(["auto", "none"]),
              help="auto: synthesise wrinkle normal maps (compressed/stretched) from the deformation maps")
@click.option("--json", "as_json", is_flag=True, help="summary as JSON on stdout")
@click.option("--quiet", "-q", is_flag=True, help="no progress bar")
def cli(mesh, blendshapes, out, map_size, precision, name, units, uv_convention, skin_material, expressions_file,
        visemes_file, muscles_file, lods, vdm, vdm_axes, mask, retopo_target, atlas, color_map, normal_map, normal_map_y,
        wrinkles, parts_file, no_parts, landmarks_file, as_json, quiet):
    """Bake MESH and its blend shapes into a FaceLib package (maps/*.exr, geometry/*.glb, JSON)."""
    mesh_path = Path(mesh)
    with Workers() as ws:
        # OBJ targets' positions are read beside the bake's imports and the neutral's loading,
        # so the worker starts first (the landmarks and openings the parts are placed by are
        # found in the bake's validation worker)
        early = ws.start(lambda: read_early(blendshapes, mesh_path), "targets") if blendshapes else None
        from rich.console import Console

        from ..bake import bake_package
        from ..mesh.load import load_mesh
        from ..package.schema import read_json

        err = Console(stderr=True)
        rig = read_json(muscles_file, "muscle rig", "input.unreadable") if muscles_file else None
        fm = load_mesh(mesh_path, uv_convention=uv_convention)
        with err.status("loading blend shapes", spinner="dots") if not quiet else _null():
            sources = load_blendshapes(blendshapes, mesh_path, fm, ws, early)
    if muscles_file:
        from ..muscles.fields import muscle_sources
        sources.extend(muscle_sources(fm, rig))
    if vdm or retopo_target:
        from .. import sources as extra
        if vdm:
            from ..frames import tangent_frames
            frames = tangent_frames(fm.positions, fm.faces, None, fm.uv, weld=fm.weld)
            for k, p in _kv(vdm, "vdm"):
                sources.append(extra.vdm_source(k, p, fm, frames, axes=vdm_axes))
        for k, p in _kv(retopo_target, "retopo-target"):
            sources.append(extra.retopo_source(k, p, fm))
    if mask:
        from ..sources import mask_weight
        by_name = {s[0]: i for i, s in enumerate(sources)}
        for k, p in _kv(mask, "mask"):
            if k not in by_name:
                raise FaceLibError(f"--mask {k}: no source named {k} (have {', '.join(by_name)})", "usage")
            i = by_name[k]
            wgt = np.asarray(mask_weight(p, fm), dtype=np.float64).reshape(-1, 1)
            n, d, meta = sources[i]
            sources[i] = (n, d * wgt, meta)
    exprs = None
    if expressions_file:
        from ..package.schema import schema_errors
        doc = read_json(expressions_file, "expressions file", "input.unreadable")
        errs = schema_errors(doc, "expressions")
        if errs:
            raise FaceLibError(f"{expressions_file}: not an expressions file: {errs[0]}", "input.schema")
        exprs = doc["expressions"]
    units = units or _units(mesh_path)
    scale = None
    if units == "unit":
        from ..scale import estimate_scale
        scale = estimate_scale(fm, rig)
        if not as_json:
            err.print(f"units: 'unit'; scale {scale['source']}: {scale['mm_per_unit']:.4g} mm per unit (manifest "
                      f"scale; give --units to set it)" if scale else
                      "units: 'unit' and no eye distance found: the runtime takes 1 unit = 1 mm (give --units)",
                      markup=False, highlight=False)
    visemes = None
    if visemes_file:
        from ..speech.visemes import load_library
        visemes = load_library(visemes_file)
    from ..parts.write import read_override
    override = read_override(parts_file) if parts_file else None
    given = None
    if landmarks_file and not no_parts:     # read here: a bad file stops the bake before it starts
        from ..muscles.landmarks import read_landmarks
        given = read_landmarks(landmarks_file, fm)
    try:
        summary = bake_package(fm, sources, out, map_size=map_size, precision=precision, name=name,
                               units=units, scale=scale, skin_parts=list(skin_material) or None,
                               expressions=exprs, muscles=rig, lods=lods, force_atlas=atlas,
                               progress=not quiet and not as_json, visemes=visemes,
                               texture_maps={"color": color_map, "normal": normal_map, "normal_y": normal_map_y},
                               wrinkles=wrinkles,
                               parts="off" if no_parts else "auto", parts_override=override, landmarks={},
                               find_landmarks=None if no_parts else (lambda: _part_landmarks(fm, rig, given)))
    except OSError as e:   # disk full, permissions: the writer has removed its temporary directory
        raise FaceLibError(f"{out}: cannot write the package ({e})", "output.unwritable") from e
    findings = summary.pop("_findings")
    if expressions_file and exprs:
        known = {m for m in summary["map_errors"]}
        for e in exprs:
            bad = [k for k in e["weights"] if k not in known]
            if bad:
                err.print(f"[yellow]warning[/]: expression {e['name']} names unknown maps {bad}")
    if as_json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        for f in findings:
            if f.severity != "info":
                err.print(f.human(), markup=False, highlight=False)
        err.print(f"wrote {summary['package']}: {summary['maps']} maps at {map_size}², deformation UVs "
                  f"{summary['deformation_uv']}; bake error median rel RMS {summary['median_rel_rms']:.4f}, "
                  f"median rel max {summary['median_rel_max']:.4f}, worst rel max {summary['worst_rel_max']:.4f}, "
                  f"{summary['uncovered']} moving vertices uncovered", markup=False, highlight=False)
    return EXIT_FINDINGS if findings.errors else EXIT_OK


def _part_landmarks(fm, rig, given=None):
    """Landmarks and openings the parts are placed by: `given` (read from --landmarks), the
    rig's, or found from the holes."""
    from ..mesh.face_region import find_face_region
    region = find_face_region(fm)
    if given is not None:
        return given, region
    if rig is not None and rig.get("landmarks", {}).get("points"):
        return {int(k): np.asarray(v, float) for k, v in rig["landmarks"]["points"].items()}, region
    try:
        from ..muscles.landmarks import find_landmarks
        return find_landmarks(fm), region
    except FaceLibError:
        return {}, region


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False
