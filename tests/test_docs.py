"""The repository stands on its own: every citation of the theory points at docs/ and resolves.

* every ``docs/<page>.md#<anchor>`` cited in a ``*.py`` file of the code, the scripts or the tests
  names an existing page and a heading of it (anchors computed as GitHub computes them);
* no ``*.py`` file cites the design notes that are not part of the repository (by name, by the
  relative path that used to reach them, or by their numbered sections);
* every page listed in docs/README.md exists, every page of docs/ is listed there, and the links
  between pages resolve.

Each file is its own test case, so a failure names the file to fix.
"""

from __future__ import annotations

import importlib
import re
import unicodedata
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: Folders whose ``*.py`` files are checked.
CODE_DIRS = ("adaptive", "freeflyer_env", "agents", "examples", "benchmarks", "tests")
#: Pages written by a script, not by hand (checked for links only).
GENERATED_PAGES = ("table1.md",)

#: A page of docs/ with an optional anchor (sub-folders allowed).
CITATION = re.compile(r"docs/((?:[\w-]+/)*[\w-]+\.md)(?:#([\w-]+))?")
# Built from pieces so that this file does not match its own patterns.
_OUTSIDE = (
    "ESTIMATOR" + "_SPEC",
    "ARCHITECTURE" + ".md",
    "ARCHITECTURE" + " §",
    "../" + "shared",
    "/work/" + "shared",
)
#: A section sign followed by a digit is the design notes' numbering; books and papers cited by
#: Roman-numeral sections (a section sign, then II.10) are not matched.
SECTION = re.compile("\u00a7" + r"\s*\d")
#: Markdown links between pages: ``](page.md)`` or ``](page.md#anchor)`` (relative to docs/).
PAGE_LINK = re.compile(r"\]\(((?:[\w-]+/)*[\w-]+\.md)(?:#([\w-]+))?\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: the text as rendered (inline markup removed), lower
    case, every character that is not a letter, digit, space, hyphen or underscore dropped, and
    spaces turned into hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images -> their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.replace("`", "").replace("*", "")
    out = []
    for ch in text.strip().lower():
        if ch in " -_" or unicodedata.category(ch)[0] in "LN":
            out.append("-" if ch == " " else ch)
    return "".join(out)


@cache
def anchors(page: Path) -> frozenset[str]:
    """All heading anchors of a Markdown page (repeated headings get ``-1``, ``-2``, … as on
    GitHub); headings inside fenced code blocks are not headings."""
    seen: dict[str, int] = {}
    out = set()
    fenced = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.lstrip().startswith(("```", "~~~")):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m is None:
            continue
        base = github_anchor(m.group(2))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return frozenset(out)


def _py_files() -> list[Path]:
    files: list[Path] = []
    for folder in CODE_DIRS:
        files.extend(p for p in sorted((ROOT / folder).rglob("*.py")) if "__pycache__" not in p.parts)
    return files


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


PY_FILES = _py_files()


def _broken_citations(text: str) -> list[str]:
    broken = []
    for page_name, anchor in CITATION.findall(text):
        page = DOCS / page_name
        if not page.is_file():
            broken.append(f"docs/{page_name}: no such page")
        elif anchor and anchor not in anchors(page):
            broken.append(f"docs/{page_name}#{anchor}: no such heading")
    return broken


@pytest.mark.parametrize("path", PY_FILES, ids=_rel)
def test_cited_doc_sections_exist(path: Path) -> None:
    broken = _broken_citations(path.read_text(encoding="utf-8"))
    assert broken == [], f"{_rel(path)}: {sorted(set(broken))}"


@pytest.mark.parametrize("path", PY_FILES, ids=_rel)
def test_no_citation_outside_the_repository(path: Path) -> None:
    found = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if any(s in line for s in _OUTSIDE) or SECTION.search(line):
            found.append(f"line {number}: {line.strip()[:100]}")
    assert found == [], f"{_rel(path)} cites the design notes:\n" + "\n".join(found)


def test_the_index_lists_every_page_and_only_existing_pages() -> None:
    index = DOCS / "README.md"
    listed = {name for name, _ in PAGE_LINK.findall(index.read_text(encoding="utf-8"))}
    missing = sorted(name for name in listed if not (DOCS / name).is_file())
    assert missing == [], f"docs/README.md lists missing pages {missing}"
    pages = (_rel(p)[len("docs/") :] for p in _pages() if p != index)
    unlisted = sorted(name for name in pages if name not in listed)
    assert unlisted == [], f"pages not listed in docs/README.md: {unlisted}"


@pytest.mark.parametrize("page", _pages(), ids=_rel)
def test_links_between_pages_resolve(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    broken = []
    for name, anchor in PAGE_LINK.findall(text):
        target = (page.parent / name).resolve()
        if not target.is_file():
            broken.append(f"{name}: no such page")
        elif anchor and anchor not in anchors(target):
            broken.append(f"{name}#{anchor}: no such heading")
    for anchor in re.findall(r"\]\(#([\w-]+)\)", text):  # links within the page
        if anchor not in anchors(page):
            broken.append(f"#{anchor}: no such heading")
    broken += _broken_citations(text)
    assert broken == [], f"{_rel(page)}: {broken}"


@pytest.mark.parametrize("page", [p for p in _pages() if p.name not in GENERATED_PAGES], ids=_rel)
def test_pages_do_not_cite_the_design_notes(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    found = [s for s in _OUTSIDE if s in text] + SECTION.findall(text)
    assert found == [], f"{_rel(page)} cites {found}"


def test_every_page_with_checks_names_a_test() -> None:
    """A page's "## Checks" section names the test functions that back it, and they exist."""
    test_sources = {_rel(p): p.read_text(encoding="utf-8") for p in (ROOT / "tests").rglob("test_*.py")}
    problems = []
    for page in _pages():
        text = page.read_text(encoding="utf-8")
        if "checks" not in anchors(page):
            continue
        section = text.split("\n## Checks", 1)[1].split("\n## ", 1)[0]
        named = re.findall(r"(tests/[\w/]+\.py)::(test_\w+)", section)
        if not named:
            problems.append(f"{_rel(page)}: its Checks name no test (tests/…py::test_…)")
        for file, func in named:
            source = test_sources.get(file)
            if source is None or not re.search(rf"def {func}\b", source):
                problems.append(f"{_rel(page)}: {file}::{func} does not exist")
    assert problems == [], problems


#: A dotted name of the project's code in backticks, e.g. `adaptive.sdp.SVEC_I4`.
CODE_NAME = re.compile(r"`((?:adaptive|freeflyer_env|agents)(?:\.[A-Za-z_][A-Za-z0-9_]*)+)")


def _resolves(dotted: str) -> bool:
    """True if ``dotted`` is a module, or an attribute path below the longest importable module."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("page", _pages(), ids=_rel)
def test_code_names_in_pages_exist(page: Path) -> None:
    """Every `adaptive.…`, `freeflyer_env.…`, `agents.…` name a page mentions exists (the pages
    follow the code through refactors)."""
    names = sorted(set(CODE_NAME.findall(page.read_text(encoding="utf-8"))))
    missing = [name for name in names if not _resolves(name)]
    assert missing == [], f"{_rel(page)} names code that does not exist: {missing}"


@pytest.mark.parametrize(
    ("heading", "anchor"),
    [
        ("Regressor rows", "regressor-rows"),
        ("Newton–Euler about B", "newtoneuler-about-b"),
        ("Newton-Euler about B", "newton-euler-about-b"),
        ("`freeflyer-estimate`", "freeflyer-estimate"),
        ("Regressor Y", "regressor-y"),
        ("Restart and recall", "restart-and-recall"),
        ("Cramér–Rao bound", "cramérrao-bound"),
        ("Cramer-Rao bound", "cramer-rao-bound"),
        ("Differences from the paper", "differences-from-the-paper"),
    ],
)
def test_github_anchor_rule(heading: str, anchor: str) -> None:
    assert github_anchor(heading) == anchor


def _module_map_tokens() -> dict[str, set[str]]:
    """The module names in docs/architecture.md's module map, per package block of its code block."""
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    section = text.split("## Module map", 1)[1].split("\n## ", 1)[0]
    block = section.split("```", 2)[1]
    tokens: dict[str, set[str]] = {}
    package = None
    for line in block.splitlines():
        if line and not line.startswith(" "):
            package = line.split("/", 1)[0]
            tokens[package] = set()
        elif package is not None:
            names = line.strip().split("  ", 1)[0]  # the names column, before the description
            tokens[package].update(re.findall(r"[\w/]+\.py|\w+/", names))
    return tokens


def test_module_map_names_every_module() -> None:
    """Every module of adaptive, freeflyer_env and agents (private `_x.py` helpers of a subpackage
    aside) is named in docs/architecture.md#module-map: the map is the index of who owns what."""
    tokens = _module_map_tokens()
    missing = []
    for package in ("adaptive", "freeflyer_env", "agents"):
        names = tokens.get(package, set())
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT / package).as_posix()
            if path.name == "__init__.py" or (path.name.startswith("_") and path.name != "__main__.py"):
                continue
            parts = rel.split("/")
            named = path.name in names or rel in names
            if len(parts) > 1:
                named = named or f"{parts[0]}/" in names
            if not named:
                missing.append(f"{package}/{rel}")
    assert not missing, f"not in docs/architecture.md#module-map: {missing}"
