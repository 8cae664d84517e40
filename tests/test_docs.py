"""The README and docs/ (issue 22, item 6): a short README that starts with the two
set-up commands, and links that resolve."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
# [text](target): relative targets only (no scheme, no in-page anchors)
LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def test_the_readme_starts_with_the_two_commands_and_stays_short():
    lines = README.read_text().splitlines()
    block = lines[: lines.index("```", 3)]
    assert lines[0] == "# graspdb" and lines[2] == "```sh"
    assert [ln.split()[:2] for ln in block[3:]] == [["make", "demo"], ["make", "test"]]
    assert len(lines) <= 250


def test_every_relative_link_in_the_readme_and_docs_resolves():
    bad = []
    for page in (README, *DOCS):
        for target in LINK.findall(page.read_text()):
            if re.match(r"^[a-z]+:", target):
                continue
            if not (page.parent / target).exists():
                bad.append(f"{page.relative_to(ROOT)}: {target}")
    assert not bad, bad


def test_every_doc_is_linked_from_the_readme():
    linked = set(LINK.findall(README.read_text()))
    assert {f"docs/{p.name}" for p in DOCS} <= linked


def test_the_internals_table_names_every_module_in_its_package_row():
    """docs/internals.md's "who owns what" matches the tree: each package of graspdb/ and
    planner/ has a row naming exactly its modules (issue 22, item 1)."""
    text = (ROOT / "docs" / "internals.md").read_text()
    rows = {}
    for line in text.splitlines():
        m = re.match(r"^\| [^|]+ \| `((?:graspdb|planner)/[a-z_]*/?)` \(([^)]*)\)", line)
        if m:
            rows[m.group(1)] = set(re.findall(r"`([a-z_0-9]+\.py)`", m.group(2)))
    for top in ("graspdb", "planner"):
        for pkg in sorted(p for p in (ROOT / top).iterdir() if (p / "__init__.py").exists()):
            key = f"{top}/{pkg.name}/"
            mods = {f.name for f in pkg.glob("*.py") if f.name != "__init__.py"}
            assert rows.get(key) == mods, (key, mods ^ rows.get(key, set()))
        top_mods = {f.name for f in (ROOT / top).glob("*.py") if f.name != "__init__.py"}
        if top_mods:
            assert rows.get(f"{top}/") == top_mods, top


def test_each_subpackage_init_names_what_it_offers():
    """Each subpackage of graspdb/ and planner/ says in its ``__init__`` docstring what it
    holds, naming every one of its modules (issue 22, item 1)."""
    unnamed = []
    for top in ("graspdb", "planner"):
        for pkg in sorted(p for p in (ROOT / top).iterdir() if (p / "__init__.py").exists()):
            doc = ast.get_docstring(ast.parse((pkg / "__init__.py").read_text())) or ""
            for f in sorted(pkg.glob("*.py")):
                if f.name != "__init__.py" and not re.search(rf"\b{f.stem}\b", doc):
                    unnamed.append(f"{top}/{pkg.name}: {f.stem}")
    assert not unnamed, f"modules their package's __init__ docstring does not name: {unnamed}"


# -- every measured figure names its date and commit (issue 24, item 6) -----------------------

# The figure-heavy pages, where every time, memory, rate or ratio is a measurement. The
# other pages mix measured figures with settings in the same units (a 2 s budget, 0.01 s
# by default, 1 MiB caps, a 21 x 21 mm hole), which no pattern can tell apart; their
# measured figures carry the same markers, checked by review.
DATED_PAGES = ("performance.md", "cluster-builds.md")
_UNIT = r"(?:s|ms|us|min|minutes|h|MiB|MB|GiB|GB|KiB|kB|%|x|plans/s|parts/s|requests/s)"
FIGURE = re.compile(
    r"(?<![\w.-])\d[\d,]*(?:\.\d+)?(?:-\d[\d,]*(?:\.\d+)?)?\s?" + _UNIT + r"(?![\w/^])"
)
DATE = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
COMMIT = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*\d)[0-9a-f]{7,40}\b")  # a short hash
CODE = re.compile(r"`[^`]*`")  # commands and options: settings, not measurements


def undated_figures(text: str) -> list[tuple[int, list[str]]]:
    """(line, figures) of each paragraph, list item or table row with a figure (a
    number and a unit) but no date and commit marker, in itself or in an earlier
    paragraph or list item of its section (a table row's marker dates that row only).
    A section starts at a heading or at a paragraph that starts in bold (the pages'
    run headers: "**Measured here** (..., 2026-12-16, commit 7e3a15a)")."""
    found: list[tuple[int, list[str]]] = []
    dated, block, start, fence = False, [], 0, False

    def close() -> None:
        nonlocal dated, block
        text = CODE.sub("", " ".join(block))
        if DATE.search(text) and COMMIT.search(text):
            dated = dated or not text.startswith("|")  # a table row dates itself only
        elif block and not dated and FIGURE.search(text):
            found.append((start, FIGURE.findall(text)))
        block = []

    for i, line in enumerate(text.splitlines(), 1):
        if line.startswith("```"):
            close()
            fence = not fence
            continue
        stripped = line.strip()
        if fence:
            continue
        section = line.startswith(("#", "**"))
        if (
            section
            or not stripped
            or stripped.startswith("|")
            or re.match(r"(- |\* |\d+\. )", stripped)
        ):
            close()
            dated = dated and not section
        if line.startswith("#") or not stripped:
            continue
        start = start if block else i
        block.append(stripped)
        if stripped.startswith("|"):
            close()
    close()
    return found


def test_the_figure_check_finds_an_undated_figure_and_accepts_a_dated_one():
    text = "# T\n\n**Run** (bench, 2026-12-22, commit 0f1e50a): 3.2 s.\n\nThen 4.1 s.\n"
    assert undated_figures(text) == []
    assert undated_figures(text.replace("2026-12-22, commit 0f1e50a", "quiet")) == [
        (3, ["3.2 s"]),
        (5, ["4.1 s"]),
    ]
    rows = "| b | 1.54x | 2026-12-16, 7e3a15a |\n| a | 12.5 MiB |\n"
    assert undated_figures(rows) == [(2, ["12.5 MiB"])]
    assert undated_figures("**New** section: 60 s.\n") == [(1, ["60 s"])]
    assert undated_figures("Run `graspdb plan --time-limit 30` (a setting).\n") == []


@pytest.mark.parametrize("page", DATED_PAGES)
def test_every_figure_on_the_measurement_pages_names_its_date_and_commit(page):
    found = undated_figures((ROOT / "docs" / page).read_text())
    assert not found, [f"docs/{page}:{line}: {figs}" for line, figs in found]
