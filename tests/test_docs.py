"""The repository's documents: every ``docs/<page>.md#<section>`` reference in the code,
the scenes and the README resolves to an existing page and heading, every link between
the pages resolves, and nothing refers to documents outside the repository.

Anchors follow GitHub's heading slugs (lower case; punctuation other than ``-`` and
``_`` dropped; spaces to hyphens; ``-1``, ``-2`` ... for repeated headings).
"""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".ini", ".yml", ".yaml", ".json", ".sh", ".html"}
TEXT_NAMES = {"Makefile", "run"}
SKIP_DIRS = {".git", ".venv", "venv", "__pycache__", ".pytest_cache", "node_modules", "gmapd-out", "runs",
             "build", "dist"}

# a reference from code or text: docs/<page>.md, optionally #<anchor>
DOC_REF = re.compile(r"docs/([A-Za-z0-9_.-]+\.md)(?:#([A-Za-z0-9_-]+))?")
# a Markdown link target inside docs/: (page.md#anchor), (page.md) or (#anchor)
MD_LINK = re.compile(r"\]\(([A-Za-z0-9_./-]*\.md)?(?:#([A-Za-z0-9_-]+))?\)")
# documents that live outside the repository (the strings are built so that this file
# does not match itself)
FORBIDDEN = re.compile("|".join([re.escape(".." + "/shared"), "MODEL" + r"\.md", "ARCHITECTURE" + r"\.md",
                                 r"parents?\b[^\n]*/\s*[\"']" + "shared" + r"[\"']"]))


def slug(heading: str) -> str:
    """GitHub's anchor for a Markdown heading text."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)  # keeps letters, digits, _, - and spaces
    return s.replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """Anchors of the ATX headings of a Markdown text, outside fenced code blocks."""
    out: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in markdown.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def repository_files() -> list[Path]:
    """Text files of the repository: git's tracked and untracked-but-not-ignored files
    when this is a git checkout, else a walk that skips build and output folders."""
    try:
        listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                                capture_output=True, text=True, check=True, timeout=60).stdout.split("\n")
        paths = [ROOT / p for p in listed if p]
    except (OSError, subprocess.SubprocessError):
        paths = [p for p in ROOT.rglob("*") if not SKIP_DIRS.intersection(p.relative_to(ROOT).parts)]
    this = Path(__file__).resolve()  # its fixtures hold broken and forbidden references on purpose
    return sorted(p for p in paths if p.is_file() and (p.suffix in TEXT_SUFFIXES or p.name in TEXT_NAMES)
                  and p.resolve() != this)


def read(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError):
        return None


def broken_references(files, docs_dir: Path) -> list[str]:
    """``path:line: reference`` for every docs reference in ``files`` that does not
    resolve to a page of ``docs_dir`` (and a heading of it, when an anchor is given)."""
    cache: dict[str, set[str] | None] = {}

    def page_anchors(name: str) -> set[str] | None:
        if name not in cache:
            page = docs_dir / name
            cache[name] = anchors(page.read_text(encoding="utf-8")) if page.is_file() else None
        return cache[name]

    bad = []
    for path in files:
        text = read(path)
        if text is None:
            continue
        in_docs = path.parent == docs_dir
        for lineno, line in enumerate(text.splitlines(), 1):
            refs = [(m.group(1), m.group(2), m.group(0)) for m in DOC_REF.finditer(line)]
            if in_docs:  # relative links between the pages
                refs += [(m.group(1) or path.name, m.group(2), m.group(0)[1:]) for m in MD_LINK.finditer(line)
                         if "/" not in (m.group(1) or "") and (m.group(1) or m.group(2))]
            for page, anchor, shown in refs:
                found = page_anchors(page)
                if found is None or (anchor is not None and anchor not in found):
                    bad.append(f"{path}:{lineno}: {shown}")
    return bad


def test_slug_follows_github():
    assert slug("Gm-APD detector") == "gm-apd-detector"
    assert slug("Histogram and events modes") == "histogram-and-events-modes"
    assert slug("The paper's target (Sec. 2)") == "the-papers-target-sec-2"
    assert slug("CamShift + Kalman") == "camshift--kalman"
    assert anchors("# A\n## B\n```\n# not a heading\n```\n## B\n") == {"a", "b", "b-1"}


def test_broken_references_are_found(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "page.md").write_text("# Page\n## Real section\nsee [x](#real-section), [y](#gone), [z](other.md)\n")
    code = tmp_path / "mod.py"
    code.write_text('"""See docs/page.md#real-section and docs/page.md#missing,\ndocs/page.md, docs/nope.md."""\n')
    bad = broken_references([code, docs / "page.md"], docs)
    assert sorted(b.split(": ", 1)[1] for b in bad) == ["(#gone)", "(other.md)", "docs/nope.md",
                                                       "docs/page.md#missing"]


def test_docs_pages_exist():
    for name in ("README.md", "physics.md", "architecture.md", "trackers.md", "metrics.md"):
        assert (DOCS / name).is_file(), name


def test_every_docs_reference_resolves():
    files = repository_files()
    assert any(p.name == "detector.py" for p in files)  # the listing found the code
    bad = broken_references(files, DOCS)
    assert not bad, "docs references that do not resolve:\n" + "\n".join(bad)


def test_code_points_into_docs():
    """The modules that implement a documented concept say where it is documented."""
    expected = {
        "sim/detector.py": "docs/physics.md#gm-apd-detector",
        "sim/reconstruct.py": "docs/physics.md#reconstruction",
        "sim/atmosphere.py": "docs/physics.md#atmosphere",
        "sim/radiometry.py": "docs/physics.md#lidar-equation",
        "sim/frame.py": "docs/architecture.md#frames-and-truth",
        "benchmarks/metrics.py": "docs/metrics.md",
    }
    for rel, ref in expected.items():
        assert ref in (ROOT / rel).read_text(encoding="utf-8"), f"{rel} does not refer to {ref}"


@pytest.mark.parametrize("text, hit", [
    ("see .." + "/shared/x", True),
    ("see MODEL" + ".md", True),
    ("ARCHITECTURE" + ".md", True),
    ("IRIS = Path(__file__).resolve().parents[2].parent / " + '"shared"' + " / 'x.stl'", True),
    ("see docs/physics.md#lidar-equation", False),
    ("a shared library", False),
])
def test_forbidden_pattern(text, hit):
    assert bool(FORBIDDEN.search(text)) is hit


def test_nothing_refers_outside_the_repository():
    bad = []
    for path in repository_files():
        text = read(path)
        if text is None:
            continue
        for lineno, line in enumerate(text.splitlines(), 1):
            if FORBIDDEN.search(line):
                bad.append(f"{path.relative_to(ROOT)}:{lineno}: {line.strip()}")
    assert not bad, "references to documents outside the repository:\n" + "\n".join(bad)
