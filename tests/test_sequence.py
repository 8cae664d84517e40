"""planner.assembly.sequence end to end: the bundled assemblies of more than two parts are
planned, every plan passes check-plan (found, timed; its ``support`` rule after every
release and pick), the order of the task's parts changes nothing, and an assembly that
cannot be built is reported with its reasons."""

from __future__ import annotations

import json
import random
import re
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

import planner
from bench.scale_tasks import grid_task
from cli.main import cli
from graspdb import tolerances as tol
from graspdb.errors import NotFoundError
from graspdb.parts.task import load_task, parse_task
from graspdb.store import Database
from planner.assembly.sequence import capped, level_budget
from planner.query.context import Options
from planner.robot.build import build_for_task
from planner.sim.replay import simulate_plan
from tests.conftest import ASSEMBLY_TASKS, PARTS, TASKS, run_check_plan

pytestmark = pytest.mark.slow  # N-part builds and plans


def shuffled(name: str, seed: int) -> str:
    """The task file's text with its [parts.NAME] tables in another order."""
    text = (TASKS / f"{name}.toml").read_text().replace('"../parts/', f'"{PARTS}/')
    blocks = re.split(r"\n(?=\[)", text)
    parts = [b for b in blocks if b.startswith("[parts.")]
    rest = [b for b in blocks if not b.startswith("[parts.")]
    order = parts[:]
    while order == parts:
        random.Random(seed).shuffle(order)
        seed += 1
    head, tail = rest[0], rest[1:]
    return "\n".join([head, *[p.rstrip("\n") + "\n" for p in order], *tail])


@pytest.fixture(scope="module")
def db(assembly_db_path):
    with Database(assembly_db_path) as database:
        yield database


@pytest.fixture(scope="module")
def plans(db, tmp_path_factory):
    """Each bundled assembly planned twice: as written, and with its parts shuffled."""
    tmp = tmp_path_factory.mktemp("shuffled")
    out = {}
    for name in ASSEMBLY_TASKS:
        plan = planner.plan(db, load_task(TASKS / f"{name}.toml"), Options(seed=0)).document
        path = tmp / f"{name}.toml"
        path.write_text(shuffled(name, 1))
        again = planner.plan(db, load_task(path), Options(seed=0)).document
        out[name] = (plan, again)
    return out


def _sequence(plan):
    return plan["search"]["sequence"]


@pytest.mark.parametrize("name", ASSEMBLY_TASKS)
def test_bundled_assembly_is_planned_and_valid(plans, name, tmp_path):
    plan, again = plans[name]
    assert plan["format"] == "graspdb-plan/2" and plan["status"] == "found"
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    moves = [s for s in plan["steps"] if s["type"] == "move"]
    assert rep["stats"]["timed_moves"] == f"{len(moves)}/{len(moves)}"
    # every part ends at F @ assembled for one rigid F, the base at `at`
    task = load_task(TASKS / f"{name}.toml")
    base = plan["base_part"]
    F = np.array(plan["parts"][base]["final"]) @ np.linalg.inv(task.assembled[base])
    for n, T in task.assembled.items():
        assert np.allclose(np.array(plan["parts"][n]["final"]), F @ T, atol=1e-9)
    assert np.allclose(np.array(plan["parts"][base]["final"])[:2, 3], task.at)
    assert sorted(_sequence(plan)) == sorted(task.assembled) and _sequence(plan)[0] == base
    # placed in the order of the sequence, each by one release at its final pose
    released = [s["part"] for s in plan["steps"] if s["type"] == "release"]
    assert [p for i, p in enumerate(released) if p not in released[i + 1 :]] == _sequence(plan)


@pytest.mark.parametrize("name", ASSEMBLY_TASKS)
def test_the_order_of_the_parts_in_the_task_does_not_matter(plans, name):
    plan, again = plans[name]
    assert list(again["task"]["parts"]) != list(plan["task"]["parts"])  # really shuffled
    assert again["status"] == "found"
    assert again["steps"] == plan["steps"]  # the same plan, step for step
    assert again["base_part"] == plan["base_part"] and _sequence(again) == _sequence(plan)
    for n in plan["parts"]:
        assert again["parts"][n]["final"] == plan["parts"][n]["final"]


def test_the_sequences_respect_the_assemblies(plans):
    up = [0.0, 0.0, 1.0]
    stack = plans["stack"][0]
    assert _sequence(stack) == ["bottom", "middle", "top"]
    plate = plans["plate"][0]
    assert _sequence(plate)[0] == "plate"
    box = plans["box"][0]
    assert _sequence(box) == ["box", "block", "lid"]  # the block before the lid
    frame = plans["frame"][0]
    assert _sequence(frame)[-1] == "crossbar"  # after both posts
    for plan in (stack, plate, box, frame):
        assert plan["search"]["chosen"]["stance_up"] == up


@pytest.mark.parametrize("name", ASSEMBLY_TASKS)
def test_bundled_assemblies_work_in_simulation(db, plans, name):
    """Each bundled N-part plan (format 2, checked by check-plan in
    test_bundled_assembly_is_planned_and_valid) replayed in MuJoCo (planner/sim/): no
    part slips in the hand or moves while unheld beyond 2 mm / 2 degrees, and every part
    ends within them of its final pose. Here, not in tests/test_simulate.py, to reuse
    this module's plans."""
    plan = plans[name][0]
    r = simulate_plan(plan, db, where=name)
    assert r.failure is None, r.failure.text(r.steps)
    assert set(r.final) == set(plan["parts"])
    for part, dev in r.final.items():
        assert not dev.beyond(r.thresholds), part


def test_same_task_and_seed_same_plan(db, plans):
    again = planner.plan(db, load_task(TASKS / "box.toml"), Options(seed=0)).document
    assert again["steps"] == plans["box"][0]["steps"]


def test_a_grid_fixture_of_pegs_is_planned_around_the_plate_in_place(assembly_db, tmp_path):
    """bench/scale_tasks.grid_task (the scale bench's family that check-plan verifies):
    a fixture plate wider than the jaw lies at the assembly's spot, two pegs go into
    its holes; the plate never moves, the plan passes check-plan, and the same query
    gives the same plan. (Two pegs: check-plan's decomposition of a wider plate takes
    minutes the first time.)"""
    task = load_task(grid_task(tmp_path, 2))
    build_for_task(assembly_db, task)
    plan = planner.plan(assembly_db, task, Options(seed=0)).document
    assert plan["status"] == "found", plan["search"]["causes"]
    assert plan["search"]["chosen"]["in_place"] == ["plate"]
    assert sorted(_sequence(plan)) == ["peg1", "peg2"]  # what moves
    assert all(s.get("part") != "plate" for s in plan["steps"])  # never grasped
    released = [s["part"] for s in plan["steps"] if s["type"] == "release"]
    assert sorted(set(released)) == ["peg1", "peg2"]
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    again = planner.plan(assembly_db, task, Options(seed=0)).document
    assert again["steps"] == plan["steps"]


def test_the_levels_but_the_last_have_a_budget_of_part_plans():
    """planner.assembly.sequence.level_budget: SEQUENCE_LEVEL_PLANS per part at the levels
    before the last, none at the last or without widening; ``capped`` also honours
    Options.max_candidates."""
    problem = SimpleNamespace(order=["a", "b", "c"])
    for level, per in enumerate(tol.SEQUENCE_LEVEL_PLANS):
        ctx = SimpleNamespace(options=Options(level=level))
        assert level_budget(ctx, problem) == per * 3
        assert not capped(ctx, [per * 3 - 1], per * 3) and capped(ctx, [per * 3], per * 3)
    last = SimpleNamespace(options=Options(level=tol.WIDEN_LEVELS - 1))
    assert level_budget(last, problem) is None and not capped(last, [10**6], None)
    assert level_budget(SimpleNamespace(options=Options(widen=False)), problem) is None
    assert capped(SimpleNamespace(options=Options(max_candidates=2)), [2], None)


def test_an_unreachable_assembly_is_infeasible_with_reasons(db):
    text = (TASKS / "box.toml").read_text().replace("at = [0.5, 0.0]", "at = [1.4, 0.0]")
    text = text.replace("center = [0.5, 0.0]", "center = [1.0, 0.0]")
    text = text.replace("size   = [1.0, 1.2]", "size   = [2.0, 1.2]")
    import tomllib

    task = parse_task(tomllib.loads(text), base_dir=TASKS, source="far")
    plan = planner.plan(db, task, Options(seed=0)).document
    assert plan["format"] == "graspdb-plan/2" and plan["status"] == "infeasible"
    assert "steps" not in plan
    assert plan["search"]["complete"] is True  # out of reach at every yaw of the last level
    whys = [c["outcome"] for c in plan["search"]["candidates"]]
    assert any("within the arm's reach" in w for w in whys), whys
    causes = {c["cause"] for c in plan["search"]["causes"]}
    assert "no collision-free, reachable grasp at its goal" in causes


def test_locked_parts_are_infeasible_naming_what_blocks_them(tmp_path):
    """Two rings hung in each other: built, then planned: infeasible, every stance's
    removals say which part blocks which direction."""
    from assets.parts.make_parts import square_ring

    square_ring().export(tmp_path / "ring.stl")
    (tmp_path / "rings.toml").write_text(
        'format = "graspdb-task/2"\n[table]\nheight = 0.0\ncenter = [0.5, 0.0]\n'
        "size = [1.0, 1.2]\n"
        '[parts.one]\nmesh = "ring.stl"\ninitial = { xyz = [0.4, -0.25, 0.0], rpy = [0, 0, 0] }\n'
        "assembled = { xyz = [0, 0, 0], rpy = [0, 0, 0] }\n"
        '[parts.two]\nmesh = "ring.stl"\ninitial = { xyz = [0.45, 0.25, 0.0], rpy = [0, 0, 0] }\n'
        "assembled = { xyz = [0, 0, 0.0105], rpy = [0, 0, 1.5707963267948966] }\n"
        "[assembly]\nat = [0.5, 0.0]\n"
    )
    db = tmp_path / "r.sqlite"
    res = CliRunner().invoke(
        cli, ["build", "--task", str(tmp_path / "rings.toml"), "--db", str(db)]
    )
    assert res.exit_code == 0, res.output
    assert "a disassembly sequence in 0" in res.output and "no sequence:" in res.output
    assert "cannot be removed: every one of" in res.output
    out = tmp_path / "plan.json"
    res = CliRunner().invoke(
        cli, ["plan", str(tmp_path / "rings.toml"), "--db", str(db), "--out", str(out)]
    )
    assert res.exit_code == 1, res.output
    assert res.output.startswith("infeasible")
    plan = json.loads(out.read_text())
    assert plan["format"] == "graspdb-plan/2" and plan["status"] == "infeasible"
    assert plan["search"]["complete"] is True  # exit 1: locked in every stance, shown
    causes = {c["cause"] for c in plan["search"]["causes"]}
    assert "no disassembly sequence in this stance" in causes
    blocked = [c["outcome"] for c in plan["search"]["candidates"] if c["stage"] == "offline"]
    assert any(re.search(r"one cannot be removed: .*by two", w) for w in blocked), blocked
    assert any(re.search(r"two cannot be removed: .*by one", w) for w in blocked), blocked
    rep = run_check_plan(plan, tmp_path, require_timed=False)
    assert rep["exit"] == 0, rep  # a valid infeasible plan


def test_a_graph_that_is_not_built_names_the_command(tmp_path, db):
    import shutil

    from tests.conftest import TEST_DB

    path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, path)  # has block, not the stack's graph
    with Database(path) as demo, pytest.raises(NotFoundError) as err:
        planner.plan(demo, load_task(TASKS / "stack.toml"), Options(seed=0))
    assert "disassembly graph of this assembly (block+block+block)" in str(err.value)
    assert err.value.command == ["build", "--task", str(TASKS / "stack.toml")]


def test_plan_cli_writes_a_format_2_plan(assembly_db_path, tmp_path):
    out = tmp_path / "plan.json"
    res = CliRunner().invoke(
        cli, ["plan", str(TASKS / "box.toml"), "--db", str(assembly_db_path), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert "found" in res.output and "sequence box -> block -> lid" in res.output
    assert json.loads(out.read_text())["format"] == "graspdb-plan/2"
