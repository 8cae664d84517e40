"""The online planner end to end: every plan called found passes ../shared/tools/check-plan."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import planner
from cli.main import cli
from graspdb import tolerances as tol
from graspdb.errors import NotFoundError
from graspdb.parts.task import load_task, parse_task, pose_spec
from graspdb.store import Database, get_part, read_placements
from graspdb.transforms import rot_z as Rz
from graspdb.transforms import translation as Txyz
from planner import Options
from planner.sim.replay import simulate_plan
from tests.conftest import TASKS, TEST_DB, run_check_plan

pytestmark = pytest.mark.slow  # plans both robots' tasks end to end, each checked by check-plan


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("planner") / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    database = Database(path)
    yield database
    database.close()


@pytest.fixture(scope="module")
def plans(db, tmp_path_factory):
    """The bundled tasks planned once for the module."""
    out = {}
    for name in ("paper", "regrasp", "unreachable", "paper_gen3", "regrasp_gen3"):
        # the Gen3 regrasp takes ~4 s unloaded but once ran out of the default 60 s on a
        # saturated machine: a longer limit, so the test asks for the plan, not the load
        opts = Options(seed=0, time_limit=240.0 if name == "regrasp_gen3" else tol.PLAN_TIME_LIMIT)
        out[name] = planner.plan(db, load_task(TASKS / f"{name}.toml"), opts).document
    return out


def _check(plan, tmp_path):
    """A found plan passes the checker, every move timed (--require-timed)."""
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    return rep


def _grasps(plan, part):
    return [s for s in plan["steps"] if s["type"] == "grasp" and s["part"] == part]


def test_paper_task_found_and_valid(plans, tmp_path):
    plan = plans["paper"]
    assert plan["status"] == "found"
    rep = _check(plan, tmp_path)
    assert plan["base_part"] in ("A", "B")
    s = plan["search"]
    assert s["chosen"]["label"] and s["graphs"] and s["seconds"]["total"] > 0
    labels = {st["label"] for st in plan["steps"] if st["type"] == "move"}
    assert {"transit", "approach", "transfer", "retreat", "insert"} <= labels
    # Timed: search.execution is the moves' total duration, as the checker adds it up.
    moves = [st for st in plan["steps"] if st["type"] == "move"]
    ex = s["execution"]
    total = sum((len(m["trajectory"]["positions"]) - 1) * m["trajectory"]["dt"] for m in moves)
    assert ex["dt"] == 0.01 and ex["duration_s"] == pytest.approx(total, abs=1e-6)
    assert rep["stats"]["duration_s"] == pytest.approx(total, abs=2e-3)
    assert rep["stats"]["timed_moves"] == f"{len(moves)}/{len(moves)}"
    # Every part ends at its final pose through a release; B's final is A's * relative.
    fa, fb = (np.array(plan["parts"][n]["final"]) for n in ("A", "B"))
    rel = load_task(TASKS / "paper.toml").relative
    assert np.allclose(fa @ rel, fb, atol=1e-9)


def test_regrasp_task_puts_the_peg_down_at_least_once(plans, tmp_path):
    plan = plans["regrasp"]
    assert plan["status"] == "found"
    _check(plan, tmp_path)
    assert len(_grasps(plan, "B")) >= 2  # at least one intermediate placement of the peg
    assert plan["search"]["regrasps"]["B"] >= 1


@pytest.mark.parametrize("name", ["paper_gen3", "regrasp_gen3"])
def test_gen3_tasks_found_and_valid(plans, tmp_path, name):
    """The second robot, from data: the Kinova Gen3 plans with the Robotiq 2F-85's grasps,
    its continuous joints as plain angles, the knuckle joint as the plan's finger value."""
    plan = plans[name]
    assert plan["status"] == "found", plan["search"]["candidates"]
    rep = _check(plan, tmp_path)
    assert any("velocity only" in w for w in rep["warnings"])  # Kinova publishes no acc/jerk
    robot = plan["robot"]
    assert robot["model"] == "gen3_robotiq_2f85" and robot["ee_link"] == "end_effector_link"
    assert robot["finger_joints"] == ["robotiq_85_left_knuckle_joint"]
    steps = plan["steps"]
    moves = [s for s in steps if s["type"] == "move"]
    assert all(0.0 <= s["finger"] <= 0.8 for s in steps if "finger" in s)
    # the 2F-85 closes as its knuckle joint grows: a grasp's value exceeds the approach's
    for i, st in enumerate(steps):
        if st["type"] == "grasp":
            assert st["finger"] > steps[i - 1]["finger"]
        if st["type"] == "release":
            assert st["finger"] < steps[i - 1]["finger"]
    # within the URDF's limits where it gives them, and inside two turns elsewhere
    q = np.vstack([np.array(m["path"]) for m in moves])
    assert (np.abs(q[:, [1, 3, 5]]) <= [2.24, 2.57, 2.09]).all()
    assert (np.abs(q) <= 2 * np.pi + 1e-9).all()
    ex = plan["search"]["execution"]
    assert ex["duration_s"] > 0 and rep["stats"]["timed_moves"] == f"{len(moves)}/{len(moves)}"


def test_gen3_regrasp_task_puts_a_part_down(plans):
    regrasps = plans["regrasp_gen3"]["search"]["regrasps"]
    assert regrasps["B"] >= 1  # the block lying on its side is grasped again


@pytest.mark.parametrize("name", ["paper_gen3", "regrasp_gen3"])
def test_gen3_plans_work_in_simulation(db, plans, name):
    """The Gen3 plans (checked by check-plan in test_gen3_tasks_found_and_valid) replayed
    in MuJoCo (planner/sim/): the 2F-85 squeezing with its 235 N through its linkage's
    joint equalities holds each part through its transfers, and every part ends within
    2 mm and 2 degrees of its final pose. Here, not in tests/test_simulate.py, to reuse
    this module's plans: a Gen3 plan and its check cost more than a test may."""
    plan = plans[name]
    assert plan["status"] == "found", plan["search"]["candidates"]
    r = simulate_plan(plan, db, where=name)
    assert r.failure is None, r.failure.text(r.steps)
    assert r.robot == "gen3_robotiq_2f85" and all(s.forces.samples for s in r.steps if s.held)
    for part, dev in r.final.items():
        assert not dev.beyond(r.thresholds), part


def test_unreachable_task_is_infeasible_with_reasons(plans, tmp_path):
    plan = plans["unreachable"]
    assert plan["status"] == "infeasible"
    assert plan["search"]["complete"] is True  # beyond the reach at every goal yaw: shown
    assert "steps" not in plan
    cands = plan["search"]["candidates"]
    assert cands and all(c["outcome"] for c in cands)
    assert any("IK-feasible" in c["outcome"] or "reach" in c["outcome"] for c in cands)
    rep = run_check_plan(plan, tmp_path)
    assert rep["exit"] == 0  # a well-formed infeasible plan


def test_moves_along_waypoints_do_not_stop_at_each(plans):
    """Straight moves (IK waypoints) and RRT paths are passed through, not stopped at:
    much faster than stopping at every waypoint, and close to the time-optimal bound."""
    from planner.robot.arm import Robot
    from planner.robot.robots import robot_spec
    from planner.timing.profile import lower_bound
    from planner.timing.timeplan import robot_limits
    from planner.timing.trajectory import time_path

    lim = robot_limits(Robot(robot_spec("panda")))
    plan = plans["paper"]
    assert plan["search"]["execution"]["stops"] == 0
    ours = base = bound = 0.0
    for st in plan["steps"]:
        if st["type"] != "move":
            continue
        P = np.array(st["path"])
        d = (len(st["trajectory"]["positions"]) - 1) * 0.01
        ours, bound = ours + d, bound + lower_bound(P, lim)
        base += time_path(P, lim, 0.01, stop_all=True).duration
        if len(P) > 5:  # a straight move's chain of IK waypoints
            assert d < 0.5 * time_path(P, lim, 0.01, stop_all=True).duration
    assert bound <= ours <= 1.3 * bound and ours < 0.7 * base


def test_plan_with_another_dt_is_valid_and_bad_dt_is_refused(db, tmp_path):
    from graspdb.errors import PlanningError

    task = load_task(TASKS / "paper.toml")
    plan = planner.plan(db, task, Options(seed=0, dt=0.004)).document
    assert plan["search"]["execution"]["dt"] == 0.004
    assert all(st["trajectory"]["dt"] == 0.004 for st in plan["steps"] if st["type"] == "move")
    _check(plan, tmp_path)
    for bad in (0.0, -0.01, 0.051, float("nan")):
        with pytest.raises(PlanningError, match="dt must be in"):
            planner.plan(db, task, Options(seed=0, dt=bad))


def test_same_task_and_seed_same_plan(db, plans):
    again = planner.plan(db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
    assert again["steps"] == plans["paper"]["steps"]
    assert again["base_part"] == plans["paper"]["base_part"]


def _random_task(db, rng, task: str = "paper.toml") -> dict:
    """The paper task with both parts at random stable placements, yaws and positions."""
    with open(TASKS / task, "rb") as f:
        import tomllib

        data = tomllib.load(f)
    with db.session() as s:
        pls = {n: read_placements(s, get_part(s, n).id).part_in_table for n in ("l_block", "block")}
    spots = []
    for key, name in (("A", "l_block"), ("B", "block")):
        while True:
            xy = rng.uniform([0.3, -0.4], [0.65, 0.4])
            far = all(np.linalg.norm(xy - o) > 0.15 for o in spots + [np.array([0.5, 0.0])])
            if far:
                break
        spots.append(xy)
        k = int(rng.integers(len(pls[name])))
        T = Txyz(xy[0], xy[1], 0.0) @ Rz(float(rng.uniform(-math.pi, math.pi))) @ pls[name][k]
        data["parts"][key]["initial"] = pose_spec(T)
        data["parts"][key]["mesh"] = str(TASKS / data["parts"][key]["mesh"])
    return data


def test_random_initial_poses_of_the_paper_task(db, tmp_path):
    rng = np.random.default_rng(2026)
    found = 0
    for k in range(10):
        data = _random_task(db, rng)
        task = parse_task(data, base_dir=TASKS, source=f"random-{k}")
        plan = planner.plan(db, task, Options(seed=k, time_limit=30)).document
        if plan["status"] == "found":
            found += 1
            _check(plan, tmp_path)
        else:
            assert plan["search"]["candidates"]
    # Random placements include awkward ones; most must still be planned.
    assert found >= 8


def test_random_initial_poses_of_the_gen3_paper_task(db, tmp_path):
    """The same for the Gen3 and its 2F-85 (fewer: each plan takes longer to check)."""
    rng = np.random.default_rng(2027)
    found = 0
    for k in range(6):
        data = _random_task(db, rng, "paper_gen3.toml")
        task = parse_task(data, base_dir=TASKS, source=f"random-gen3-{k}")
        plan = planner.plan(db, task, Options(seed=k, time_limit=60)).document
        if plan["status"] == "found":
            found += 1
            _check(plan, tmp_path)
        else:
            assert plan["search"]["candidates"]
    assert found >= 4


def test_missing_part_names_the_build_command(tmp_path):
    db = tmp_path / "one.sqlite"
    res = CliRunner().invoke(cli, ["build", str(TASKS / "../parts/block.stl"), "--db", str(db)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["plan", str(TASKS / "paper.toml"), "--db", str(db)])
    assert res.exit_code == 2
    assert "is not in the database" in res.output and "graspdb build --task" in res.output
    assert f"--db {db}" in res.output and "(or plan with --build)" in res.output
    # The library says what is missing and which command builds it; the CLI words it.
    task = load_task(TASKS / "paper.toml")
    with Database(db) as d, pytest.raises(NotFoundError, match="is not in the database") as exc:
        planner.plan(d, task)
    assert exc.value.command == ["build", "--task", task.source]


def test_gen3_task_against_a_panda_only_database_names_the_build(tmp_path):
    """The parts are stored with the Franka Hand's grasps only: the Gen3 needs the
    2F-85's, and the error says which command builds them (exit 2, one line)."""
    db = tmp_path / "panda.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(TASKS / "paper.toml"), "--db", str(db)])
    assert res.exit_code == 0, res.output
    gen3 = TASKS / "paper_gen3.toml"
    res = CliRunner().invoke(cli, ["plan", str(gen3), "--db", str(db)])
    assert res.exit_code == 2
    line = res.output.strip()
    assert len(line.splitlines()) == 1
    assert "'robotiq_2f85'" in line and "no grasps for it" in line and "'panda_hand'" in line
    assert f"graspdb build --task {gen3} --db {db}" in line
    task = load_task(gen3)
    with Database(db) as d, pytest.raises(NotFoundError) as exc:
        planner.plan(d, task)
    assert exc.value.command == ["build", "--task", task.source]
    # and that command makes the task plannable, the Panda's grasps kept
    res = CliRunner().invoke(cli, ["build", "--task", str(gen3), "--db", str(db)])
    assert res.exit_code == 0 and "for robotiq_2f85" in res.output, res.output
    with Database(db) as d:
        assert planner.plan(d, task, Options(seed=0)).document["status"] == "found"
        assert (
            planner.plan(d, load_task(TASKS / "paper.toml"), Options(seed=0)).document["status"]
            == "found"
        )


def test_plan_cli_with_build_writes_a_valid_plan(tmp_path):
    db, out = tmp_path / "fresh.sqlite", tmp_path / "plan.json"
    res = CliRunner().invoke(
        cli,
        [
            "plan",
            str(TASKS / "paper.toml"),
            "--db",
            str(db),
            "--build",
            "--out",
            str(out),
            "--seed",
            "0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert res.output.startswith("found in ") and "regrasps" in res.output
    assert "tried online" in res.output and "execution: " in res.output
    plan = json.loads(out.read_text())
    _check(out, tmp_path)
    res = CliRunner().invoke(cli, ["plan", str(TASKS / "paper.toml"), "--db", str(db), "--json"])
    assert json.loads(res.output)["steps"] == plan["steps"]


def test_infeasible_plan_exit_status_and_summary(tmp_path):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    res = CliRunner().invoke(cli, ["plan", str(TASKS / "unreachable.toml"), "--db", str(db)])
    assert res.exit_code == 1  # shown: search.complete (3 would be "not found within limits")
    assert res.output.startswith("infeasible") and "candidate" in res.output


def test_rebuilt_parts_are_not_served_from_a_stale_cache(tmp_path):
    """A long-running process keeps what it read; a rebuild with other parameters must
    be seen by the next query (new build keys), not served from the cache."""
    from graspdb.build.builder import build_task
    from graspdb.build.partrows import BuildParams
    from graspdb.grippers.gripper import panda_hand

    db_path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db_path)
    task = load_task(TASKS / "paper.toml")
    with Database(db_path) as db:
        first = planner.plan(db, task, Options(seed=0)).document
        build_task(db, task, BuildParams(seed=5), gripper=panda_hand(), force=True)
        second = planner.plan(db, task, Options(seed=0)).document
    assert first["status"] == second["status"] == "found"
    g1 = [s["ee_in_part"] for s in first["steps"] if s["type"] == "grasp"]
    g2 = [s["ee_in_part"] for s in second["steps"] if s["type"] == "grasp"]
    assert g1 != g2  # seed 5's grasps, not seed 0's from the cache
    _check(second, tmp_path)


@pytest.mark.parametrize("dt", ["0", "0.06", "-1", "nan", "1e-7"])
def test_plan_cli_refuses_a_bad_dt_in_one_line(tmp_path, dt):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    out = tmp_path / "plan.json"
    res = CliRunner().invoke(
        cli, ["plan", str(TASKS / "paper.toml"), "--db", str(db), "--dt", dt, "--out", str(out)]
    )
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "dt must be in " in lines[0] and "0.05]" in lines[0], res.output
    assert not out.exists()


def test_a_part_no_grasp_can_reach_is_named_with_the_cause_first(tmp_path):
    """The block boxed in (a lid and four walls 1 mm off its faces): infeasible, and the
    cause is said per part first, before the candidates."""
    text = (TASKS / "paper.toml").read_text().replace('"../parts/', f'"{TASKS.parent}/parts/')
    x, y = 0.45, 0.25  # the block's initial xy: 55 x 40 x 40 mm
    walls = [
        ([0.075, 0.06, 0.01], [x, y, 0.046]),  # the lid, 1 mm above its top
        ([0.01, 0.06, 0.04], [x - 0.0335, y, 0.02]),
        ([0.01, 0.06, 0.04], [x + 0.0335, y, 0.02]),
        ([0.075, 0.01, 0.04], [x, y - 0.026, 0.02]),
        ([0.075, 0.01, 0.04], [x, y + 0.026, 0.02]),
    ]
    for size, xyz in walls:
        text += f"\n[[obstacles]]\nsize = {size}\npose = {{ xyz = {xyz}, rpy = [0.0, 0.0, 0.0] }}\n"
    path = tmp_path / "caged.toml"
    path.write_text(text)
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    res = CliRunner().invoke(cli, ["plan", str(path), "--db", str(db)])
    assert res.exit_code == 1, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("infeasible") and lines[1] == "causes:"
    assert "B: no collision-free, reachable grasp at its initial pose" in lines[2]
    assert "even with the other parts out of the way" in res.output
    # exit 1: shown (the hand collides with the walls wherever a grasp puts it), not 3


def test_the_online_path_imports_no_mesh_or_scipy_stack(tmp_path):
    """`graspdb plan` reads meshes and pieces from the database: planning a task needs
    neither trimesh nor scipy (together about half a second of imports)."""
    import subprocess
    import sys

    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    code = (
        "import sys\n"
        "from graspdb.store import Database\n"
        "from graspdb.parts.task import load_task\n"
        "import planner\n"
        "from planner import Options\n"
        f"with Database({str(db)!r}) as d:\n"
        f"    task = load_task({str(TASKS / 'paper.toml')!r})\n"
        "    plan = planner.plan(d, task, Options(seed=0)).document\n"
        "bad = [m for m in ('trimesh', 'scipy', 'coacd', 'manifold3d') if m in sys.modules]\n"
        "print(plan['status'], ','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["found"]
