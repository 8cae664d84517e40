"""planner.assembly.screw_steps end to end: threaded parts with real helical threads
(assets.threads, generated per test: right- and left-handed, 2 and 3 turns, into a plain
bore or a threaded nut) are carried to their thread's start and turned in along their
helix with regrasps between turns; every plan passes check-plan --require-timed, every
configuration the bolt passes below its thread's start is on its helix, and the regrasps
are reported. Must fail: a bolt pushed straight in and a plan whose task names the wrong
hand (check-plan collisions), a wrong hand and a depth below the thread's overlap
(infeasible, the cause naming the thread)."""

from __future__ import annotations

import copy
import json
import math
import shutil

import numpy as np
import pytest

import planner
from assets.make_screwdata import screw_tasks
from assets.screw_tasks import bolt_task
from graspdb.errors import TaskError
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.arm import Robot
from planner.robot.build import build_for_task
from planner.robot.robots import robot_spec
from planner.timing.dense import stop_bound
from planner.timing.timeplan import robot_limits
from planner.world.ik import IK
from tests.conftest import TASKS, TEST_DB, run_check_plan

pytestmark = pytest.mark.slow  # plans of threaded parts (their builds: from SCREW_DB)

# The threaded parts take 10-30 min to build here: the tests start from the committed
# database that assets.make_screwdata builds (the demo database plus these tasks), and
# still call the builder, which rebuilds whatever is not current in it.
SCREW_DB = TEST_DB.with_name("screw.sqlite")

FOUND = ("bundled", "block_left_3", "nut_right_2")
# a screw move's timed duration against its bound (tests/test_screw_timing.py: 1.04-1.14
# measured on the bolts and the table)
SCREW_TIME_RATIO = 1.2


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("screw")
    path = tmp / "screw.sqlite"
    shutil.copy(SCREW_DB, path)
    tasks = screw_tasks(tmp / "parts")
    tasks["bundled"] = tasks.pop("bolt")
    with Database(path) as db:
        for name, t in tasks.items():
            if name != "table":  # built (and checked current) by its own test
                build_for_task(db, load_task(t))
    return path, tasks


@pytest.fixture(scope="module")
def plans(built):
    path, tasks = built
    with Database(path) as db:
        return {
            n: planner.plan(db, load_task(t), Options(seed=0, time_limit=120)).document
            for n, t in tasks.items()
            if n in FOUND or n == "nut_wrong_hand"
        }


def _helix_poses(plan: dict, part: str, of: str = "path"):
    """The part's world poses at every configuration check-plan checks of the moves
    holding it (densified at 0.01 rad), with the move's label: [(label, (n, 4, 4))].
    of : "path" (the waypoints) or "trajectory" (the timed samples)."""
    base = np.asarray(plan["robot"]["base"], dtype=float)
    robot = Robot(robot_spec(plan["robot"]["model"]), base)
    out, E = [], None
    for st in plan["steps"]:
        if st["type"] == "grasp":
            E = np.asarray(st["ee_in_part"]) if st["part"] == part else None
        elif st["type"] == "release":
            E = None
        elif st["type"] == "move" and E is not None:
            P = np.asarray(st["path"] if of == "path" else st["trajectory"]["positions"])
            Q = [P[0]]
            for a, b in zip(P[:-1], P[1:], strict=True):
                n = max(1, math.ceil(np.abs(b - a).max() / 0.01 - 1e-9))
                Q += [a + (b - a) * k / n for k in range(1, n + 1)]
            inv = np.linalg.inv(E)
            out.append((st["label"], np.stack([robot.fk(q) @ inv for q in Q])))
    return out


def _screw(plan: dict, part: str):
    from graspdb.parts.screw import parse_screw

    return parse_screw(plan["task"]["parts"][part]["screw"], part)


@pytest.mark.parametrize("name", FOUND)
def test_threaded_bolt_is_turned_in_and_valid(plans, name, tmp_path):
    plan = plans[name]
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))[:2000]
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    sc = _screw(plan, "bolt")
    home = np.asarray(plan["parts"]["bolt"]["final"])
    inv_home = np.linalg.inv(home)
    moves = _helix_poses(plan, "bolt")
    labels = [lab for lab, _ in moves]
    assert "screw" in labels
    slack = 1e-3 / sc.pitch
    for label, P in moves:
        G = inv_home @ P
        s = sc.param(G)
        on = sc.on(G)
        # below the thread's start the bolt is only ever on its helix, in screw moves
        inside = (s < sc.turns - slack) & (np.linalg.norm(G[:, :2, 3], axis=1) < 0.01)
        assert on[inside].all(), label
        if label == "screw":  # its first: where the insertion left it, at the start
            assert on[1:].all() and (on[0] or abs(s[0] - sc.turns) <= slack)
        else:
            assert not inside.any(), label
    # the screw moves take it from the thread's start to seated, turning the thread's way
    screws = [P for lab, P in moves if lab == "screw"]
    s0 = sc.param(inv_home @ screws[0][0])[0]
    s1 = sc.param(inv_home @ screws[-1][-1])[0]
    assert s0 == pytest.approx(sc.turns, abs=slack) and s1 == pytest.approx(0.0, abs=1e-6)
    for P in screws:
        G = inv_home @ P
        yaw = np.unwrap(np.arctan2(G[:, 1, 0], G[:, 0, 0]))
        assert np.sign(yaw[-1] - yaw[0]) == -sc.hand.sign  # in: s falls, theta = sign 2 pi s
    # their timed trajectories too, at every sample and between samples (as check-plan
    # checks them), and each within SCREW_TIME_RATIO of its time-optimal bound resting at
    # the path's sharp corners (planner.timing.dense)
    timed = [P for lab, P in _helix_poses(plan, "bolt", "trajectory") if lab == "screw"]
    assert len(timed) == len(screws)
    for P in timed:
        assert sc.on(inv_home @ P[1:]).all()
    lim = robot_limits(Robot(robot_spec(plan["robot"]["model"])))
    for st in (st for st in plan["steps"] if st.get("label") == "screw"):
        duration = (len(st["trajectory"]["positions"]) - 1) * st["trajectory"]["dt"]
        assert duration <= SCREW_TIME_RATIO * stop_bound(np.asarray(st["path"]), lim)
    # the regrasps reported are the releases between turns
    info = plan["search"]["screw"]["bolt"]
    assert info["grasps"] == len(screws) and info["regrasps"] == len(screws) - 1
    assert info["hand"] == str(sc.hand) and info["turns"] == sc.turns
    spans = [(h["s_from"], h["s_to"]) for h in info["holds"]]
    assert spans[0][0] == pytest.approx(sc.turns) and spans[-1][1] == 0.0
    assert all(a[1] == b[0] for a, b in zip(spans[:-1], spans[1:], strict=True))
    # the Panda's last joint spans 0.94 of a turn (the others add a little): 2 turns
    # or more take more than one hold
    assert info["regrasps"] >= 1


def test_three_turns_need_at_least_three_regrasps(plans):
    info = plans["block_left_3"]["search"]["screw"]["bolt"]
    assert info["hand"] == "left" and info["turns"] == 3.0
    assert info["regrasps"] >= 3


def _cause_text(plan: dict) -> str:
    return json.dumps(plan["search"].get("candidates", [])) + json.dumps(
        plan["search"].get("causes", [])
    )


def test_wrong_hand_is_infeasible_naming_the_thread(plans):
    """A left-handed key on a right-handed nut's thread: the helix sweep refuses the
    unscrewing, so no sequence exists; the cause names the bolt's thread."""
    plan = plans["nut_wrong_hand"]
    assert plan["status"] == "infeasible"
    text = _cause_text(plan)
    assert "thread of bolt" in text and "helix" in text, text[:2000]


def test_depth_below_the_overlap_is_refused_naming_the_thread(built, tmp_path):
    """A depth (0.5 mm) below the crests' overlap with the bore (1 mm): the build refuses
    the task (bad input), naming the thread; nothing is planned."""
    path, _ = built
    task = bolt_task(tmp_path, turns=2.0, hand="right", depth=0.0005)
    with Database(path) as db, pytest.raises(TaskError, match="thread of bolt overlaps block"):
        build_for_task(db, load_task(task))


def _straight_push(plan: dict) -> dict:
    """The plan up to the bolt's arrival at its thread's start, then pushed straight down
    to its final pose (no turn: its crests through the bore), released, done."""
    out = copy.deepcopy(plan)
    steps = out["steps"]
    k = next(i for i, s in enumerate(steps) if s.get("label") == "screw")
    grasp = next(s for s in reversed(steps[:k]) if s["type"] == "grasp")
    steps = steps[:k]
    E = np.asarray(grasp["ee_in_part"])
    robot = Robot(robot_spec(plan["robot"]["model"]), np.asarray(plan["robot"]["base"]))
    ik = IK(robot, pos_tol=1e-6, rot_tol=1e-4)
    q = np.asarray(steps[-1]["path"][-1])
    start = robot.fk(q) @ np.linalg.inv(E)  # the bolt at its thread's start
    final = np.asarray(plan["parts"]["bolt"]["final"])
    path = [q]
    for t in np.linspace(0.0, 1.0, 161)[1:]:
        T = start.copy()
        T[:3, 3] = (1 - t) * start[:3, 3] + t * final[:3, 3]
        q, ok = ik.local(T @ E, q)
        assert ok
        path.append(q)
    P = np.asarray(path)
    steps.append(dict(type="move", label="insert", holding="bolt", finger=grasp["finger"],
                      path=P.tolist(), trajectory=dict(dt=0.05, positions=P.tolist())))  # fmt: skip
    steps.append(dict(type="release", part="bolt", finger=0.04))
    out["steps"] = steps
    return out


def test_bolt_pushed_straight_in_collides(plans, tmp_path):
    rep = run_check_plan(_straight_push(plans["bundled"]), tmp_path, require_timed=False)
    assert rep["exit"] == 1
    hits = [v for v in rep["violations"] if v["rule"] == "collision"]
    assert any({v.get("a"), v.get("b")} == {"part bolt", "part block"} for v in hits), hits[:5]


def test_plan_for_the_other_hand_collides(plans, tmp_path):
    """The same turning steps under a task that says the thread is left-handed: the
    bolt is off that helix, so its crests' overlap with the bore is a collision."""
    plan = copy.deepcopy(plans["bundled"])
    plan["task"]["parts"]["bolt"]["screw"]["hand"] = "left"
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 1
    hits = [v for v in rep["violations"] if v["rule"] == "collision"]
    assert any({v.get("a"), v.get("b")} == {"part bolt", "part block"} for v in hits), hits[:5]


def test_bundled_table_is_what_the_generator_writes(tmp_path):
    from assets.screw_tasks import table_task

    path = table_task(tmp_path, parts=tmp_path / "parts", name="table.toml")
    text = path.read_text().replace('"parts/', '"../parts/')
    assert text == (TASKS / "table.toml").read_text()
    for mesh in ("leg_right_2.stl", "table_top_right_2.stl"):
        assert (tmp_path / "parts" / mesh).read_bytes() == (
            TASKS.parent / "parts" / mesh
        ).read_bytes()


def test_four_legged_table_is_planned_and_valid(tmp_path_factory, tmp_path):
    """The bundled table: four identical 2-turn legs screwed into a top lying where it is
    assembled; each leg turned in with its regrasps, the plan check-plan valid."""
    path = tmp_path_factory.mktemp("table") / "table.sqlite"
    shutil.copy(SCREW_DB, path)
    with Database(path) as db:
        build_for_task(db, load_task(TASKS / "table.toml"))
        plan = planner.plan(
            db, load_task(TASKS / "table.toml"), Options(seed=0, time_limit=600)
        ).document
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))[:2000]
    assert sorted(plan["search"]["screw"]) == ["leg1", "leg2", "leg3", "leg4"]
    for leg, info in plan["search"]["screw"].items():
        assert info["holds"][0]["s_from"] == 2.0 and info["holds"][-1]["s_to"] == 0.0, leg
        assert info["regrasps"] >= 1, leg
    lim = robot_limits(Robot(robot_spec(plan["robot"]["model"])))
    for st in (st for st in plan["steps"] if st.get("label") == "screw"):
        duration = (len(st["trajectory"]["positions"]) - 1) * st["trajectory"]["dt"]
        assert duration <= SCREW_TIME_RATIO * stop_bound(np.asarray(st["path"]), lim)
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
