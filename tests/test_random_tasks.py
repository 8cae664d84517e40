"""Randomised tasks (assets/random_tasks.py): each bundled pair in random stable initial
poses at a random spot, seed 1. Each pair's found count is the measured one (`FOUND`),
every found plan is valid (check-plan, timed), and every other answer is a complete
proof naming its cause, and every found plan is replayed in MuJoCo (planner/sim/); the
bench (bench/bench_random.py) does 20 a pair, bench/bench_simulate.py replays 20."""

from __future__ import annotations

import shutil

import pytest

import planner
from assets.random_tasks import PAIRS, TASKS, random_tasks
from graspdb.parts.task import load_task, parse_task, resting_error
from graspdb.store import Database
from planner import Options
from planner.robot.build import build_for_task
from planner.sim.replay import simulate_plan
from tests.conftest import TEST_DB, run_check_plan

pytestmark = pytest.mark.slow  # plans random tasks, each checked by check-plan


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("random") / "random.sqlite"
    shutil.copy(TEST_DB, path)
    database = Database(path)
    for name in PAIRS:
        build_for_task(database, load_task(TASKS / f"{name}.toml"))  # the committed ones: unchanged
    yield database
    database.close()


def test_random_tasks_are_deterministic_and_rest_on_the_table(db):
    a, b = random_tasks(db, "paper", 3, 1), random_tasks(db, "paper", 3, 1)
    assert a == b and a != random_tasks(db, "paper", 3, 2)
    for data in a:
        task = parse_task(data, base_dir=TASKS)
        for tp in task.parts:
            from graspdb.parts.part import load_part

            part = load_part(tp.mesh)
            assert resting_error(part.vertices, part.com, tp.initial, task.table) is None


# Per pair, the found count with seed 1, 2 tasks a pair (measured 2026-12-22: 10 of 12).
# The cereal box's two random poses lie flat, 135 x 190 mm across, wider than the
# Franka Hand's 80 mm jaw both ways: shown infeasible (complete) at the initial pose.
FOUND = {"paper": 2, "regrasp": 2, "cup": 2, "wall": 2, "slider": 2, "cereal": 0}
NO_GRASP = "no collision-free, reachable grasp at its initial pose"


@pytest.fixture(scope="module")
def planned(db):
    """pair -> its random tasks' plans (seed 1)."""
    out = {}
    for name in PAIRS:
        tasks = enumerate(random_tasks(db, name, 2, 1))
        parsed = [parse_task(d, base_dir=TASKS, source=f"{name}_{i}") for i, d in tasks]
        out[name] = [planner.plan(db, t, Options(seed=1)).document for t in parsed]
    return out


@pytest.mark.slow
def test_random_tasks_are_found_at_the_measured_rate(planned):
    found = {n: sum(p["status"] == "found" for p in plans) for n, plans in planned.items()}
    assert found == FOUND
    for name, plans in planned.items():
        for p in plans:
            if p["status"] == "found":
                continue
            # never a cap or a time limit: an answer that is not a plan is a proof here
            assert p["search"]["complete"] is True, (name, p["search"]["causes"])
            assert NO_GRASP in {c["cause"] for c in p["search"]["causes"]}, name


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in PAIRS if FOUND[n]])
def test_random_tasks_found_are_valid(planned, tmp_path, name):
    for i, plan in enumerate(planned[name]):
        if plan["status"] == "found":
            rep = run_check_plan(plan, tmp_path)
            assert rep["exit"] == 0 and rep["valid"], (name, i, rep.get("violations"))


# The found random plans (seed 1) that check-plan accepts but that fail in the physics
# replay, each classified (measured 2026-12-22: 10 of 10 work, none). wall_1 failed
# until the planner required the hand to clear the other parts by 1 mm where a part is
# assembled (INSERT_HAND_CLEARANCE): its grasp had the fingers 0.47 mm above the socket,
# and the block crept 1.1 mm in the hand (with the grasp now chosen: 0.17 mm).
SIM_FAILS: dict[tuple[str, int], tuple[str, str]] = {}


def test_random_tasks_found_work_in_simulation(planned, db):
    """Every found random plan (each checked by check-plan in
    test_random_tasks_found_are_valid, not again here: that costs more than the replay)
    replayed in MuJoCo: each works (every part within 2 mm / 2 deg of its final pose, none slipped
    in the hand or moved while unheld beyond that) except the classified ones in
    SIM_FAILS, which must fail as classified (a fix shows up here as a change)."""
    works, fails = [], {}
    for name, plans in planned.items():
        for i, plan in enumerate(plans):
            if plan["status"] != "found":
                continue
            r = simulate_plan(plan, db, where=f"{name}_{i}")
            if r.failure is None:
                for part, dev in r.final.items():
                    assert not dev.beyond(r.thresholds), (name, i, part)
                works.append((name, i))
            else:
                label = plan["steps"][r.failure.step].get("label")
                fails[(name, i)] = (r.failure.part, label, r.failure.text(r.steps))
    assert len(works) + len(fails) == sum(FOUND.values())  # every found plan replayed
    assert {k: v[:2] for k, v in fails.items()} == SIM_FAILS, fails
