"""Issue #22, item 1: move graspdb/ and planner/ modules into subpackages that show the pipeline.

A repeatable script, run on a clean tree (the merged main)::

    python tools/restructure.py table            # is every module in the table? (changes nothing)
    python tools/restructure.py run              # move, rewrite, write __init__s, stage the result
    python tools/restructure.py check --base REV # the moves are pure (REV: the tree before the run)
    python tools/restructure.py docs             # later: regenerate the __init__s and the table

``run`` refuses (exit 2, one line a problem) on a dirty tree, on a module of graspdb/ or
planner/ that the table does not place (add one line to MOVES or STAY), on a new directory
there, on a moved module that finds files next to itself (``__file__``,
``importlib.resources``) unless FILE_USERS says how that is handled, and on a target that
exists. Then it ``git mv``s the modules and their data directories, rewrites every reference
to an old module (``from graspdb.hand import X``, ``import graspdb.hand``,
``graspdb.hand.X``, ``"graspdb.hand.func"`` monkeypatch targets, ``graspdb/hand.py`` paths,
``from graspdb import hand``) in the code, tests, benchmarks, assets, migrations, tools,
README.md, docs/, Makefile and pyproject.toml (the package data keys too), writes each new
subpackage's ``__init__.py`` (a docstring: what it offers and its modules' first sentences),
regenerates the "Who owns what" table of docs/internals.md, sorts the imports and formats the
touched Python files (ruff), re-wraps comment and docstring lines the longer paths pushed over
100 columns, and stages everything (it does not commit). CHANGELOG.md is history: untouched.

``check`` parses every Python file of the base tree and its counterpart after the move and
compares their ASTs modulo the move: import statements as sets of (bound name, module)
within each run of imports (so sorting and splitting are allowed), dotted references and
string constants mapped through the table, docstrings modulo white space (re-wrapping).
Any other difference is printed as a diff, and the exit status is 1. It also checks that
every other changed text file is exactly the rewrite of its base version.
"""

from __future__ import annotations

import argparse
import ast
import difflib
import io
import re
import subprocess
import sys
import textwrap
import tokenize
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SELF = {"tools/restructure.py"}  # never rewritten: it holds the old names

# The modules that stay where they are: the vocabulary every stage shares.
STAY = {
    "graspdb/__init__.py",
    "graspdb/errors.py",
    "graspdb/tolerances.py",
    "graspdb/transforms.py",
    "planner/__init__.py",
}
# Subpackages that exist today and stay as they are (new modules inside them are fine).
STAY_DIRS = {"graspdb/store", "planner/service", "planner/sim", "planner/viz"}

# old file -> new file. One line a module; a module whose name is its new package's is renamed.
MOVES = {
    # graspdb/geometry: shapes and contacts, below every stage
    "graspdb/surface_distance.py": "graspdb/geometry/surface_distance.py",
    "graspdb/decompose.py": "graspdb/geometry/decompose.py",
    "graspdb/piece_error.py": "graspdb/geometry/piece_error.py",
    "graspdb/exact_contact.py": "graspdb/geometry/exact_contact.py",
    "graspdb/minkowski.py": "graspdb/geometry/minkowski.py",
    "graspdb/sweep.py": "graspdb/geometry/sweep.py",
    "graspdb/support.py": "graspdb/geometry/support.py",
    # graspdb/parts: what the user hands in
    "graspdb/parts.py": "graspdb/parts/part.py",
    "graspdb/repair.py": "graspdb/parts/repair.py",
    "graspdb/mesh_ops.py": "graspdb/parts/mesh_ops.py",
    "graspdb/mesh_header.py": "graspdb/parts/mesh_header.py",
    "graspdb/inputs.py": "graspdb/parts/inputs.py",
    "graspdb/task.py": "graspdb/parts/task.py",
    # graspdb/grippers: a gripper as data, and hand collision
    "graspdb/gripper.py": "graspdb/grippers/gripper.py",
    "graspdb/gripper_record.py": "graspdb/grippers/gripper_record.py",
    "graspdb/parallel.py": "graspdb/grippers/parallel.py",
    "graspdb/linkage.py": "graspdb/grippers/linkage.py",
    "graspdb/linkage_urdf.py": "graspdb/grippers/linkage_urdf.py",
    "graspdb/linkage_sweep.py": "graspdb/grippers/linkage_sweep.py",
    "graspdb/urdf.py": "graspdb/grippers/urdf.py",
    "graspdb/hand.py": "graspdb/grippers/hand.py",
    # graspdb/offers: what one part offers
    "graspdb/grasps.py": "graspdb/offers/grasps.py",
    "graspdb/mesh_rays.py": "graspdb/offers/mesh_rays.py",
    "graspdb/placements.py": "graspdb/offers/placements.py",
    "graspdb/gravity.py": "graspdb/offers/gravity.py",
    # graspdb/pairs: what a pair offers
    "graspdb/assembly.py": "graspdb/pairs/assembly.py",
    "graspdb/pairparams.py": "graspdb/pairs/pairparams.py",
    "graspdb/insertion_grasps.py": "graspdb/pairs/insertion_grasps.py",
    # graspdb/sequences: assemblies of N parts
    "graspdb/assembled.py": "graspdb/sequences/assembled.py",
    "graspdb/removal.py": "graspdb/sequences/removal.py",
    "graspdb/standing.py": "graspdb/sequences/standing.py",
    "graspdb/disassembly.py": "graspdb/sequences/disassembly.py",
    "graspdb/disassembly_search.py": "graspdb/sequences/disassembly_search.py",
    # graspdb/build: the offline builder
    "graspdb/build.py": "graspdb/build/builder.py",
    "graspdb/buildplan.py": "graspdb/build/buildplan.py",
    "graspdb/buildrun.py": "graspdb/build/buildrun.py",
    "graspdb/buildreport.py": "graspdb/build/buildreport.py",
    "graspdb/fanout.py": "graspdb/build/fanout.py",
    "graspdb/partrows.py": "graspdb/build/partrows.py",
    "graspdb/pairside.py": "graspdb/build/pairside.py",
    "graspdb/taskbuild.py": "graspdb/build/taskbuild.py",
    "graspdb/sequence_build.py": "graspdb/build/sequence_build.py",
    "graspdb/catalogue.py": "graspdb/build/catalogue.py",
    # graspdb/store: what is stored (the store's own modules stay)
    "graspdb/report.py": "graspdb/store/report.py",
    # planner/robot: the robot as data
    "planner/robot.py": "planner/robot/arm.py",
    "planner/robots.py": "planner/robot/robots.py",
    "planner/kinematics.py": "planner/robot/kinematics.py",
    "planner/build.py": "planner/robot/build.py",
    # planner/world: one query's world and the arm's solvers in it
    "planner/world.py": "planner/world/collision.py",
    "planner/geometry.py": "planner/world/geometry.py",
    "planner/ik.py": "planner/world/ik.py",
    "planner/motion.py": "planner/world/motion.py",
    # planner/timing: time
    "planner/timing.py": "planner/timing/trajectory.py",
    "planner/profile.py": "planner/timing/profile.py",
    "planner/timeplan.py": "planner/timing/timeplan.py",
    # planner/query: one planning query set up
    "planner/problem.py": "planner/query/problem.py",
    "planner/sequence_problem.py": "planner/query/sequence_problem.py",
    "planner/context.py": "planner/query/context.py",
    # planner/regrasp: one part's motion level
    "planner/regrasp.py": "planner/regrasp/graph.py",
    "planner/part_planner.py": "planner/regrasp/part_planner.py",
    "planner/part_circles.py": "planner/regrasp/part_circles.py",
    "planner/part_motions.py": "planner/regrasp/part_motions.py",
    # planner/plans: the plan document
    "planner/plan.py": "planner/plans/plan.py",
    "planner/export.py": "planner/plans/export.py",
    # planner/assembly: the assembly level
    "planner/search.py": "planner/assembly/search.py",
    "planner/goal_yaws.py": "planner/assembly/goal_yaws.py",
    "planner/sequence.py": "planner/assembly/sequence.py",
    "planner/sequence_plan.py": "planner/assembly/sequence_plan.py",
    "planner/in_place.py": "planner/assembly/in_place.py",
    "planner/outcome.py": "planner/assembly/outcome.py",
    "planner/widening.py": "planner/assembly/widening.py",
    "planner/verify.py": "planner/assembly/verify.py",
    # Modules of the branches merged in the same session (build speed, screw threads). A
    # line whose module is not in the tree is skipped, so the table may run ahead of it.
    "graspdb/exact_sweep.py": "graspdb/geometry/exact_sweep.py",
    "graspdb/screw_sweep.py": "graspdb/geometry/screw_sweep.py",
    "graspdb/screw.py": "graspdb/parts/screw.py",
    "graspdb/localpool.py": "graspdb/build/localpool.py",
    "graspdb/screw_removal.py": "graspdb/sequences/screw_removal.py",
    "planner/screw_moves.py": "planner/world/screw_moves.py",
}

# Data directories: each moves with the module that finds it next to itself.
DATA_MOVES = {
    "graspdb/gripper_data": "graspdb/grippers/gripper_data",
    "planner/robot_data": "planner/robot/robot_data",
}
# Moved modules that find files next to themselves, and why the move keeps that working.
FILE_USERS = {
    "graspdb/gripper.py": "Path(__file__).with_name('gripper_data'): gripper_data/ moves with it",
    "planner/robots.py": "Path(__file__).with_name('robot_data'): robot_data/ moves with it",
}


@dataclass(frozen=True)
class Room:
    """A package's line in docs/internals.md's "Who owns what" and its __init__ docstring."""

    room: str
    offers: str  # what the package offers, one or two sentences (the docstring's first line)


# Every package of graspdb/ and planner/, in pipeline order (the internals table's order).
PACKAGES = {
    "graspdb": Room(
        "shared vocabulary",
        "What every stage shares (graspdb's top level): the exception hierarchy (errors), "
        "every tolerance and default (tolerances) and rigid transforms (transforms).",
    ),
    "graspdb/parts": Room(
        "parts and tasks",
        "What the user hands in: mesh files read within size caps, checked, repaired and "
        "identified as parts, and graspdb-task/1 and /2 tasks read and validated.",
    ),
    "graspdb/geometry": Room(
        "collision geometry",
        "Shapes and contacts, below every stage: distances between surfaces, a part's convex "
        "pieces and their error (piece_error: the fidelity measure), exact mesh contact "
        "(signed distance, proven overlap depth) where pieces overlap, the exact insertion "
        "sweep and its Minkowski differences from the pieces' Gauss maps, support polygons "
        "on the table.",
    ),
    "graspdb/grippers": Room(
        "grippers",
        "A gripper as data: the record (sliding or linkage fingers) read from its URDF by its "
        "data file in gripper_data/, and hand collision (the gripper against convex "
        "obstacles and the table, a linkage's swept fingers).",
    ),
    "graspdb/offers": Room(
        "what a part offers",
        "What one part offers: force-closure grasps (from surface samples and where lines "
        "through the mesh leave it), stable placements and the grasps usable in each, and "
        "gravity (does a released part stay where it is put).",
    ),
    "graspdb/pairs": Room(
        "what a pair offers",
        "What a pair offers: assembly candidates and why the rejected ones are, a pair "
        "build's inputs, parameters and key, and the grasps valid along an insertion.",
    ),
    "graspdb/sequences": Room(
        "assemblies of N parts",
        "Assemblies of N parts (graspdb-task/2): canonical order and checks of the assembled "
        "poses, removals, standing under gravity, the disassembly graph and its search.",
    ),
    "graspdb/build": Room(
        "building",
        "The offline builder: what to build and skip (buildplan), one part's rows and keys "
        "(partrows), a pair's inputs (pairside), what tasks and pairs files ask for "
        "(taskbuild, sequence_build, catalogue), where items are computed (fanout: serial "
        "or Dask), writing them as they arrive (buildrun), the report (buildreport) and "
        "the entry points (builder).",
    ),
    "graspdb/store": Room(
        "storing",
        "The graspdb store: the schema (SQLAlchemy models, built by migrations/), the "
        "database handle and transactions, arrays as bytes, typed records and the read/write "
        "API, graspdb db check (check, read-only) and summaries of what is stored (report).",
    ),
    "planner": Room(
        "the online planner",
        "The online planner (no modules at its top level).",
    ),
    "planner/robot": Room(
        "the robot",
        "The robot as data: the arm's spec and kinematics (arm), the built-in robots' data "
        "files in robot_data/ (robots), vectorised FK and Jacobians (kinematics), and "
        "building what a task needs for its robot's gripper (build).",
    ),
    "planner/world": Room(
        "the world",
        "One query's world and the arm's solvers in it: collision checks of robot, table, "
        "boxes and parts (collision, with coal shapes from geometry), inverse kinematics "
        "(ik), RRTConnect and straight moves (motion).",
    ),
    "planner/timing": Room(
        "time",
        "Time: jerk-limited trajectories of a joint path (trajectory, from the ruckig "
        "profiles and splines of profile) and timing a found plan's moves (timeplan).",
    ),
    "planner/query": Room(
        "one query",
        "One planning query set up: a task resolved against the database (problem for "
        "graspdb-task/1, sequence_problem for /2) and what the query shares (context: "
        "options, clock, statistics, the solvers bound to its robot and world).",
    ),
    "planner/regrasp": Room(
        "one part's motions",
        "One part's motion level: the dynamic regrasp graph and its shortest paths (graph), "
        "its circles built and evaluated lazily (part_circles), the motions along a path "
        "(part_motions), put together in PartPlanner (part_planner).",
    ),
    "planner/assembly": Room(
        "the assembly level",
        "The assembly level: two parts (search, goal_yaws: base choices x candidates x goal "
        "yaws) and N parts (sequence, sequence_plan), what is already in place (in_place), "
        "the widening levels, their time shares and whether an infeasible answer is complete "
        "(widening), typed attempts and their proofs "
        "(outcome) and the found-plan verifier hook (verify).",
    ),
    "planner/plans": Room(
        "the plan",
        "The plan document: graspdb-plan/1 written step by step and summarised (plan), and a "
        "timed plan exported for robot drivers (export).",
    ),
    "planner/viz": Room(
        "seeing a plan",
        "Seeing a plan: reading it (planfile), the browser viewer, keyframe pictures, the "
        "regrasp-graph figure and a part's grasps and placements.",
    ),
    "planner/sim": Room(
        "physics replay",
        "Physics replay: a plan as a MuJoCo model, its servoed replay, what it measures and "
        "the report; the simulation as a found-plan verifier (graspdb plan --simulate). Its "
        "front ends: cli/simulate.py, planner/viz/simulated.py, bench/bench_simulate.py.",
    ),
    "planner/service": Room(
        "service",
        "graspdb serve: HTTP routes (app), reading a request (intake), workers, fair queue, "
        "tokens, metrics.",
    ),
}
# Packages that exist today keep their own __init__.py; the others get a generated one.
KEEP_INIT = {"graspdb", "graspdb/store", "planner", "planner/viz", "planner/sim", "planner/service"}

SCOPE_DIRS = (
    "graspdb",
    "planner",
    "cli",
    "tests",
    "bench",
    "assets",
    "migrations",
    "tools",
    "docs",
)
SCOPE_FILES = ("Makefile", "pyproject.toml", "README.md")
INTERNALS = "docs/internals.md"
MAX_LINE = 100


class Refused(Exception):
    """A reason not to run; printed as one line."""


def dotted(path: str) -> str:
    """'graspdb/hand.py' -> 'graspdb.hand'; a package's __init__.py -> the package."""
    name = path.removesuffix(".py").replace("/", ".")
    return name.removesuffix(".__init__")


def git(*args: str, check: bool = True) -> str:
    out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
    if check and out.returncode != 0:
        raise Refused(f"git {' '.join(args)}: {out.stderr.strip()}")
    return out.stdout


# --- the mapping ------------------------------------------------------------------------------


class Mapping:
    """Old module names and paths -> new ones, and the text rewrite they imply."""

    def __init__(self) -> None:
        self.modules = {dotted(o): dotted(n) for o, n in MOVES.items()}
        self.paths = dict(MOVES) | DATA_MOVES
        names = "|".join(re.escape(m) for m in sorted(self.modules, key=len, reverse=True))
        self._dotted = re.compile(rf"(?<![\w.])({names})(?!\w)")
        paths = "|".join(re.escape(p) for p in sorted(self.paths, key=len, reverse=True))
        self._path = re.compile(rf"(?<![\w.-])({paths})(?![\w])")

    def text(self, s: str) -> str:
        """Every dotted module name and path of the table in ``s``, rewritten (one pass)."""
        s = self._path.sub(lambda m: self.paths[m.group(1)], s)
        return self._dotted.sub(lambda m: self.modules[m.group(1)], s)

    def touched(self, line: str) -> bool:
        """Whether ``line`` names a new module or path (so the rewrite may have lengthened it)."""
        return any(n in line for n in self.modules.values()) or any(
            p in line for p in self.paths.values()
        )

    def name(self, s: str) -> str:
        return self._dotted.sub(lambda m: self.modules[m.group(1)], s)


# --- refusing ---------------------------------------------------------------------------------


def tracked() -> list[str]:
    return git("ls-files").splitlines()


def problems(files: list[str]) -> list[str]:
    """Why the table does not fit this tree (empty: it fits)."""
    out = []
    present = set(files)
    for pkg in ("graspdb", "planner"):
        for f in files:
            parts = f.split("/")
            if parts[0] != pkg or f.endswith("/"):
                continue
            if len(parts) == 2 and f.endswith(".py"):
                if f not in MOVES and f not in STAY:
                    out.append(f"{f}: not in the table (add a line to MOVES or to STAY)")
            elif len(parts) >= 3:
                top = "/".join(parts[:2])
                if top not in STAY_DIRS and top not in DATA_MOVES:
                    out.append(f"{f}: in {top}/, a directory the table does not know")
            elif len(parts) == 2 and f.split("/")[1] not in ("py.typed",):
                out.append(f"{f}: a file the table does not know")
    for old, new in MOVES.items():
        if old not in present:
            continue  # skipped (see absent())
        if new in present:
            out.append(f"{new}: the target of {old} exists")
        pkg = str(Path(new).parent)
        if pkg not in PACKAGES:
            out.append(f"{new}: its package {pkg} has no line in PACKAGES")
    for old, new in DATA_MOVES.items():
        if not any(f.startswith(old + "/") for f in files):
            out.append(f"{old}/: in DATA_MOVES but not in the tree")
        if any(f.startswith(new + "/") for f in files):
            out.append(f"{new}/: the target of {old}/ exists")
    finds = re.compile(r"__file__|importlib\.resources|importlib_resources|pkgutil\.get_data")
    for old in MOVES:
        if old in present and finds.search((ROOT / old).read_text()) and old not in FILE_USERS:
            out.append(
                f"{old}: finds files next to itself (__file__/resources); move the data "
                "with it (DATA_MOVES) and say so in FILE_USERS"
            )
    news = [n for n in MOVES.values()]
    dup = {n for n in news if news.count(n) > 1}
    out += [f"{n}: the target of two modules" for n in sorted(dup)]
    return out


def absent(files: list[str]) -> list[str]:
    """The table's modules that this tree does not have (skipped: nothing to move)."""
    return [old for old in MOVES if old not in set(files)]


def dirty() -> list[str]:
    return [line for line in git("status", "--porcelain").splitlines() if line.strip()]


# --- rewriting --------------------------------------------------------------------------------


def in_scope(path: str) -> bool:
    if path in SELF or path == "CHANGELOG.md":
        return False
    return path in SCOPE_FILES or path.split("/")[0] in SCOPE_DIRS


def read_text(path: Path) -> str | None:
    """The file's text, or None for a binary file."""
    data = path.read_bytes()
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def parent_imports(src: str, mapping: Mapping, where: str) -> str:
    """``from graspdb import hand`` -> ``from graspdb.grippers import hand`` (split per module).

    The regex rewrite does not see these: the module's name is not spelt out. The old
    name stays bound (``as``) where the module was renamed.
    """
    tree = ast.parse(src, where)
    lines = src.splitlines(keepends=True)
    edits = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.ImportFrom) and node.level == 0):
            continue
        if node.module not in ("graspdb", "planner"):
            continue
        moved = [a for a in node.names if f"{node.module}.{a.name}" in mapping.modules]
        if not moved:
            continue
        kept = [a for a in node.names if a not in moved]
        indent = lines[node.lineno - 1][: node.col_offset]
        tail = lines[node.end_lineno - 1][node.end_col_offset :]
        if lines[node.lineno - 1][: node.col_offset].strip():
            raise Refused(f"{where}:{node.lineno}: an import after code on its line")
        new = []
        if kept:
            names = ", ".join(a.name + (f" as {a.asname}" if a.asname else "") for a in kept)
            new.append(f"{indent}from {node.module} import {names}")
        for a in moved:
            pkg, base = mapping.modules[f"{node.module}.{a.name}"].rsplit(".", 1)
            bound = a.asname or a.name
            new.append(
                f"{indent}from {pkg} import {base}" + (f" as {bound}" if bound != base else "")
            )
        text = "\n".join(new) + tail if tail.strip() else "\n".join(new) + "\n"
        edits.append((node.lineno, node.end_lineno, text))
    for start, end, text in sorted(edits, reverse=True):
        lines[start - 1 : end] = [text]
    return "".join(lines)


def rewrite(path: str, src: str, mapping: Mapping) -> str:
    """The file's text after the move."""
    out = mapping.text(src)
    if path.endswith(".py"):
        out = parent_imports(out, mapping, path)
    if path == "pyproject.toml":
        out = package_data(out)
    return out


def package_data(src: str) -> str:
    """pyproject's [tool.setuptools.package-data]: a moved data directory's package key."""
    for old, new in DATA_MOVES.items():
        opkg, name = old.rsplit("/", 1)
        npkg, nname = new.rsplit("/", 1)
        assert name == nname, "a data directory keeps its name"
        key = re.compile(rf'^"?{re.escape(opkg.replace("/", "."))}"?\s*=\s*\[([^\]]*)\]', re.M)
        m = next((m for m in key.finditer(src) if f'"{name}/' in m.group(1)), None)
        if m is None:
            raise Refused(f"pyproject.toml: no package-data line for {old}/")
        globs = [g.strip() for g in m.group(1).split(",") if g.strip()]
        ours = [g for g in globs if g.startswith(f'"{name}/')]
        rest = [g for g in globs if g not in ours]
        line = f'"{npkg.replace("/", ".")}" = [{", ".join(ours)}]'
        if rest:
            line = f"{src[m.start() : m.start(1)]}{', '.join(rest)}]\n{line}"
        src = src[: m.start()] + line + src[m.end() :]
    data = tomllib.loads(src)["tool"]["setuptools"]["package-data"]
    for new in DATA_MOVES.values():
        npkg, name = new.rsplit("/", 1)
        if not any(g.startswith(name + "/") for g in data.get(npkg.replace("/", "."), [])):
            raise Refused(f"pyproject.toml: package data of {new}/ not written")
    return src


def first_sentence(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    para = " ".join(doc.split("\n\n")[0].split())
    # A sentence ends at a full stop before a capital (not "Fig. 4", "e.g. x") or at the end.
    m = re.search(r"(?<!\bFig)(?<!\be\.g)(?<!\bi\.e)(?<!\betc)\.(?=\s+[A-Z`(]|$)", para)
    return para[: m.start() + 1] if m else para


def init_text(pkg: str) -> str:
    """A generated subpackage __init__.py: what it offers and its modules."""
    room = PACKAGES[pkg]
    body = textwrap.fill(room.offers, MAX_LINE - 4, break_on_hyphens=False)
    items = []
    for mod in sorted((ROOT / pkg).glob("*.py")):
        if mod.name == "__init__.py":
            continue
        items.append(
            textwrap.fill(
                f"- ``{mod.stem}``: {first_sentence(mod)}",
                MAX_LINE - 4,
                subsequent_indent="  ",
                break_on_hyphens=False,
            )
        )
    return f'"""{body}\n\nModules:\n\n' + "\n".join(items) + '\n"""\n'


def owns_table() -> str:
    """docs/internals.md's "Who owns what" rows for graspdb/ and planner/, from the tree."""
    rows = []
    for pkg, room in PACKAGES.items():
        mods = sorted(p.name for p in (ROOT / pkg).glob("*.py") if p.name != "__init__.py")
        data = [d for d in DATA_MOVES.values() if str(Path(d).parent) == pkg]
        listed = [f"`{m}`" for m in mods] + [f"`{Path(d).name}/`" for d in data]
        if not listed:
            continue
        offers = room.offers.replace("|", "\\|")
        rows.append(f"| {room.room} | `{pkg}/` ({', '.join(listed)}) | {offers} |")
    return "\n".join(rows)


def internals(src: str) -> str:
    """The "Who owns what" table: graspdb/ and planner/ rows regenerated, the others kept."""
    head = "## Who owns what\n"
    start = src.find(head)
    if start < 0:
        raise Refused(f"{INTERNALS}: no '## Who owns what' section")
    lines = src[start + len(head) :].splitlines(keepends=True)
    table = []
    for line in lines:
        if not line.startswith("|"):
            break
        table.append(line)
    end = start + len(head) + sum(map(len, table))
    header, rule, rows = table[0], table[1], table[2:]
    kept = [r for r in rows if not re.match(r"\|[^|]*\|\s*`(graspdb|planner)/", r)]
    new = header + rule + owns_table() + "\n" + "".join(kept)
    return src[: start + len(head)] + new + src[end:]


def docstring_lines(src: str) -> set[int]:
    """Line numbers inside docstrings."""
    out = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    out.update(range(body[0].lineno, body[0].end_lineno + 1))
    return out


def rewrap(src: str, mapping: Mapping) -> tuple[str, list[int]]:
    """Comment and docstring lines the rewrite pushed over MAX_LINE, split at a space.

    Only lines naming a new module or path, and never a pragma comment (noqa, type:, fmt:).
    Returns the text and the too-long lines left (for a person to wrap)."""
    docs = docstring_lines(src)
    comments = {}
    tokens: dict[int, list[tuple[tokenize.TokenInfo, int]]] = {}  # line -> (token, depth)
    depth = 0
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.start[1]
        if tok.type == tokenize.OP and tok.string in ")]}":
            depth -= 1
        tokens.setdefault(tok.start[0], []).append((tok, depth))
        if tok.type == tokenize.OP and tok.string in "([{":
            depth += 1
    lines = src.splitlines(keepends=True)
    out, left = [], []
    for no, line in enumerate(lines, 1):
        body = line.rstrip("\n")
        if len(body) <= MAX_LINE or not mapping.touched(body):
            out.append(line)
            continue
        indent = body[: len(body) - len(body.lstrip())]
        if no in comments and re.search(r"#\s*(noqa|type:|fmt:|pragma)", body):
            pass
        elif no in comments:
            col = comments[no]
            cut = body.rfind(" ", col + 2, MAX_LINE + 1)
            if cut > col + 2:
                prefix = indent + "# "
                out.append(body[:cut].rstrip() + "\n")
                out.append(prefix + body[cut + 1 :] + "\n")
                continue
        elif no in docs:
            lead = len(indent) + (3 if body.lstrip()[:3] in ('"""', "'''") else 0)
            cut = body.rfind(" ", lead + 1, MAX_LINE + 1)
            if cut > lead:
                out.append(body[:cut].rstrip() + "\n")
                out.append(indent + body[cut + 1 :] + "\n")
                continue
        else:
            split = _split_code(body, tokens.get(no, []))
            if split:
                out.append(split)
                continue
        out.append(line)
        left.append(no)
    return "".join(out), left


def _split_code(body: str, toks: list[tuple[tokenize.TokenInfo, int]]) -> str | None:
    """A code line inside brackets split after a comma, or inside a string at a space."""
    if not toks:
        return None
    first_depth = toks[0][1]
    indent = body[: len(body) - len(body.lstrip())]
    cont = indent if first_depth > 0 else indent + "    "
    commas = [
        t
        for t, d in toks
        if t.type == tokenize.OP
        and t.string == ","
        and d > 0
        and t.end[1] <= MAX_LINE
        and t.end[1] > len(indent) + 10
        and t.start[0] == t.end[0]
    ]
    if commas and body[commas[-1].end[1] :].strip():
        c = commas[-1].end[1]
        return body[:c] + "\n" + cont + body[c:].lstrip() + "\n"
    for t, d in toks:
        if t.type != tokenize.STRING or d == 0 or t.start[0] != t.end[0]:
            continue
        a, b = t.start[1], t.end[1]
        if not (a < MAX_LINE < b):
            continue
        prefix = re.match(r"[A-Za-z]*", t.string).group(0)
        q = t.string[len(prefix)]
        if prefix.lower() not in ("", "f", "r", "fr", "rf") or t.string[len(prefix) :][:3] == q * 3:
            return None
        cut = body.rfind(" ", a + len(prefix) + 2, MAX_LINE - 1)
        inner = body[a + len(prefix) + 1 : cut + 1]
        if cut < 0 or inner.count("{") != inner.count("}") or inner.endswith("\\"):
            return None
        return body[: cut + 1] + q + "\n" + cont + prefix + q + body[cut + 1 :] + "\n"
    return None


def unignore() -> list[str]:
    """.gitignore's ``build/`` (setuptools' output) is anchored to the root, where it is made:
    unanchored it would ignore graspdb/build/. Refuses if a target is still ignored."""
    changed = []
    gi = ROOT / ".gitignore"
    if gi.exists():
        text = gi.read_text()
        new = re.sub(r"(?m)^build/$", "/build/", text)
        if new != text:
            gi.write_text(new)
            changed.append(".gitignore")
    targets = sorted({str(Path(n).parent) + "/__init__.py" for n in MOVES.values()})
    ignored = subprocess.run(
        ["git", "check-ignore", *targets], cwd=ROOT, capture_output=True, text=True
    ).stdout.split()
    if ignored:
        raise Refused(f".gitignore ignores {', '.join(ignored)}")
    return changed


def ruff(args: list[str], files: list[str]) -> None:
    if files:
        subprocess.run([sys.executable, "-m", "ruff", *args, *files], cwd=ROOT, check=False)


def run() -> int:
    files = tracked()
    reasons = [f"dirty tree: {d}" for d in dirty()[:5]] + problems(files)
    if reasons:
        for r in reasons:
            print(f"restructure: refused: {r}", file=sys.stderr)
        return 2
    mapping = Mapping()
    changed = unignore()
    skipped = absent(files)
    for old, new in list(MOVES.items()) + list(DATA_MOVES.items()):
        if old in skipped:
            continue
        (ROOT / new).parent.mkdir(parents=True, exist_ok=True)
        git("mv", old, new)
    files = tracked()
    for f in files:
        if not in_scope(f):
            continue
        src = read_text(ROOT / f)
        if src is None:
            continue
        new = rewrite(f, src, mapping)
        if new != src:
            (ROOT / f).write_text(new)
            changed.append(f)
    inits = []
    for pkg in PACKAGES:
        if pkg not in KEEP_INIT:
            init = f"{pkg}/__init__.py"
            (ROOT / init).write_text(init_text(pkg))
            inits.append(init)
    py = sorted({f for f in changed if f.endswith(".py")} | set(inits))
    ruff(["check", "--select", "I", "--fix", "--quiet"], py)
    ruff(["format", "--quiet"], py)
    too_long = []
    for f in py:
        src = (ROOT / f).read_text()
        new, left = rewrap(src, mapping)
        if new != src:
            (ROOT / f).write_text(new)
        too_long += [f"{f}:{n}" for n in left]
    if (ROOT / INTERNALS).exists():
        text = (ROOT / INTERNALS).read_text()
        new = internals(text)
        if new != text:
            (ROOT / INTERNALS).write_text(new)
            changed.append(INTERNALS)
    git("add", "-A", "--", *sorted(set(changed) | set(inits)))
    moved = len(MOVES) - len(skipped)
    print(f"restructure: moved {moved} modules and {len(DATA_MOVES)} data directories")
    for old in skipped:
        print(f"restructure: not in this tree, skipped: {old}")
    print(f"restructure: rewrote {len(changed)} files, wrote {len(inits)} __init__.py files")
    for t in too_long:
        print(f"restructure: still over {MAX_LINE} columns (wrap by hand): {t}")
    print("restructure: staged, not committed; then: python tools/restructure.py check --base HEAD")
    return 0


# --- checking ---------------------------------------------------------------------------------


def _chain(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        inner = _chain(node.value)
        return None if inner is None else f"{inner}.{node.attr}"
    return None


def _build_chain(name: str, ctx: ast.expr_context) -> ast.expr:
    parts = name.split(".")
    node: ast.expr = ast.Name(parts[0], ast.Load())
    for p in parts[1:]:
        node = ast.Attribute(node, p, ast.Load())
    node.ctx = ctx
    return node


class _Mapped(ast.NodeTransformer):
    """The old tree as the move would write it: dotted chains and strings mapped."""

    def __init__(self, mapping: Mapping) -> None:
        self.mapping = mapping

    def visit_Attribute(self, node: ast.Attribute) -> ast.AST:
        chain = _chain(node)
        if chain is not None:
            new = self.mapping.name(chain)
            return _build_chain(new, node.ctx) if new != chain else node
        return self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> ast.AST:
        if isinstance(node.value, str):
            return ast.Constant(self.mapping.text(node.value))
        return node


def _import_items(node: ast.stmt, modules: set[str]) -> list[str]:
    if isinstance(node, ast.Import):
        return [
            f"bind {a.asname} = module {a.name}" if a.asname else f"import {a.name}"
            for a in node.names
        ]
    assert isinstance(node, ast.ImportFrom)
    if node.level:
        return [f"relative {node.level} {node.module} {a.name} as {a.asname}" for a in node.names]
    out = []
    for a in node.names:
        full = f"{node.module}.{a.name}"
        bound = a.asname or a.name
        out.append(f"bind {bound} = module {full}" if full in modules else f"bind {bound} = {full}")
    return out


def canonical(tree: ast.Module, modules: set[str], name=lambda s: s) -> ast.Module:
    """Each run of import statements -> one sorted list of what it binds; docstrings' spaces."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    body[0].value = ast.Constant(" ".join(body[0].value.value.split()))
        for field in ("body", "orelse", "finalbody", "handlers"):
            stmts = getattr(node, field, None)
            if not isinstance(stmts, list) or not stmts or not isinstance(stmts[0], ast.AST):
                continue
            new, run_ = [], []
            for s in [*stmts, None]:
                if isinstance(s, ast.Import | ast.ImportFrom):
                    run_ += [name(i) for i in _import_items(s, modules)]
                    continue
                if run_:
                    new.append(ast.Expr(ast.Constant("IMPORTS: " + "; ".join(sorted(run_)))))
                    run_ = []
                if s is not None:
                    new.append(s)
            setattr(node, field, new)
    return tree


def compare(old_src: str, new_src: str, old_mods: set[str], new_mods: set[str], m: Mapping):
    """None when the two agree modulo the move, else a diff of their normalised forms."""
    old = canonical(_Mapped(m).visit(ast.parse(old_src)), old_mods, m.name)
    new = canonical(ast.parse(new_src), new_mods)
    if ast.dump(old) == ast.dump(new):
        return None
    a, b = ast.unparse(old).splitlines(), ast.unparse(new).splitlines()
    return "\n".join(difflib.unified_diff(a, b, "before (mapped)", "after", lineterm="", n=1))


def _utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def check(base: str) -> int:
    mapping = Mapping()
    before = git("ls-tree", "-r", "--name-only", base).splitlines()
    after = tracked()
    old_mods = {dotted(f) for f in before if f.endswith(".py")}
    new_mods = {dotted(f) for f in after if f.endswith(".py")}
    paths = dict(MOVES)
    for old, new in DATA_MOVES.items():
        paths |= {f: new + f[len(old) :] for f in before if f.startswith(old + "/")}
    bad = 0
    seen = set()
    for f in before:
        if f == ".gitignore":
            want = re.sub(r"(?m)^build/$", "/build/", git("show", f"{base}:{f}"))
            if want != (ROOT / f).read_text():
                print("check: .gitignore: not the base's with build/ anchored")
                bad += 1
            continue
        if not in_scope(f) and f not in paths:
            continue
        target = paths.get(f, f)
        seen.add(target)
        if not (ROOT / target).exists():
            print(f"check: {f}: missing after the move (expected {target})")
            bad += 1
            continue
        raw = subprocess.run(
            ["git", "show", f"{base}:{f}"], cwd=ROOT, capture_output=True, check=True
        ).stdout
        if b"\0" in raw or not _utf8(raw):
            if raw != (ROOT / target).read_bytes():
                print(f"check: {f} -> {target}: content changed")
                bad += 1
            continue
        old_b = raw.decode()
        new_t = (ROOT / target).read_text()
        if f.endswith(".py") and f not in SELF:
            diff = compare(old_b, new_t, old_mods, new_mods, mapping)
            if diff:
                print(f"check: {f} -> {target}: differs beyond the move:\n{diff}")
                bad += 1
        elif f in SELF:
            continue
        elif in_scope(f):
            expected = rewrite(f, old_b, mapping)
            if f == INTERNALS:
                expected = internals(expected)
            if expected != new_t:
                diff = difflib.unified_diff(
                    expected.splitlines(), new_t.splitlines(), "expected", "after", lineterm=""
                )
                print(f"check: {f}: not the rewrite of its base version:\n" + "\n".join(diff))
                bad += 1
        elif old_b != new_t:
            print(f"check: {f} -> {target}: content changed")
            bad += 1
    inits = {f"{p}/__init__.py" for p in PACKAGES if p not in KEEP_INIT}
    for f in after:
        if f not in seen and f not in inits and in_scope(f) and f not in set(before):
            print(f"check: {f}: new, and not a generated __init__.py")
            bad += 1
    for f in sorted(inits):
        if f not in after:
            print(f"check: {f}: not written")
            bad += 1
    n = sum(1 for f in before if f.endswith(".py") and in_scope(f))
    moved = sum(1 for f in MOVES if f in before)
    print(f"check: {n} Python files compared, {moved} moved; {bad} problem(s)")
    return 1 if bad else 0


def docs() -> int:
    """Regenerate the generated __init__.py files and docs/internals.md's table (idempotent)."""
    missing = [p for p in PACKAGES if not (ROOT / p).is_dir()]
    if missing:
        raise Refused(f"not moved yet (no {', '.join(missing)}): run first")
    for pkg in PACKAGES:
        if pkg not in KEEP_INIT:
            (ROOT / pkg / "__init__.py").write_text(init_text(pkg))
    path = ROOT / INTERNALS
    path.write_text(internals(path.read_text()))
    print("restructure: __init__.py files and the 'Who owns what' table regenerated")
    return 0


def table() -> int:
    reasons = problems(tracked())
    for r in reasons:
        print(f"restructure: {r}", file=sys.stderr)
    for old in absent(tracked()):
        print(f"restructure: not in this tree (its line is skipped): {old}")
    if not reasons:
        print(f"restructure: the table places every module ({len(MOVES)} lines)")
    return 2 if reasons else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("table", help="check that the table places every module (no changes)")
    sub.add_parser("run", help="move, rewrite and stage (on a clean tree)")
    c = sub.add_parser("check", help="the moves are pure: compare against the base tree")
    c.add_argument("--base", default="HEAD", help="the commit before the run (default HEAD)")
    sub.add_parser("owns", help="print the generated 'Who owns what' rows")
    sub.add_parser(
        "docs", help="after the move: regenerate the subpackages' __init__.py and the table"
    )
    args = parser.parse_args(argv)
    try:
        if args.cmd == "table":
            return table()
        if args.cmd == "run":
            return run()
        if args.cmd == "check":
            return check(args.base)
        if args.cmd == "docs":
            return docs()
        print(owns_table())
        return 0
    except Refused as exc:
        print(f"restructure: refused: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
