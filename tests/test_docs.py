"""The README and docs/ (issue 22, item 6): a short README that starts with the two
set-up commands, and links that resolve."""

from __future__ import annotations

import ast
import re
from pathlib import Path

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
