"""The CLI's inputs fuzzed with Hypothesis: task TOML (formats 1 and 2), plan JSON (for
export, view, render and graph), meshes and database files.

Every generated input is bad on purpose (a mutation of a valid one chosen to break it),
and the promise checked for each is the project's: exit status 2, one line on stderr
starting with ``error:``, no traceback, the database byte for byte as it was, and
bounded memory and time. Memory: the peak of what Python and numpy allocate while the
command runs (tracemalloc) stays under MEMORY_CAP, and the process's peak resident set
while it runs (Linux's VmHWM, reset before each command; it also counts what native
code allocates: trimesh's and coacd's C, SQLite) under RSS_CAP. Both hold because every
reader checks a size cap before it parses (graspdb.parts.inputs,
graspdb.parts.mesh_header: the file's size, a mesh's declared triangle count). Time:
each command runs under an alarm of HANG_S (a hang guard, not a speed assertion), and
the task's own --time-limit bounds a plan.

Findings are kept as ``@example``s of the test that found them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import resource
import shutil
import signal
import struct
import tomllib
import tracemalloc
from contextlib import contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import example, given
from hypothesis import strategies as st

from cli.main import cli
from graspdb import tolerances as tol
from tests.conftest import ASSETS, TASKS, TEST_DB
from tests.fuzzkit import fuzz_settings

pytestmark = pytest.mark.slow  # every command, fuzzed

MEMORY_CAP = 256 << 20  # [bytes] traced peak of one bad input's command
RSS_CAP = 1 << 30  # [bytes] peak RSS during one command (the process's imports: ~0.35 GiB)
CLEAR_REFS = Path("/proc/self/clear_refs")  # Linux: writing 5 resets the peak RSS
HANG_S = 120  # [s] a command still running then has hung

PARTS = ASSETS / "parts"


# -- the promise ----------------------------------------------------------------------------


@contextmanager
def _hang_guard(seconds: int = HANG_S):
    def hung(*_):
        raise TimeoutError(f"the command ran over {seconds} s")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _peak_rss() -> int:
    """[bytes] The peak resident set since CLEAR_REFS was written (Linux VmHWM); elsewhere
    the process's lifetime peak (getrusage: bytes on macOS)."""
    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) << 10  # kB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _invoke_bounded(args: list[str]):
    """Run ``graspdb ARGS`` in process under the hang guard and the memory trace:
    (result, its output, peak traced bytes); asserts no traceback."""
    if CLEAR_REFS.exists():
        CLEAR_REFS.write_text("5")
    tracemalloc.start()
    try:
        with _hang_guard():
            res = CliRunner().invoke(cli, args)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    out = res.stderr + res.stdout
    assert "Traceback" not in out, out
    rss = _peak_rss()
    assert rss < RSS_CAP, f"peak RSS {rss / 2**20:.0f} MiB running {args}"
    return res, out, peak


def refused(args: list[str], *fragments: str, db: Path | None = None) -> str:
    """Run ``graspdb ARGS`` in process; assert the promise; return the error line."""
    before = _sha(db) if db is not None else None
    res, out, peak = _invoke_bounded(args)
    assert res.exit_code == 2, (res.exit_code, out, res.exception)
    assert isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert peak < MEMORY_CAP, f"{peak / 2**20:.0f} MiB traced for {args}"
    if db is not None:
        assert _sha(db) == before, "the database changed"
    return lines[0]


@pytest.fixture(scope="module")
def served_db(tmp_path_factory) -> Path:
    """A copy of the test database, opened once (WAL mode is set on the first open), so
    that its bytes stay the same while nothing is written."""
    from graspdb.store import Database

    path = tmp_path_factory.mktemp("fuzz-db") / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    Database(path).close()
    return path


# -- task TOML --------------------------------------------------------------------------------


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def to_toml(task: dict) -> str:
    """A task dict as TOML: one ``key = value`` line per top-level key, inline tables."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in task.items())


def _base(name: str) -> dict:
    data = tomllib.loads((TASKS / name).read_text())
    for spec in data["parts"].values():
        spec["mesh"] = str((TASKS / spec["mesh"]).resolve())
    return data


BASES = {"paper.toml": _base("paper.toml"), "stack.toml": _base("stack.toml")}


def _required(task: dict) -> list[tuple]:
    """Paths of keys whose absence makes the task invalid."""
    paths = [("format",), ("table",), ("table", "height"), ("table", "center")]
    paths += [("table", "size"), ("parts",), ("assembly",), ("assembly", "at")]
    if task["format"] == "graspdb-task/1":
        paths.append(("assembly", "relative"))
    for name, spec in task["parts"].items():
        paths += [("parts", name), ("parts", name, "mesh"), ("parts", name, "initial")]
        paths.append(("parts", name, "initial", "xyz"))
        if "assembled" in spec:
            paths.append(("parts", name, "assembled"))
    return paths


def _numbers(task: dict) -> list[tuple]:
    """Paths of number lists whose every entry must be a finite number."""
    paths = [("table", "center"), ("table", "size"), ("assembly", "at")]
    if "relative" in task["assembly"]:
        paths += [("assembly", "relative", "xyz"), ("assembly", "relative", "rpy")]
    for name, spec in task["parts"].items():
        paths += [("parts", name, "initial", "xyz"), ("parts", name, "initial", "rpy")]
        if "assembled" in spec:
            paths.append(("parts", name, "assembled", "xyz"))
    return paths


def _get(d, path):
    for k in path:
        d = d[k]
    return d


def _poses(task: dict) -> list[tuple]:
    out = [("parts", n, "initial") for n in task["parts"]]
    if "relative" in task["assembly"]:
        out.append(("assembly", "relative"))
    return out


BAD_VALUES = st.sampled_from(["", "0.1", True, [], {}, [1.0], {"x": 1.0}, 7])
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
HUGE = st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 10**30, -(10**400)])
BAD_QUATS = st.sampled_from([[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.4]])
NOT_ROTATIONS = st.sampled_from(
    [
        [[2.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]],  # scaled
        [[1.0, 0.1, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]],  # sheared
        [[-1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]],  # mirrored
    ]
)
MESH_PATHS = st.sampled_from(
    ["DIR", "/dev/zero", "/dev/null", "/dev/urandom", "FIFO", "HUGE", "MISSING", "EMPTY"]
)


@st.composite
def bad_tasks(draw):
    """(toml text, what was broken): a bundled task with one mutation that makes it bad."""
    task = json.loads(json.dumps(BASES[draw(st.sampled_from(sorted(BASES)))]))
    kind = draw(
        st.sampled_from(
            ["missing", "mistyped", "non-finite", "huge", "quat", "matrix", "parts", "robot"]
            + ["mesh", "duplicate", "format"]
        )
    )
    if kind == "missing":
        path = draw(st.sampled_from(_required(task)))
        del _get(task, path[:-1])[path[-1]]
    elif kind == "mistyped":
        path = draw(st.sampled_from(_required(task)))
        _get(task, path[:-1])[path[-1]] = draw(BAD_VALUES)
    elif kind in ("non-finite", "huge"):
        path = draw(st.sampled_from(_numbers(task)))
        values = _get(task, path)
        values[draw(st.integers(0, len(values) - 1))] = draw(
            NON_FINITE if kind == "non-finite" else HUGE
        )
        if kind == "huge" and path[:2] == ("table", "size"):
            values[:] = [-abs(float(v)) for v in values]  # a huge table fits anything
    elif kind == "quat":
        pose = _get(task, draw(st.sampled_from(_poses(task))))
        pose.pop("rpy", None)
        pose["quat"] = draw(BAD_QUATS)
    elif kind == "matrix":
        pose = _get(task, draw(st.sampled_from(_poses(task))))
        pose.clear()
        pose["matrix"] = draw(NOT_ROTATIONS)
    elif kind == "parts":
        one = next(iter(task["parts"].values()))
        n = draw(st.sampled_from([65, 100, 1, 0])) if task["format"].endswith("2") else 3
        task["parts"] = {f"p{i}": json.loads(json.dumps(one)) for i in range(n)}
    elif kind == "robot":
        task.setdefault("robot", {})["model"] = draw(st.sampled_from(["ur5", "", "PANDA", "../x"]))
    elif kind == "mesh":
        name = draw(st.sampled_from(sorted(task["parts"])))
        task["parts"][name]["mesh"] = draw(MESH_PATHS)
    elif kind == "format":
        task["format"] = draw(st.sampled_from(["graspdb-task/3", "graspdb-task/1 ", 1, ""]))
    text = to_toml(task)
    if kind == "duplicate":  # a key given twice is a TOML error
        line = draw(st.sampled_from(text.splitlines()))
        text = text + line + "\n"
    return text, kind


@pytest.fixture(scope="module")
def special_paths(tmp_path_factory) -> dict[str, str]:
    """What MESH_PATHS' names stand for: a directory, a FIFO, a 2 GiB sparse file, ..."""
    tmp = tmp_path_factory.mktemp("fuzz-paths")
    (tmp / "dir.stl").mkdir()
    os.mkfifo(tmp / "fifo.stl")
    with open(tmp / "huge.stl", "wb") as f:
        f.truncate(2 << 30)  # sparse: no disk used, but 2 GiB to read
    (tmp / "empty.stl").write_bytes(b"")
    return {
        "DIR": str(tmp / "dir.stl"),
        "FIFO": str(tmp / "fifo.stl"),
        "HUGE": str(tmp / "huge.stl"),
        "MISSING": str(tmp / "missing.stl"),
        "EMPTY": str(tmp / "empty.stl"),
    }


@fuzz_settings(40)
@given(case=bad_tasks())
@example(case=('"format" = "graspdb-task/1"\n"format" = "graspdb-task/1"\n', "duplicate"))
@example(case=(to_toml({**BASES["paper.toml"], "table": {"height": -(10**400)}}), "huge"))
def test_fuzz_bad_tasks_are_one_line_exit_2(case, tmp_path, served_db, special_paths):
    text, kind = case
    for name, real in special_paths.items():
        text = text.replace(f'"{name}"', json.dumps(real))
    n = len(list(tmp_path.iterdir()))  # tmp_path is shared by the examples
    path = tmp_path / f"task{n}.toml"
    path.write_text(text)
    out = tmp_path / f"plan{n}.json"
    args = ["plan", str(path), "--db", str(served_db), "--time-limit", "2", "--out", str(out)]
    refused(args, db=served_db)
    assert not out.exists()


@pytest.mark.parametrize("name", ["DIR", "FIFO", "HUGE", "/dev/zero", "/dev/urandom"])
def test_a_task_path_to_a_directory_device_fifo_or_huge_file(name, special_paths, served_db):
    """The task file itself (not a mesh in it)."""
    path = special_paths.get(name, name)
    refused(["plan", path, "--db", str(served_db)], path, db=served_db)


# -- plan JSON --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def found_plan(tmp_path_factory) -> dict:
    import planner
    from graspdb.parts.task import load_task
    from graspdb.store import Database
    from planner import Options

    tmp = tmp_path_factory.mktemp("fuzz-plan")
    shutil.copy(TEST_DB, tmp / "demo.sqlite")
    with Database(tmp / "demo.sqlite") as db:
        doc = planner.plan(db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
    assert doc["status"] == "found"
    return doc


def _paths(node, prefix=()):
    """Every (path, value) in a JSON tree (lists sampled: their first, second and last)."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i in sorted({0, 1, len(node) - 1} & set(range(len(node)))):
            yield from _paths(node[i], (*prefix, i))


REPLACEMENTS = st.sampled_from(
    [None, "", "x", 0, -1, 10**30, 1e308, math.nan, math.inf, -math.inf, True, [], {}]
    + [[[]], [None] * 3, {"format": "graspdb-plan/1"}]
)


@st.composite
def mutated_plans(draw, doc: dict) -> bytes:
    """A found plan's JSON with one to three mutations: a node deleted, replaced by
    another type or a non-finite or huge number, a list emptied or cut; or the text
    itself truncated or nested deeply."""
    kind = draw(st.sampled_from(["tree", "tree", "tree", "truncate", "nest"]))
    if kind == "truncate":
        text = json.dumps(doc)
        return text[: draw(st.integers(0, len(text) - 1))].encode()
    if kind == "nest":
        depth = draw(st.sampled_from([10_000, 100_000]))
        return ("[" * depth + "]" * depth).encode()
    doc = json.loads(json.dumps(doc))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(doc) if p]
        path = draw(st.sampled_from(paths))
        parent = _get(doc, path[:-1])
        what = draw(st.sampled_from(["delete", "replace", "empty", "cut"]))
        if what == "delete":
            del parent[path[-1]]
        elif what == "replace" or not isinstance(parent[path[-1]], list | dict):
            parent[path[-1]] = draw(REPLACEMENTS)
        elif what == "empty":
            parent[path[-1]].clear()
        else:
            node = parent[path[-1]]
            if isinstance(node, list) and node:
                del node[draw(st.integers(0, len(node) - 1)) :]
    return json.dumps(doc, allow_nan=True).encode()


def plan_command(kind: str, plan: Path, tmp: Path) -> list[str]:
    n = len(list(tmp.iterdir()))
    return {
        "export": ["export", str(plan), "--format", "csv", "--out", str(tmp / f"out{n}.csv")],
        "jsonl": ["export", str(plan), "--format", "jsonl", "--out", str(tmp / f"out{n}.jsonl")],
        "graph": ["graph", str(plan), "--out", str(tmp / f"graph{n}.svg")],
        "render": ["render", str(plan), "--out", str(tmp / f"render{n}"), "--size", "64x64"],
        "view": ["view", str(plan), "--port", "1"],
    }[kind]


class _NoServer:
    """The viewer without its web server: it reads the plan (its scene) and returns."""

    url = "http://127.0.0.1:1"

    def __init__(self, doc: dict, host: str = "", port: int = 0, simulated=None) -> None:
        from planner.viz.scene import PlanScene

        self.scene = PlanScene(doc)

    def wait(self) -> None:
        return None


def read_or_refused(args: list[str], must_read: bool = False) -> None:
    """A plan that is still good after a mutation may be read (exit 0); one that is not
    gets the promise. Nothing else: no traceback, no other status."""
    res, out, peak = _invoke_bounded(args)
    assert res.exit_code in ((0,) if must_read else (0, 2)), (res.exit_code, out[-2000:])
    if res.exit_code == 2:
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
        assert isinstance(res.exception, SystemExit), repr(res.exception)
    assert peak < MEMORY_CAP, f"{peak / 2**20:.0f} MiB traced for {args}"


@pytest.mark.parametrize("kind", ["export", "jsonl", "graph", "view", "render"])
def test_fuzz_plan_readers(kind, found_plan, tmp_path, monkeypatch):
    import planner.viz.viewer as viewer

    monkeypatch.setattr(viewer, "PlanViewer", _NoServer)
    good = _write(tmp_path, json.dumps(found_plan).encode())
    read_or_refused(plan_command(kind, good, tmp_path), must_read=True)  # the reader works

    @fuzz_settings({"export": 10, "jsonl": 5, "graph": 8, "view": 8, "render": 3}[kind])
    @given(data=mutated_plans(found_plan))
    def run(data):
        read_or_refused(plan_command(kind, _write(tmp_path, data), tmp_path))

    run()


def _write(tmp: Path, data: bytes) -> Path:
    path = tmp / f"plan{len(list(tmp.iterdir()))}.json"
    path.write_bytes(data)
    return path


def _first_step_with(doc: dict, key: str) -> int:
    return next(i for i, step in enumerate(doc["steps"]) if key in step)


def _graph(doc: dict) -> dict:
    return next(iter(doc["search"]["graphs"].values()))


def _cut_positions(d: dict) -> None:
    d["steps"][_first_step_with(d, "trajectory")]["trajectory"]["positions"] = [[0.0], [1.0, 2.0]]


# Mutations the fuzz found (graph: a path node without its 'circle'; view: a pair
# unpacked from one number), kept as a fixed corpus with their neighbours.
PLAN_CORPUS = {
    "graph path node without circle": lambda d: _graph(d)["path"][0].pop("circle"),
    "graph path node a number": lambda d: _graph(d)["path"].__setitem__(0, 1),
    "graph circles ragged": lambda d: _graph(d)["circles"].append({"key": 1}),
    "start one value": lambda d: d.update(start=[0.0]),
    "positions ragged": _cut_positions,
    "parts empty": lambda d: d["parts"].clear(),
    "steps not a list": lambda d: d.update(steps={"0": 1}),
}


@pytest.mark.parametrize("kind", ["export", "graph", "view"])  # render reads as view does
@pytest.mark.parametrize("mutation", sorted(PLAN_CORPUS))
def test_plan_corpus(kind, mutation, found_plan, tmp_path, monkeypatch):
    import planner.viz.viewer as viewer

    monkeypatch.setattr(viewer, "PlanViewer", _NoServer)
    doc = json.loads(json.dumps(found_plan))
    PLAN_CORPUS[mutation](doc)
    read_or_refused(plan_command(kind, _write(tmp_path, json.dumps(doc).encode()), tmp_path))


# -- meshes -----------------------------------------------------------------------------------


def _binary_stl(tris: list) -> bytes:
    body = b"".join(struct.pack("<12fH", 0, 0, 0, *[c for v in t for c in v], 0) for t in tris)
    return b"\0" * 80 + struct.pack("<I", len(tris)) + body


BLOCK = (PARTS / "block.stl").read_bytes()  # a binary STL
ZERO_AREA = _binary_stl([[(0, 0, 0), (0.01, 0, 0), (0.02, 0, 0)]] * 12)  # collinear


@st.composite
def bad_meshes(draw) -> tuple[str, bytes]:
    """(suffix, bytes) of a mesh broken on purpose."""
    kind = draw(
        st.sampled_from(
            ["truncated", "magic", "zero-area", "declared", "ply-declared", "nan", "garbage"]
            + ["off-declared", "ascii-cut"]
        )
    )
    if kind == "truncated":  # a binary STL cut short of what its header declares
        return ".stl", BLOCK[: draw(st.integers(0, len(BLOCK) - 1))]
    if kind == "magic":
        suffix = draw(st.sampled_from([".ply", ".off", ".glb", ".3mf", ".obj"]))
        return suffix, draw(
            st.sampled_from([b"plx\n", b"PK\x03\x04", b"glTF", b"\x7fELF"])
        ) + BLOCK[4:]
    if kind == "zero-area":
        return ".stl", ZERO_AREA
    if kind == "declared":  # a header declaring millions of triangles, a few bytes of data
        n = draw(st.sampled_from([10**7, 2**32 - 1, tol.MESH_MAX_FACES + 1]))
        return ".stl", BLOCK[:80] + struct.pack("<I", n) + BLOCK[
            84 : 84 + 50 * draw(st.integers(0, 3))
        ]
    if kind == "ply-declared":
        n = draw(st.sampled_from(["10000000", "99999999999", "-1", "x"]))
        head = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
        head += f"property float y\nproperty float z\nelement face {n}\n"
        head += "property list uchar int vertex_indices\nend_header\n"
        return ".ply", head.encode() + b"\0" * draw(st.integers(0, 64))
    if kind == "off-declared":
        return ".off", b"OFF\n10000000 20000000 0\n0 0 0\n"
    if kind == "nan":
        v = draw(st.sampled_from([math.nan, math.inf]))
        return ".stl", _binary_stl([[(0, 0, 0), (0.03, 0, 0), (0, v, 0.03)]] * 4)
    if kind == "ascii-cut":  # an ASCII STL cut inside a facet
        text = "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.03 0 0\n"
        return ".stl", text.encode()[: draw(st.integers(8, len(text)))]
    return draw(st.sampled_from([".stl", ".obj", ".ply"])), draw(
        st.binary(min_size=1, max_size=300)
    )


@fuzz_settings(25)
@given(mesh=bad_meshes())
@example(mesh=(".stl", BLOCK[:80] + struct.pack("<I", 10**7)))  # 10^7 declared, no data
def test_fuzz_bad_meshes_are_one_line_exit_2(mesh, tmp_path, served_db):
    suffix, data = mesh
    path = tmp_path / f"part{len(list(tmp_path.iterdir()))}{suffix}"
    path.write_bytes(data)
    refused(["build", str(path), "--db", str(served_db)], path.name, db=served_db)


def test_a_mesh_over_the_face_cap_is_refused_before_it_is_parsed(tmp_path, monkeypatch):
    """The declared count is checked on the header: the parser never sees the file."""
    import trimesh

    from graspdb.errors import MeshError
    from graspdb.parts.part import parse_part

    def never(*a, **k):
        raise AssertionError("parsed")

    monkeypatch.setattr(trimesh, "load", never)
    data = BLOCK[:80] + struct.pack("<I", 10**7) + b"\0" * (50 * 10**3)
    with pytest.raises(MeshError, match="declaring 10000000 triangles"):
        parse_part(data, "big.stl", "big")
    head = b"ply\nformat ascii 1.0\nelement vertex 3\nelement face 10000000\nend_header\n"
    with pytest.raises(MeshError, match="declares 10000000 face elements, over the cap"):
        parse_part(head, "big.ply", "big")


# -- database files ---------------------------------------------------------------------------


def _foreign(path: Path) -> None:
    import sqlite3

    con = sqlite3.connect(path)
    con.execute("create table invoices (id integer primary key, total real)")
    con.commit()
    con.close()


def _newer(path: Path) -> None:
    import sqlite3

    con = sqlite3.connect(path)
    con.execute("update alembic_version set version_num = 'f00dfeedbeef'")
    con.commit()
    con.close()


DB_CASES = {
    "truncated": lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 3]),
    "header only": lambda p: p.write_bytes(p.read_bytes()[:100]),
    "garbage": lambda p: p.write_bytes(b"not a database\n" * 400),
    "foreign schema": lambda p: (p.unlink(), _foreign(p)),
    "newer schema": _newer,
    "header flipped": lambda p: p.write_bytes(b"SQLite format 4\0" + p.read_bytes()[16:]),
}


@pytest.mark.parametrize("case", sorted(DB_CASES))
@pytest.mark.parametrize("command", ["parts", "plan"])
def test_a_bad_database_file_is_one_line_and_left_as_it_was(case, command, tmp_path):
    path = tmp_path / "bad.sqlite"
    shutil.copy(TEST_DB, path)
    DB_CASES[case](path)
    args = ["parts", "--db", str(path)]
    if command == "plan":
        args = ["plan", str(TASKS / "paper.toml"), "--db", str(path), "--time-limit", "2"]
    refused(args, db=path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.sqlite"]  # no -wal, no journal


@fuzz_settings(10)
@given(
    offset=st.integers(100, TEST_DB.stat().st_size - 1),
    junk=st.binary(min_size=1, max_size=4096),
)
def test_fuzz_a_corrupted_page_is_read_or_refused_never_written(offset, junk, tmp_path, served_db):
    """Bytes overwritten anywhere past the header of a database already in WAL mode (a
    good file is switched once, on its first open): the read either works (the page was
    not needed) or is one line, exit 2; the file is never written."""
    path = tmp_path / f"c{len(list(tmp_path.iterdir()))}.sqlite"
    good = served_db.read_bytes()
    data = bytearray(good)
    data[offset : offset + len(junk)] = junk
    path.write_bytes(bytes(data[: len(good)]))
    before = _sha(path)
    read_or_refused(["parts", "--db", str(path)])
    assert _sha(path) == before
