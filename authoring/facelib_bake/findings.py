"""Findings: what `validate` and `check` report, and what `report.json` stores.

A finding has a stable code (`uv.overlap`), a severity, a count, where it is (vertex and
face ids, UV positions, part/material, file) and the fix. A `Findings` list decides the
exit code and prints itself for people (stderr) or machines (JSON, schemas/report.schema.json).
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from typing import Any, Iterable

from .errors import EXIT_FINDINGS, EXIT_OK

SEVERITIES = ("error", "warning", "info")
MAX_WHERE = 50  # ids listed per finding; `count` always gives the full number


def _ids(ids: Iterable[int] | None) -> list[int]:
    if ids is None:
        return []
    out = []
    for i in ids:
        out.append(int(i))
        if len(out) >= MAX_WHERE:
            break
    return out


@dataclass
class Finding:
    code: str
    severity: str
    message: str
    fix: str
    count: int = 1
    vertices: list[int] = field(default_factory=list)
    faces: list[int] = field(default_factory=list)
    uv: list[list[float]] = field(default_factory=list)
    part: str | None = None
    file: str | None = None

    def __post_init__(self):
        assert self.severity in SEVERITIES, self.severity
        self.vertices = _ids(self.vertices)
        self.faces = _ids(self.faces)
        self.uv = [[round(float(a), 6), round(float(b), 6)] for a, b in list(self.uv)[:MAX_WHERE]]

    def to_json(self) -> dict[str, Any]:
        where: dict[str, Any] = {}
        if self.vertices:
            where["vertices"] = self.vertices
        if self.faces:
            where["faces"] = self.faces
        if self.uv:
            where["uv"] = self.uv
        if self.part is not None:
            where["part"] = self.part
        if self.file is not None:
            where["file"] = self.file
        return {"code": self.code, "severity": self.severity, "count": int(self.count),
                "message": self.message, "where": where, "fix": self.fix}

    def human(self) -> str:
        loc = []
        if self.file:
            loc.append(self.file)
        if self.part:
            loc.append(f"part {self.part}")
        if self.faces:
            loc.append("faces " + ",".join(map(str, self.faces[:8])) + ("…" if self.count > 8 else ""))
        if self.vertices:
            loc.append("vertices " + ",".join(map(str, self.vertices[:8])) + ("…" if self.count > 8 else ""))
        if self.uv:
            u, v = self.uv[0]
            loc.append(f"uv ({u:.4f}, {v:.4f})")
        where = f" [{'; '.join(loc)}]" if loc else ""
        return f"{self.severity}: {self.code} ×{self.count}: {self.message}{where}\n    fix: {self.fix}"


class Findings(list):
    """A list of Finding with the exit-code rule and both output forms."""

    def add(self, *args, **kw) -> Finding:
        f = Finding(*args, **kw)
        self.append(f)
        return f

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self if f.severity == "error"]

    def codes(self) -> set[str]:
        return {f.code for f in self}

    def exit_code(self) -> int:
        return EXIT_FINDINGS if self.errors else EXIT_OK

    def to_json(self) -> list[dict[str, Any]]:
        return [f.to_json() for f in self]

    def print_human(self, title: str, stream=None) -> None:
        stream = stream or sys.stderr
        n_err = len(self.errors)
        n_warn = sum(f.severity == "warning" for f in self)
        for f in self:
            print(f.human(), file=stream)
        print(f"{title}: {n_err} error(s), {n_warn} warning(s), {len(self)} finding(s)", file=stream)

    def dump_json(self, extra: dict[str, Any] | None = None, stream=None) -> None:
        doc = dict(extra or {})
        doc["findings"] = self.to_json()
        doc["errors"] = len(self.errors)
        json.dump(doc, stream or sys.stdout, indent=2)
        (stream or sys.stdout).write("\n")
