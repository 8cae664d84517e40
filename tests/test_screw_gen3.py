"""A threaded bolt turned in by the Kinova Gen3 (its Robotiq 2F-85 from the robot's data):
its last joint is continuous (planned within +-CONTINUOUS_JOINT_RANGE), so the wrist is
wound a whole turn where the insertion leaves it too little room
(``planner.assembly.screw_steps.Screwer._wind``) and the thread goes in with fewer
regrasps than the Panda's, whose last joint spans 0.92 of a turn. The plan passes
check-plan --require-timed and the bolt is on its helix below the thread's start."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import planner
from assets.make_screwdata import GEN3_CASE, more_tasks, screw_tasks
from graspdb import tolerances as tol
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.build import build_for_task
from tests.test_screw_steps import SCREW_DB, _helix_poses, _screw

pytestmark = pytest.mark.slow  # plans of threaded parts (their builds: from SCREW_DB)


def assert_screwed_in(plan: dict, part: str) -> dict:
    """The plan's screw moves take ``part`` from its thread's start to s = 0, turning the
    thread's way, and below the start it is only ever on its helix, in screw moves (as
    tests/test_screw_steps.py checks the Panda's); its search.screw report, checked
    against those moves."""
    sc = _screw(plan, part)
    inv_home = np.linalg.inv(np.asarray(plan["parts"][part]["final"]))
    moves = _helix_poses(plan, part)
    slack = 1e-3 / sc.pitch
    for label, P in moves:
        G = inv_home @ P
        s, on = sc.param(G), sc.on(G)
        inside = (s < sc.turns - slack) & (np.linalg.norm(G[:, :2, 3], axis=1) < 0.01)
        assert on[inside].all(), (part, label)
        if label == "screw":
            assert on[1:].all() and (on[0] or abs(s[0] - sc.turns) <= slack), part
        else:
            assert not inside.any(), (part, label)
    screws = [P for lab, P in moves if lab == "screw"]
    assert screws, part
    assert sc.param(inv_home @ screws[0][0])[0] == pytest.approx(sc.turns, abs=slack)
    # seated: s = 0 to the IK's tolerance (the format reads s from the axial offset)
    seated = tol.SCREW_IK_POS_TOL / sc.pitch
    assert sc.param(inv_home @ screws[-1][-1])[0] == pytest.approx(0.0, abs=seated), part
    for P in screws:
        G = inv_home @ P
        yaw = np.unwrap(np.arctan2(G[:, 1, 0], G[:, 0, 0]))
        assert np.sign(yaw[-1] - yaw[0]) == -sc.hand.sign, part
    info = plan["search"]["screw"][part]
    assert info["grasps"] == len(screws) and info["regrasps"] == len(screws) - 1, part
    spans = [(h["s_from"], h["s_to"]) for h in info["holds"]]
    assert spans[0][0] == pytest.approx(sc.turns) and spans[-1][1] == 0.0, part
    assert all(a[1] == b[0] for a, b in zip(spans[:-1], spans[1:], strict=True)), part
    return info


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """The Gen3's plan of its bolt and the Panda's of the same bolt (same thread, turns
    and block), both built on a copy of SCREW_DB (the builder rebuilds what is stale)."""
    tmp = tmp_path_factory.mktemp("gen3")
    path = tmp / "screw.sqlite"
    shutil.copy(SCREW_DB, path)
    tasks = screw_tasks(tmp / "parts") | more_tasks(tmp / "parts")
    out = {}
    with Database(path) as db:
        for robot, name in (("gen3", GEN3_CASE), ("panda", "block_right_2")):
            task = load_task(tasks[name])
            build_for_task(db, task)
            out[robot] = planner.plan(db, task, Options(seed=0, time_limit=300)).document
    return out


def test_gen3_bolt_is_turned_in_and_valid(plans, check_plan):
    plan = plans["gen3"]
    assert plan["robot"]["model"] == "gen3_robotiq_2f85"
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))[:2000]
    rep = check_plan(plan, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    assert_screwed_in(plan, "bolt")


def test_gen3_needs_fewer_regrasps_than_the_panda(plans, check_plan):
    """The same thread (2 turns, hand, block): the Panda's wrist turns at most 0.92 of a
    turn a grasp, the Gen3's continuous one up to two turns (its planning range,
    +-CONTINUOUS_JOINT_RANGE), wound to the end it starts from before the turn."""
    gen3, panda = plans["gen3"], plans["panda"]
    assert panda["status"] == "found", json.dumps(panda["search"].get("causes"))[:2000]
    rep = check_plan(panda, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    g, p = gen3["search"]["screw"]["bolt"], panda["search"]["screw"]["bolt"]
    assert g["turns"] == p["turns"] and g["hand"] == p["hand"]
    assert g["regrasps"] < p["regrasps"], (g, p)
    # its other joints allow it here: the whole thread in one grasp (seeds 0-5 all do)
    assert g["regrasps"] == 0 and g["holds"][0]["s_from"] - g["holds"][0]["s_to"] == 2.0, g
