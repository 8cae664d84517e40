"""graspdb simulate: the physics replay's model, measures, report and command line.

The paper task's plan (the Panda) is planned once, checked with check-plan and replayed;
the replay must measure what the plan does (time, finger forces, parts left alone) and
must say no where physics does (a part too heavy for the grip slips out).
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

import planner
from assets.random_tasks import random_tasks
from graspdb import tolerances as tol
from graspdb.parts.part import load_part
from graspdb.parts.task import load_task, parse_task
from graspdb.store import Database
from planner import Options
from planner.robot.build import build_for_task
from planner.robot.robots import robot_spec
from planner.sim.replay import SimulationError, simulate_plan
from planner.sim.report import Failure, Thresholds
from planner.sim.robot_model import servo_gains
from tests.buildkit import box_stl
from tests.conftest import ROOT, TASKS, TEST_DB, run_check_plan

pytestmark = pytest.mark.slow  # MuJoCo replays of real plans


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """(database path, the paper task's found plan, checked by check-plan)."""
    tmp = tmp_path_factory.mktemp("simulate")
    path = tmp / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    with Database(path) as db:
        doc = planner.plan(db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
    assert doc["status"] == "found"
    rep = run_check_plan(doc, tmp, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], rep
    return path, doc


@pytest.fixture(scope="module")
def paper_report(paper):
    path, doc = paper
    with Database(path) as db:
        return simulate_plan(doc, db, where="paper")


def test_gripper_force_and_servo_gains_come_from_the_data_files():
    spec = robot_spec("panda")
    g = servo_gains("panda", spec.urdf, spec.arm_joints, spec.gripper)
    assert g.grip_force == 70.0 and g.kp.shape == (7,) and (g.effort > 0).all()
    spec = robot_spec("gen3_robotiq_2f85")
    g = servo_gains("gen3_robotiq_2f85", spec.urdf, spec.arm_joints, spec.gripper)
    assert g.grip_force == 235.0 and g.effort.tolist() == [39, 39, 39, 39, 9, 9, 9]


def test_replay_follows_the_plan_in_time_and_records_every_step(paper, paper_report):
    _, doc = paper
    r = paper_report
    assert len(r.steps) == len(doc["steps"])
    for st, rec in zip(doc["steps"], r.steps, strict=True):
        assert rec.type == st["type"]
        if st["type"] == "move":
            tr = st["trajectory"]
            duration = (len(tr["positions"]) - 1) * tr["dt"]
            assert rec.t1 - rec.t0 == pytest.approx(duration, abs=r.timestep)
            assert (rec.held is not None) == (st.get("holding") is not None)
        else:  # the fingers take time to close and open
            assert rec.t1 - rec.t0 >= 0.2
    moves = sum(
        (len(s["trajectory"]["positions"]) - 1) * s["trajectory"]["dt"]
        for s in doc["steps"]
        if s["type"] == "move"
    )
    assert r.sim_seconds > moves
    assert r.wall_seconds > 0 and r.realtime_factor == pytest.approx(r.sim_seconds / r.wall_seconds)


def test_the_paper_plan_works_in_simulation(paper_report):
    """Every part ends within 2 mm / 2 deg of its final pose, none slipped in the hand or
    moved while unheld by more (the plan was checked by check-plan in the fixture)."""
    r = paper_report
    assert r.failure is None, r.failure.text(r.steps)
    for name, dev in r.final.items():
        assert dev.pos < 0.002 and dev.ang < math.radians(2), name
    # grip creep (MuJoCo's velocity-level friction on a turning hand, graspdb/tolerances.py
    # SIM_TIMESTEP) kept small: 0.62 mm in the L block's transfer when it took 0.5 ms steps
    assert all(s.slip.pos < 0.0004 for s in r.steps if s.held), [s.slip for s in r.steps]


def test_parts_left_alone_stay_put(paper_report):
    """Before anything touches them the parts rest where the task put them (settling on
    the soft contacts moves them by micrometres)."""
    first = paper_report.steps[0]
    assert first.type == "move" and first.held is None
    for name, dev in first.unheld.items():
        assert dev.pos < 1e-4 and dev.ang < 1e-3, name


def test_fingers_press_with_the_grip_force_while_carrying(paper_report):
    held = [s for s in paper_report.steps if s.held and s.label == "lift"]
    assert held
    for s in held:
        d = s.forces.to_dict()
        assert d["samples"] > 10
        for side in ("p0", "p1"):  # 70 N continuous (panda_hand.toml), each pad
            assert d[side]["mean_n"] == pytest.approx(70.0, rel=0.1)


def test_report_json_names_its_verdict_and_first_failure(paper_report):
    d = paper_report.to_dict()
    assert d["format"] == "graspdb-sim/1" and d["works"] == (d["failure"] is None)
    assert set(d["final"]) == {"A", "B"} and d["sim_seconds"] > 0 and d["realtime_factor"] > 0
    assert d["cpu_realtime_factor"] > 0 and d["cpu_seconds"] > 0
    # the fine step while holding, the coarser one while nothing is held (tolerances.py)
    assert d["timestep_s"] == pytest.approx(tol.SIM_TIMESTEP)
    assert d["timestep_free_s"] == pytest.approx(tol.SIM_TIMESTEP_FREE)
    assert d["timestep_grip_s"] == pytest.approx(tol.SIM_TIMESTEP_GRIP)
    transfers = [s for s in d["steps"] if s.get("label") == "transfer"]
    assert transfers and all("finger_forces" in s for s in transfers)
    if d["failure"]:
        f = d["failure"]
        assert 0 <= f["step"] < len(d["steps"]) and f["part"] in ("A", "B")
        assert f"part {f['part']}" in f["text"] and f"step {f['step']}" in f["text"]


def test_a_part_too_heavy_for_the_grip_slips_out(paper):
    """The plan is geometry: check-plan passes it whatever the part weighs. At 2e5 kg/m^3
    the first part picked weighs ~22 kg, more than 2 x 0.5 x 70 N of friction holds."""
    path, doc = paper
    heavy = copy.deepcopy(doc)
    first = next(s["part"] for s in doc["steps"] if s["type"] == "grasp")
    heavy["task"]["parts"][first]["density"] = 2e5
    lift = next(i for i, s in enumerate(doc["steps"]) if s.get("holding") == first)
    th = Thresholds(0.005, math.radians(5))  # wide enough for the light part's own replay
    with Database(path) as db:
        light = simulate_plan(doc, db, thresholds=th)
        r = simulate_plan(heavy, db, thresholds=th)
    assert light.steps[lift].slip.pos < 0.002
    assert r.parts[first]["mass_kg"] > 15
    assert r.failure is not None and r.failure.kind == Failure.SLIP
    assert r.failure.part == first and r.failure.step == lift
    assert r.steps[lift].slip.pos > 0.01


def _plan_checked(db, task, check_plan) -> dict:
    doc = planner.plan(db, task, Options(seed=0)).document
    assert doc["status"] == "found"
    rep = check_plan(doc)
    assert rep["exit"] == 0 and rep["valid"], rep
    return doc


@pytest.mark.parametrize("name", ["wall", "cereal", "random"])
def test_bundled_and_random_tasks_work_in_simulation(paper, tmp_path, check_plan, name):
    """Plans that check-plan accepts and that physics should carry out: a bundled task
    (seed 0) or a random stable-pose variant of the paper task (assets/random_tasks.py,
    seed 0). bench/bench_simulate.py replays all of them (the cup's plan alone takes
    longer than a test may) and reports the rate."""
    path, _ = paper
    db_path = tmp_path / "db.sqlite"
    shutil.copy(path, db_path)
    with Database(db_path) as db:
        if name == "random":
            data = random_tasks(db, "paper", 1, 0)[0]
            task = parse_task(data, TASKS, "paper_random")
        else:
            task = load_task(TASKS / f"{name}.toml")
            build_for_task(db, task)
        doc = _plan_checked(db, task, check_plan)
        r = simulate_plan(doc, db, where=name)
    assert r.failure is None, r.failure.text(r.steps)
    for part, dev in r.final.items():
        assert not dev.beyond(r.thresholds), part


def _slowed(doc: dict, part: str, label: str, k: float) -> dict:
    """The plan with ``part``'s ``label`` move k times slower (its samples k dt apart)."""
    out = copy.deepcopy(doc)
    for st in out["steps"]:
        if st.get("holding") == part and st.get("label") == label:
            st["trajectory"]["dt"] *= k
    return out


def test_a_heavy_part_held_off_its_centre_slips_when_carried_fast(paper):
    """The first part raised to 40 000 kg/m^3 (4.5 kg) and held where the plan holds
    it, off its centre of mass: the grip holds it at rest (the lift) but not through
    the transfer at the plan's speed, where the hand turns at about 2.7 rad/s; carried
    three times slower, the same grasp holds it. check-plan passed the plan (fixture):
    it is geometry and does not see the mass."""
    path, doc = paper
    first = next(s["part"] for s in doc["steps"] if s["type"] == "grasp")
    heavy = copy.deepcopy(doc)
    heavy["task"]["parts"][first]["density"] = 4e4
    lift, transfer = (
        next(i for i, s in enumerate(doc["steps"]) if s.get("holding") == first and s["label"] == k)
        for k in ("lift", "transfer")
    )
    with Database(path) as db:
        fast = simulate_plan(heavy, db)
        slow = simulate_plan(_slowed(heavy, first, "transfer", 3.0), db)
    th = fast.thresholds
    assert fast.parts[first]["mass_kg"] > 4
    assert not fast.steps[lift].slip.beyond(th)  # held at rest
    assert fast.failure is not None and fast.failure.kind == Failure.SLIP
    assert fast.failure.part == first and fast.failure.step == transfer
    assert not slow.steps[transfer].slip.beyond(th), slow.steps[transfer].slip


def test_not_a_timed_found_plan_is_refused(paper):
    path, doc = paper
    untimed = copy.deepcopy(doc)
    for st in untimed["steps"]:
        st.pop("trajectory", None)
    with Database(path) as db, pytest.raises(SimulationError, match="no trajectory"):
        simulate_plan(untimed, db)
    threaded = copy.deepcopy(doc)
    threaded["task"]["parts"]["B"]["screw"] = {"axis": [0, 0, 1], "pitch": 0.004, "turns": 2}
    with Database(path) as db, pytest.raises(SimulationError, match="threaded"):
        simulate_plan(threaded, db)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "cli", "simulate", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize("case", ["infeasible", "untimed", "robot", "part", "density", "json"])
def test_bad_input_one_line_exit_2(paper, tmp_path, case):
    path, doc = paper
    bad = copy.deepcopy(doc)
    if case == "infeasible":
        bad["status"] = "infeasible"
    elif case == "untimed":
        del bad["steps"][0]["trajectory"]
    elif case == "robot":
        bad["robot"]["model"] = "ur5"
    elif case == "part":
        bad["parts"]["A"]["sha256"] = "0" * 64
    elif case == "density":
        bad["task"]["parts"]["A"]["density"] = -1
    plan = tmp_path / "bad.json"
    plan.write_text("{not json" if case == "json" else json.dumps(bad))
    proc = _cli(plan, "--db", path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in proc.stderr
    want = {
        "infeasible": "infeasible",
        "untimed": "no trajectory",
        "robot": "ur5",
        "part": "not in the database",
        "density": "density",
        "json": "not JSON",
    }[case]
    assert want in lines[0]


def test_cli_exit_status_is_the_verdict(paper, tmp_path):
    path, doc = paper
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(doc))
    out = tmp_path / "report.json"
    proc = _cli(plan, "--db", path, "--out", out, "--realtime-factor", "1", "--seed", "3")
    rep = json.loads(out.read_text())
    assert proc.returncode == (0 if rep["works"] else 1), proc.stderr
    assert proc.stdout.startswith(rep["verdict"]) and rep["seed"] == 3
    assert rep["target_realtime_factor"] == 1.0 and isinstance(rep["meets_target"], bool)
    if not rep["works"]:
        assert f"step {rep['failure']['step']}" in proc.stdout


def test_an_insertion_at_zero_clearance_jams(paper, tmp_path, check_plan):
    """A 22 mm square peg into the socket's 22 mm hole: geometry allows it (touching is
    not penetrating, check-plan passes the plan), physics does not: the peg jams at the
    hole's edge, and the hand slides down it."""
    path, _ = paper
    db_path = tmp_path / "jam.sqlite"
    shutil.copy(path, db_path)
    shutil.copy(ROOT / "assets" / "parts" / "socket.stl", tmp_path / "socket.stl")
    box_stl(tmp_path / "peg22.stl", [0.022, 0.022, 0.1])
    task = tmp_path / "jam.toml"
    task.write_text(
        'format = "graspdb-task/1"\n[robot]\nmodel = "panda"\n'
        "[table]\nheight = 0.0\ncenter = [0.5, 0.0]\nsize = [1.0, 1.2]\n"
        '[parts.A]\nmesh = "socket.stl"\ninitial = { xyz = [0.45, -0.25, 0.0], rpy = [0, 0, 0] }\n'
        '[parts.B]\nmesh = "peg22.stl"\ninitial = { xyz = [0.45, 0.25, 0.0], rpy = [0, 0, 0] }\n'
        "[assembly]\nrelative = { xyz = [0, 0, 0], rpy = [0, 0, 0] }\nat = [0.5, 0.0]\n"
    )
    with Database(db_path) as db:
        build_for_task(db, load_task(task))
        doc = planner.plan(db, load_task(task), Options(seed=0)).document
        assert doc["status"] == "found"
        rep = check_plan(doc)
        assert rep["exit"] == 0 and rep["valid"], rep
        r = simulate_plan(doc, db)
    assert r.failure is not None and r.failure.part == "B"
    assert doc["steps"][r.failure.step].get("label") == "insert"
    assert r.failure.deviation.pos > 0.005


def _fingers_left_at_contact(doc: dict) -> tuple[dict, int]:
    """The plan with its last release opening the fingers only to the grasp's value (the
    pads still touching the part) and every step after it keeping them there; and the
    index of the retreat after that release."""
    out = copy.deepcopy(doc)
    steps = out["steps"]
    rel = max(i for i, s in enumerate(steps) if s["type"] == "release")
    grasp = max(i for i, s in enumerate(steps[:rel]) if s["type"] == "grasp")
    for st in steps[rel:]:
        st["finger"] = steps[grasp]["finger"]
    retreat = next(i for i, s in enumerate(steps) if i > rel and s.get("label") == "retreat")
    return out, retreat


EDGE_MARGIN = 0.0012  # [m] the released part's centre of mass inside the table's edge


def _table_edge_at(doc: dict, part: str, margin: float) -> tuple[dict, float]:
    """The plan with its table's +x edge moved to ``margin`` beyond ``part``'s centre of
    mass at its final pose (the table shrunk there, nothing else changed), and that
    edge's x [m]."""
    out = copy.deepcopy(doc)
    final = np.array(doc["parts"][part]["final"])
    com = final[:3, :3] @ load_part(doc["task"]["parts"][part]["mesh"]).com + final[:3, 3]
    table = out["task"]["table"]
    lo, hi = table["center"][0] - table["size"][0] / 2, float(com[0]) + margin
    table["center"][0], table["size"][0] = (lo + hi) / 2, hi - lo
    return out, hi


def test_a_light_part_dragged_by_the_retreat_is_caught(paper, tmp_path, check_plan):
    """A placement stable for check-plan with a margin of about 1 mm, which the retreat
    drags the part off. The paper's block set beside the L's end, its 0.5 mm clearance
    kept (relative x 38.8 mm, not 8 mm): planned, the block's final pose stands on the
    table alone; the plan's table is then cut at +x 1.2 mm beyond the block's centre of
    mass (a margin check-plan's resting rule, >= 1 mm, accepts), the last release edited to leave
    the pads touching the block (a release may leave the fingers where they are, and
    touching is not penetrating: check-plan accepts both plans). With the block made
    light (100 kg/m^3), the retreat's pads drag it over the edge; the plan as planned,
    whose fingers open before the retreat, leaves it where it was released."""
    path, _ = paper
    db_path = tmp_path / "edge.sqlite"
    shutil.copy(path, db_path)
    for mesh in ("l_block.stl", "block.stl"):
        shutil.copy(ROOT / "assets" / "parts" / mesh, tmp_path / mesh)
    task = tmp_path / "edge.toml"
    task.write_text(
        (TASKS / "paper.toml")
        .read_text()
        .replace("../parts/", "")
        .replace("xyz = [0.008, 0.0, 0.0205]", "xyz = [0.0388, 0.0, 0.0205]")
    )
    with Database(db_path) as db:
        build_for_task(db, load_task(task))
        doc = planner.plan(db, load_task(task), Options(seed=0)).document
        assert doc["status"] == "found"
        part = doc["steps"][max(i for i, s in enumerate(doc["steps"]) if s["type"] == "release")]
        part = part["part"]
        final = np.array(doc["parts"][part]["final"])
        v = load_part(doc["task"]["parts"][part]["mesh"]).vertices @ final[:3, :3].T + final[:3, 3]
        assert abs(v[:, 2].min()) < 1e-6  # it stands on the table, beside the other part
        edged, edge = _table_edge_at(doc, part, EDGE_MARGIN)
        assert v[:, 0].max() > edge + 0.02  # over the edge by more than 2 cm
        edited, retreat = _fingers_left_at_contact(edged)
        for d in (edged, edited):
            rep = check_plan(d)
            assert rep["exit"] == 0 and rep["valid"], rep
        light, dragged = copy.deepcopy(edged), copy.deepcopy(edited)
        for d in (light, dragged):
            d["task"]["parts"][part]["density"] = 100.0
        opened = simulate_plan(light, db, where="light")
        r = simulate_plan(dragged, db, where="dragged")
    assert opened.failure is None, opened.failure.text(opened.steps)
    assert r.failure is not None and r.failure.kind == Failure.MOVED
    assert r.failure.part == part and r.failure.step == retreat
    assert r.failure.deviation.pos > 0.01
    assert f"step {retreat}" in r.failure.text(r.steps) and f"part {part}" in r.failure.text(
        r.steps
    )
