"""Identical parts (issue 21, item 1): any number of copies of one mesh, in a format-1
pair (a part with itself) and in a format-2 assembly. The shape and its grasps are
stored once; each copy is its own part of the task and of the plan, with its own
initial and final pose, and every plan found is valid by check-plan.

The meshes are generated (tests/copykit.py): two stacked L-blocks (format 1 and 2), a
plate with four identical pegs in a 2 x 2 grid, a table top on four identical legs.
One database is built for all of them, once for the module.
"""

from __future__ import annotations

import json
import shutil
import sqlite3

import numpy as np
import pytest

import planner
from graspdb.build.builder import Status, build, build_tasks
from graspdb.build.catalogue import load_catalogue
from graspdb.build.partrows import BuildParams
from graspdb.grippers.gripper import panda_hand
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.query.context import Options
from tests import copykit as kit
from tests.buildkit import check_consistent, same_rows
from tests.buildkit import cli as run
from tests.conftest import db_content as contents

pytestmark = pytest.mark.slow  # real builds and plans

HOLES = [(-0.025, -0.016), (0.025, -0.016), (-0.025, 0.016), (0.025, 0.016)]  # [m]
LEGS = [(-0.06, -0.022), (0.06, -0.022), (-0.06, 0.022), (0.06, 0.022)]  # [m]
SPOTS = [  # reachable initial (xyz, yaw) for four copies, right of the robot
    ((0.36, 0.24, 0.0), 0.2),
    ((0.47, 0.26, 0.0), -0.3),
    ((0.58, 0.22, 0.0), 0.0),
    ((0.44, 0.36, 0.0), 0.5),
]
L_ON_L = (0.0185, 0.0, 0.0185)  # [m] upper L on the lower one's foot, 0.5 mm off it
FAST = BuildParams(n_samples=300)  # the pairs file's builds: about storing, not planning
TWO_L = [((0.45, -0.26, 0.0), 0.3), ((0.42, 0.26, 0.0), -0.5)]


def _tasks(tmp) -> dict:
    ell = kit.l_block(tmp / "ell.stl")
    plate = kit.grid_plate(tmp / "grid_plate.stl", HOLES)
    peg = kit.bar(tmp / "peg16.stl", (0.016, 0.016, 0.05))  # 0.5 mm per side in its hole
    top = kit.bar(tmp / "top.stl", (0.15, 0.064, 0.025))
    leg = kit.bar(tmp / "leg.stl", (0.012, 0.012, 0.045))
    return {
        "two_l_pair": kit.task_1(tmp / "two_l_pair.toml", ell, ["lower", "upper"], TWO_L, L_ON_L),
        "two_l": kit.task_2(
            tmp / "two_l.toml",
            [("lower", ell, TWO_L[0], (0.0, 0.0, 0.0)), ("upper", ell, TWO_L[1], L_ON_L)],
        ),
        "pegs": kit.task_2(
            tmp / "pegs.toml",
            [("plate", plate, ((0.45, -0.28, 0.0), 0.1), (0.0, 0.0, 0.0))]
            + [(f"peg{i}", peg, SPOTS[i], (x, y, 0.005)) for i, (x, y) in enumerate(HOLES)],
        ),
        "table": kit.task_2(
            tmp / "table.toml",
            [("top", top, ((0.45, -0.3, 0.0), 0.0), (0.0, 0.0, 0.0455))]
            + [(f"leg{i}", leg, SPOTS[i], (x, y, 0.0)) for i, (x, y) in enumerate(LEGS)],
        ),
    }


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """(tasks by name, database path, the build's summary): every task built at once."""
    tmp = tmp_path_factory.mktemp("copies")
    tasks = _tasks(tmp)
    path = tmp / "copies.sqlite"
    with Database(path, create=True) as db:
        summary = build_tasks(db, [load_task(t) for t in tasks.values()], gripper=panda_hand())
    return tasks, path, summary


@pytest.fixture(scope="module")
def plans(built):
    tasks, path, _ = built
    out = {}
    with Database(path) as db:
        for name, file in tasks.items():
            task = load_task(file)
            out[name] = planner.plan(db, task, Options(seed=0)).document
    return out


def test_each_shape_and_its_grasps_are_stored_once(built):
    tasks, path, summary = built
    assert not summary.failed
    # one part per mesh, built once although the tasks use it 2 or 4 times
    assert sorted(r.name for r in summary.parts) == ["ell", "grid_plate", "leg", "peg16", "top"]
    assert [r.label for r in summary.pairs] == ["ell+ell"]
    assert len(summary.disassemblies) == 3
    assert all(d.sequences > 0 for d in summary.disassemblies)
    assert check_consistent(path) == {"parts": 5, "assemblies": 1}
    with sqlite3.connect(path) as con:
        (a, b), *more = con.execute("SELECT part_a_id, part_b_id FROM assemblies").fetchall()
        assert a == b and not more  # the pair row names the one stored part twice
        assert con.execute("SELECT COUNT(*) FROM grasp_sets").fetchone()[0] == 5
        rows = con.execute(
            "SELECT p.name, COUNT(*) FROM disassembly_parts d JOIN parts p ON p.id = d.part_id "
            "GROUP BY d.disassembly_id, p.name"
        ).fetchall()
    assert sorted(set(rows)) == [
        ("ell", 2),
        ("grid_plate", 1),
        ("leg", 4),
        ("peg16", 4),
        ("top", 1),
    ]
    # a second build computes nothing
    with Database(path) as db:
        again = build_tasks(db, [load_task(t) for t in tasks.values()], gripper=panda_hand())
    assert {r.status for r in again.reports} == {Status.UNCHANGED}
    assert {d.status for d in again.disassemblies} == {"unchanged"}


@pytest.mark.parametrize("name", ["two_l_pair", "two_l", "pegs", "table"])
def test_copies_are_planned_each_as_its_own_part(built, plans, name, check_plan):
    tasks, _, _ = built
    plan, task = plans[name], load_task(tasks[name])
    assert plan["status"] == "found", json.dumps(plan["search"])[:3000]
    rep = check_plan(plan)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    # the plan's parts are the task's, by its names, each with its own initial and final
    assert list(plan["parts"]) == [tp.name for tp in task.parts]
    meshes = {p["mesh"] for p in plan["parts"].values()}
    assert len(meshes) < len(plan["parts"])  # copies really share a mesh
    finals = {n: np.array(p["final"]) for n, p in plan["parts"].items()}
    for tp in task.parts:
        assert np.allclose(plan["parts"][tp.name]["initial"], tp.initial, atol=1e-12)
    base = plan["base_part"]
    F = finals[base] @ np.linalg.inv(task.assembled[base])
    for n, T in task.assembled.items():  # one rigid frame for the whole assembly
        assert np.allclose(finals[n], F @ T, atol=1e-9), n
    assert np.allclose(finals[base][:2, 3], task.at)
    # every copy is moved by the plan, released at its own final pose
    released = [s["part"] for s in plan["steps"] if s["type"] == "release"]
    assert set(released) >= {n for n in plan["parts"] if n != base}
    if task.multi:
        assert sorted(plan["search"]["sequence"]) == sorted(plan["parts"])


def test_copies_in_the_task_file_order_do_not_matter(built, plans, tmp_path):
    """Naming the pegs in another order (peg0 in the hole of peg3 and so on) is another
    task with the same stored graph: the canonical order is by geometry, then pose."""
    tasks, path, _ = built
    text = tasks["pegs"].read_text()
    swapped = tmp_path / "pegs_renamed.toml"
    swapped.write_text(
        text.replace("[parts.peg0]", "[parts.pegX]")
        .replace("[parts.peg3]", "[parts.peg0]")
        .replace("[parts.pegX]", "[parts.peg3]")
    )
    with Database(path) as db:
        plan = planner.plan(db, load_task(swapped), Options(seed=0)).document
    assert plan["status"] == "found"
    swap = {"peg0": "peg3", "peg3": "peg0"}
    same = plans["pegs"]
    steps = json.dumps(same["steps"]).replace('"peg0"', '"pegX"').replace('"peg3"', '"peg0"')
    assert json.dumps(plan["steps"]) == steps.replace('"pegX"', '"peg3"')
    assert plan["search"]["sequence"] == [swap.get(n, n) for n in same["search"]["sequence"]]
    for n, p in plan["parts"].items():
        assert p["final"] == same["parts"][swap.get(n, n)]["final"]


def test_two_files_of_one_shape_are_two_copies(built, tmp_path, check_plan):
    """B's mesh a byte copy of A's under another file name: the stored part ``ell`` is
    used for both, nothing is built again, and the pair plans."""
    tasks, path, _ = built
    db_path = tmp_path / "copies.sqlite"
    shutil.copy(path, db_path)
    ell = tasks["two_l_pair"].parent / "ell.stl"
    other = tmp_path / "brick.stl"
    other.write_bytes(ell.read_bytes())
    text = tasks["two_l_pair"].read_text()
    head, _, tail = text.partition("[parts.upper]")
    task = tmp_path / "two_files.toml"
    task.write_text(head + "[parts.upper]" + tail.replace(str(ell), str(other), 1))
    before = contents(db_path)
    with Database(db_path) as db:
        summary = build_tasks(db, [load_task(task)], gripper=panda_hand())
        assert {r.status for r in summary.reports} == {Status.UNCHANGED}
        assert [r.label for r in summary.pairs] == ["ell+ell"]
        plan = planner.plan(db, load_task(task), Options(seed=0)).document
    assert contents(db_path) == before
    assert plan["status"] == "found" and plan["parts"]["upper"]["mesh"] == str(other)
    rep = check_plan(plan)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]


def test_show_names_the_base_copy(built):
    _, path, _ = built
    res = run("show", "ell+ell", "--db", path, "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["part_a"] == doc["part_b"] == "ell"
    assert {c["base"] for c in doc["candidates"]} <= {"ell (A)", "ell (B)"}
    assert any(c["status"] == "ok" for c in doc["candidates"])


PAIRS = """format = "graspdb-pairs/1"

[parts]
ell = "ell.stl"
bar = "bar.stl"

[[pairs]]
a = "ell"
b = "ell"
relative = {{ xyz = [{x}, 0.0, {z}], rpy = [0.0, 0.0, 0.0] }}

[[pairs]]
a = "bar"
b = "bar"
relative = {{ xyz = [0.0, 0.0, 0.0405], rpy = [0.0, 0.0, 0.0] }}
"""


def test_a_pairs_file_pairs_a_part_with_itself_serial_dask_and_rebuilt(tmp_path):
    """Pairs of a part with itself in a pairs file: the same rows built serially and on
    a local Dask cluster (whose tasks are keyed by part name); a forced rebuild of the
    part carries its pair with itself, in the same transaction."""
    kit.l_block(tmp_path / "ell.stl")
    kit.bar(tmp_path / "bar.stl", (0.05, 0.03, 0.04))
    cat = tmp_path / "pairs.toml"
    cat.write_text(PAIRS.format(x=L_ON_L[0], z=L_ON_L[2]))
    serial, dask = tmp_path / "serial.sqlite", tmp_path / "dask.sqlite"
    read = load_catalogue(cat)
    assert [(q.a, q.b) for q in read.pairs] == [("ell", "ell"), ("bar", "bar")]
    with Database(serial, create=True) as db:
        got = build(db, read.parts, read.pairs, FAST)
    assert {r.status for r in got.reports} == {Status.BUILT} and len(got.reports) == 4
    res = run("build", "--pairs", cat, "--db", dask, "--samples", "300", "--workers", "2")
    assert res.returncode == 0, res.stderr
    same_rows(serial, dask)
    assert check_consistent(serial) == {"parts": 2, "assemblies": 2}
    with Database(serial) as db:
        again = build(db, read.parts[:1], (), FAST, force=True)
    got = {r.label: r for r in again.reports}
    assert set(got) == {"ell", "ell+ell"}  # bar and its pair are left alone
    assert got["ell"].status == got["ell+ell"].status == Status.REBUILT and got["ell+ell"].carried
    assert check_consistent(serial) == {"parts": 2, "assemblies": 2}
    same_rows(serial, dask)


def test_what_is_still_wrong_is_refused_one_line_exit_2_unchanged(built, tmp_path):
    """Two different meshes under one name (two files ``ell.stl``), and two copies in
    one place, are refused before anything is written."""
    tasks, path, _ = built
    db_path = tmp_path / "copies.sqlite"
    shutil.copy(path, db_path)
    before = contents(db_path)
    fake = kit.bar(tmp_path / "other" / "ell.stl", (0.03, 0.03, 0.03))
    ell = str(tasks["two_l"].parent / "ell.stl")
    two = tasks["two_l"].read_text()
    head, _, tail = two.partition("[parts.upper]")
    cases = [
        (
            head + "[parts.upper]" + tail.replace(ell, str(fake)),
            "two different meshes would both be stored as part 'ell'",
        ),
        (
            tasks["two_l_pair"]
            .read_text()
            .replace(f"xyz = [{L_ON_L[0]!r}, 0.0, {L_ON_L[2]!r}]", "xyz = [0.0, 0.0, 0.0]"),
            "two copies of 'ell' at the identity relative pose",
        ),
    ]
    for i, (text, match) in enumerate(cases):
        task = tmp_path / f"bad{i}.toml"
        task.write_text(text)
        res = run("build", "--task", task, "--db", db_path)
        lines = [ln for ln in (res.stdout + res.stderr).splitlines() if ln.strip()]
        assert res.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), lines
        assert match in lines[0], lines[0]
    assert contents(db_path) == before


def test_copies_are_two_bodies_in_the_planners_world(built):
    """Both copies resolve to the one stored part (its arrays shared, read-only), yet
    each is its own body: the held copy collides with the other one."""
    from planner.query.problem import load_problem
    from planner.robot.arm import Robot
    from planner.world.collision import World
    from planner.world.ik import IK

    tasks, path, _ = built
    task = load_task(tasks["two_l_pair"])
    with Database(path) as db:
        problem = load_problem(db, task)
    lower, upper = problem.parts["lower"], problem.parts["upper"]
    assert lower.record.id == upper.record.id and lower is not upper
    assert lower.grasps is upper.grasps and not lower.grasps.hand_in_part.flags.writeable
    t = task.table
    w = World(Robot(problem.spec), t.center, t.size, t.height, [])
    w.add_part("lower", lower.pieces, lower.initial)
    w.add_part("upper", upper.pieces, upper.initial)
    down = np.diag([1.0, -1.0, -1.0, 1.0])  # the hand pointing down
    down[:3, 3] = [0.5, 0.0, 0.3]
    q = IK(w.robot).solve(down)
    assert q is not None
    ee_in_part = np.eye(4)
    ee_in_part[2, 3] = -0.15  # the copy 15 cm beyond the hand, clear of its fingers
    w.attach("upper", ee_in_part)
    held = w.held_part_pose(q)
    assert w.is_valid(q, 0.04, 0.0)
    w.set_part_pose("lower", held)  # the other copy where the held one is
    assert not w.is_valid(q, 0.04, 0.0)
    assert ("lower", "upper") in {tuple(sorted(c)) for c in w.collisions(q, 0.04)}
    w.set_part_pose("lower", lower.initial)
    assert w.is_valid(q, 0.04, 0.0)


def test_the_service_plans_copies_of_one_stored_part(built, tmp_path, monkeypatch, check_plan):
    """A request naming the stored part ``ell`` for both parts of a pair (the service
    reads no mesh files) plans as the task file does."""
    import tomllib
    from types import SimpleNamespace

    from planner.service.database import LiveDatabase
    from planner.service.intake import plan_request
    from planner.service.worker import run_job

    tasks, path, _ = built
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    data = tomllib.loads(tasks["two_l_pair"].read_text())
    for spec in data["parts"].values():
        spec["part"] = "ell"
        del spec["mesh"]
    state = SimpleNamespace(db=LiveDatabase(f"sqlite:///{path}"), db_url=f"sqlite:///{path}")
    kind, status, stopped, text = run_job(state, ("plan", plan_request(data, 0, 60.0, 60.0, 0.01)))[
        :4
    ]
    monkeypatch.undo()  # check-plan keeps its environment and caches under the real cache
    assert (kind, status, stopped) == ("plan", "found", None), text
    plan = json.loads(text)
    assert list(plan["parts"]) == ["lower", "upper"]
    assert plan["parts"]["lower"]["mesh"] == plan["parts"]["upper"]["mesh"]
    rep = check_plan(plan)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
