"""The repository explains itself: every design citation points into docs/, at a section that exists.

Code, schemas and shaders cite `docs/DESIGN.md §4.3` or `docs/FACS-MUSCLES.md §4`; a citation of a
bare `DESIGN.md` (a file outside the repository) or of a section the page does not have fails here,
naming the file and line.
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
SCANNED = ["authoring", "runtime", "shaders", "tests", "scripts", ".ci", "README.md", "Makefile", "pyproject.toml"]
SUFFIXES = {".py", ".c", ".h", ".json", ".glsl", ".vert", ".frag", ".md", ".sh", ".mk", ".toml", ""}
CITED_PAGES = ("DESIGN.md", "FACS-MUSCLES.md")
# a page name not preceded by docs/ (or by a path of its own: ../shared/DESIGN.md is still outside)
BARE = re.compile(r"(?<![\w.-])(?<!docs/)(" + "|".join(re.escape(p) for p in CITED_PAGES) + r")")
CITE = re.compile(r"docs/(" + "|".join(re.escape(p) for p in CITED_PAGES) + r")((?:,?\s*§\s*\d+(?:\.\d+)*)*)")
SECTION = re.compile(r"§\s*(\d+(?:\.\d+)*)")


def _files():
    for name in SCANNED:
        p = ROOT / name
        paths = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else []
        for q in paths:
            if "__pycache__" in q.parts or q.suffix not in SUFFIXES or q == Path(__file__).resolve():
                continue
            try:
                yield q, q.read_text(encoding="utf-8")
            except (UnicodeDecodeError, OSError):
                continue


def _sections(page: str) -> set[str]:
    """Section numbers of a docs page: headings '## 4. Title', '### 4.3 Title', '#### 4.3.1 Title'."""
    out = set()
    for line in (DOCS / page).read_text(encoding="utf-8").splitlines():
        m = re.match(r"#{2,4}\s+(\d+(?:\.\d+)*)\.?\s", line)
        if m:
            out.add(m.group(1))
    return out


def test_design_citations_point_into_docs():
    bare = []
    for path, text in _files():
        for i, line in enumerate(text.splitlines(), 1):
            if BARE.search(line):
                bare.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()[:120]}")
    assert not bare, ("cite docs/DESIGN.md (or docs/FACS-MUSCLES.md), the copy in the repository, "
                      "not a file users do not have:\n" + "\n".join(bare))


def test_cited_sections_exist():
    sections = {p: _sections(p) for p in CITED_PAGES}
    assert {"1", "2", "3", "4", "4.3"} <= sections["DESIGN.md"]
    missing = []
    texts = list(_files()) + [(p, p.read_text(encoding="utf-8")) for p in sorted(DOCS.glob("*.md"))]
    for path, text in texts:
        for i, line in enumerate(text.splitlines(), 1):
            for m in CITE.finditer(line):
                for sec in SECTION.findall(m.group(2)):
                    if sec not in sections[m.group(1)]:
                        missing.append(f"{path.relative_to(ROOT)}:{i}: docs/{m.group(1)} §{sec}")
    assert not missing, "cited sections that the page does not have:\n" + "\n".join(missing)


def test_docs_links_resolve():
    """Relative links between the docs pages and from the README name files that exist."""
    bad = []
    for page in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for m in re.finditer(r"\]\(([^)#:\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if not (page.parent / m.group(1)).exists():
                bad.append(f"{page.relative_to(ROOT)}: {m.group(1)}")
    assert not bad, "links to files that do not exist:\n" + "\n".join(bad)
