"""The README and docs/ (issue 22, item 6): a short README that starts with the two
set-up commands, and links that resolve."""

from __future__ import annotations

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
