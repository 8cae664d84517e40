"""The import graph of graspdb/, planner/ and cli/: no new circles, no arrows back up.

The graph is read from the sources (AST, no import executed): every ``import`` and
``from ... import`` of a project module, wherever it stands (module level, inside a
function, under ``if TYPE_CHECKING:``), is an edge from the importing module to the
imported one (``from pkg import name`` to ``pkg.name`` when that is a module, else to
``pkg``). A circle is a strongly connected component of more than one module.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("graspdb", "planner", "cli")

# The circles that exist today: none since #22's mends (the test fails on an entry whose
# circle no longer exists, so this stays empty unless a circle is knowingly allowed).
KNOWN_CIRCLES: set[frozenset[str]] = set()

# planner's front ends and side packages: the planning core never imports them.
FRONT = ("planner.viz", "planner.sim", "planner.service")
# Upward arrows that exist today: none since #22 (the list only shrinks).
KNOWN_UPWARD: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    """Every project module's dotted name -> its file (a package is its __init__.py)."""
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _graph() -> nx.DiGraph:
    mods = _modules()
    graph = nx.DiGraph()
    for name, path in mods.items():
        graph.add_node(name)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [
                    f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                    for a in node.names
                ]
            else:
                continue
            graph.add_edges_from((name, t) for t in targets if t in mods and t != name)
    return graph


def _within(module: str, packages) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_graph_is_read():
    graph = _graph()
    # Arrows that must be found (module level, inside a function), or the test reads nothing.
    assert ("graspdb.store.parts", "graspdb.store.models") in graph.edges
    assert ("graspdb.store.check", "graspdb.store.db") in graph.edges
    assert graph.number_of_nodes() > 100
    assert graph.number_of_edges() > 300


def test_no_new_import_circle():
    circles = {frozenset(c) for c in nx.strongly_connected_components(_graph()) if len(c) > 1}
    new = circles - KNOWN_CIRCLES
    assert not new, "new import circle(s): " + "; ".join(" <-> ".join(sorted(c)) for c in new)


def test_known_circles_still_exist():
    circles = {frozenset(c) for c in nx.strongly_connected_components(_graph()) if len(c) > 1}
    gone = KNOWN_CIRCLES - circles
    assert not gone, "mended (or changed) circle(s), shrink KNOWN_CIRCLES: " + "; ".join(
        " <-> ".join(sorted(c)) for c in gone
    )


def test_no_arrows_up():
    graph = _graph()
    wrong = [
        (a, b)
        for a, b in graph.edges
        if (a.startswith("graspdb") and _within(b, ("planner", "cli")))
        or (a.startswith("planner") and _within(b, ("cli",)))
    ]
    assert not wrong, f"graspdb imports planner/cli or planner imports cli: {wrong}"


def test_planning_core_does_not_import_front_ends():
    graph = _graph()
    upward = {
        (a, b)
        for a, b in graph.edges
        if _within(a, ("planner",)) and not _within(a, FRONT) and _within(b, FRONT)
    }
    assert upward <= KNOWN_UPWARD, f"new upward import(s): {sorted(upward - KNOWN_UPWARD)}"
    assert KNOWN_UPWARD <= upward, f"mended, shrink KNOWN_UPWARD: {sorted(KNOWN_UPWARD - upward)}"


def _imports_in_functions(source: str, name: str = "<source>"):
    """(line, top-level module; "." for a relative one) of each import inside a function."""
    tree = ast.parse(source, name)
    for fn in ast.walk(tree):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    yield node.lineno, node.names[0].name.split(".")[0]
                elif isinstance(node, ast.ImportFrom):
                    yield node.lineno, "." if node.level else (node.module or "").split(".")[0]


def _has_reason(lines: list[str], lineno: int) -> bool:
    """A comment on the import's line, or on the line above the block of imports it
    stands in (so one comment may explain a few imports of one library)."""
    i = lineno - 1
    if "#" in lines[i]:
        return True
    while i > 0 and lines[i - 1].strip().startswith(("import ", "from ")):
        i -= 1
        if "#" in lines[i]:
            return True
    return i > 0 and "#" in lines[i - 1]


def test_every_import_inside_a_function_says_why():
    """graspdb/ and planner/: a function-level import of a project or third-party module
    (standard library ones are free) is kept only for an optional or heavy dependency,
    with the reason in a comment; any other belongs at the top of its module (#22)."""
    bare = []
    for pkg in ("graspdb", "planner"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            source = path.read_text()
            lines = source.splitlines()
            for lineno, top in _imports_in_functions(source, rel):
                if top in sys.stdlib_module_names or top == "__future__":
                    continue
                if not _has_reason(lines, lineno):
                    bare.append(f"{rel}:{lineno}: {lines[lineno - 1].strip()}")
    assert not bare, (
        "imports inside functions without a comment saying why (hoist them to the module's "
        "top, or say which optional/heavy dependency they defer):\n  " + "\n  ".join(bare)
    )


def test_the_reason_check_reads_imports():
    """The check above sees a bare import inside a function, and its comment."""
    src = "def f():\n    import numpy\n\n\ndef g():\n    # heavy\n    import scipy\n"
    lines = src.splitlines()
    assert list(_imports_in_functions(src)) == [(2, "numpy"), (7, "scipy")]
    assert not _has_reason(lines, 2) and _has_reason(lines, 7)
