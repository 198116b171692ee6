"""Atomic package writing: everything goes into a temporary directory next to the target
(same filesystem, so the final rename is atomic) and replaces the target only when the
whole package is complete. A failed or interrupted bake removes its temporary directory
and leaves an existing package untouched, byte for byte."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import FaceLibError


class PackageWriter:
    """with PackageWriter(out) as w: write into w.dir ...; renamed into place on clean exit."""

    def __init__(self, target: str | os.PathLike):
        self.target = Path(target)
        self.dir: Path | None = None

    def __enter__(self) -> "PackageWriter":
        parent = self.target.parent
        if self.target.exists() and not self.target.is_dir():
            raise FaceLibError(f"{self.target}: exists and is not a package directory", "output.exists")
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.dir = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".tmp", dir=parent))
        except OSError as e:
            raise FaceLibError(f"{self.target}: cannot write here ({e})", "output.unwritable") from e
        return self

    def path(self, rel: str) -> Path:
        p = self.dir / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write_json(self, rel: str, doc) -> Path:
        p = self.path(rel)
        p.write_text(json.dumps(doc, indent=2) + "\n")
        return p

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            return False
        self.commit()
        return False

    def commit(self) -> None:
        old = None
        try:
            if self.target.exists():
                # move the old package aside first so the new one appears in one rename
                old = self.target.with_name(f".{self.target.name}.{os.getpid()}.old")
                os.rename(self.target, old)
            os.rename(self.dir, self.target)
        except OSError as e:
            if old is not None and not self.target.exists():
                os.rename(old, self.target)
            shutil.rmtree(self.dir, ignore_errors=True)
            raise FaceLibError(f"{self.target}: cannot move the package into place ({e})", "output.unwritable") from e
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
