"""Reading a package for checking: the manifest, its JSON files, paths kept inside the
package, and EXR maps *as stored* (header, channel names and per-channel types), which
`package.exr.read_map` deliberately hides (it returns RGBA whatever the file holds)."""
from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from ..errors import FaceLibError

MANIFEST = "package.json"


def open_package(path: str | os.PathLike) -> Path:
    """The package directory; FaceLibError (exit 2) when it is not one at all."""
    p = Path(path)
    if not p.exists():
        raise FaceLibError(f"{p}: no such package directory", "input.missing")
    if not p.is_dir():
        raise FaceLibError(f"{p}: not a package directory (a package is a directory with {MANIFEST})", "input.not_a_package")
    if not (p / MANIFEST).is_file():
        raise FaceLibError(f"{p}: no {MANIFEST}; not a FaceLib package", "input.not_a_package")
    return p


def read_json(path: Path):
    """-> (document, None) or (None, why it cannot be read)."""
    try:
        return json.loads(path.read_text(encoding="utf-8")), None
    except UnicodeDecodeError as e:
        return None, f"not UTF-8 text ({e.reason})"
    except json.JSONDecodeError as e:
        return None, f"not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})"
    except OSError as e:
        return None, f"cannot read ({e.strerror or e})"


def resolve_inside(root: Path, rel) -> tuple[Path | None, str | None, str | None]:
    """Resolve manifest path `rel` against the package `root`.

    -> (path, escape, missing): `escape` says why the path leaves the package (absolute,
    '..', backslash, a symlink pointing out); `missing` says it names no file."""
    if not isinstance(rel, str) or not rel:
        return None, "not a path string", None
    if rel.startswith("/") or (len(rel) > 1 and rel[1] == ":") or "\\" in rel:
        return None, "absolute path (or a backslash)", None
    if ".." in PurePosixPath(rel).parts:
        return None, "'..' leaves the package", None
    p = root / rel
    real_root = root.resolve()
    try:
        real = p.resolve(strict=False)
    except (OSError, RuntimeError) as e:   # symlink loop
        return None, f"cannot be resolved ({e})", None
    if real != real_root and real_root not in real.parents:
        return None, f"a symbolic link leads out of the package (to {real})", None
    if not p.is_file():
        return p, None, "no such file" if not p.exists() else "not a regular file"
    return p, None, None


@dataclass
class ExrRaw:
    size: tuple[int, int]                 # (width, height) of the data window
    display: tuple[int, int]              # (width, height) of the display window
    data_origin: tuple[int, int]
    channels: dict[str, np.ndarray]       # name -> (H, W) array as stored
    types: dict[str, str]                 # name -> 'half' | 'float' | 'uint'
    tiled: bool


_KIND = {np.dtype(np.float16): "half", np.dtype(np.float32): "float", np.dtype(np.uint32): "uint"}


@contextlib.contextmanager
def _captured_fds():
    """Collect what C/C++ code writes to fds 1 and 2: the OpenEXR binding prints a warning
    on stdout (and the C core on stderr) for a damaged file instead of raising, which
    would corrupt `--json` output. Yields a list that receives the text afterwards."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    out: list[str] = []
    py_out, py_err = io.StringIO(), io.StringIO()   # the binding may print through sys.stdout too
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            with contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err):
                yield out
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace") + py_out.getvalue() + py_err.getvalue())


def read_exr_raw(path: Path) -> ExrRaw:
    """The EXR as stored. Raises FaceLibError (code exr.unreadable) for a broken file."""
    import OpenEXR

    err = None
    with _captured_fds() as said:
        try:
            f = OpenEXR.File(str(path), separate_channels=True)
            h = f.header()
            ch = f.channels()
        except Exception as e:  # the binding raises plain RuntimeError / ValueError for bad files
            err = e
    text = " ".join(said).strip()
    if err is not None or text:
        why = str(err) if err is not None else ""
        why = "; ".join(w for w in (why, " ".join(text.split())[:300]) if w)
        raise FaceLibError(f"{path}: not a readable EXR ({why})", "exr.unreadable")
    (dx0, dy0), (dx1, dy1) = [tuple(int(v) for v in a) for a in h["dataWindow"]]
    (wx0, wy0), (wx1, wy1) = [tuple(int(v) for v in a) for a in h["displayWindow"]]
    names = [c.name for c in h.get("channels", [])]
    arrays = {n: np.asarray(ch[n].pixels) for n in names if n in ch}
    types = {n: _KIND.get(a.dtype, str(a.dtype)) for n, a in arrays.items()}
    tiled = "tile" in str(h.get("type", "")).lower()
    return ExrRaw(size=(dx1 - dx0 + 1, dy1 - dy0 + 1), display=(wx1 - wx0 + 1, wy1 - wy0 + 1),
                  data_origin=(dx0, dy0), channels=arrays, types=types, tiled=tiled)
