"""A plate with threaded studs (assets.screw_tasks.stud_plate_task): identical studs, each a
real helical thread under a grip collar, screwed one after the other into the plain bores
of a plate lying where it is assembled, planned for the Panda as one sequence. Every stud
is turned in all the way (s = 0) along its helix, with its regrasps reported, and the plan
passes check-plan --require-timed."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

import planner
from assets.make_screwdata import MORE_CASES, more_tasks
from assets.screw_tasks import stud_plate_task
from graspdb import tolerances as tol
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.arm import Robot
from planner.robot.build import build_for_task
from planner.robot.robots import robot_spec
from tests.test_screw_gen3 import assert_screwed_in
from tests.test_screw_steps import SCREW_DB, _screw

pytestmark = pytest.mark.slow  # plans of threaded parts (their builds: from SCREW_DB)

PLATES = [n for n in MORE_CASES if n.startswith("plate_")]


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plate")
    path = tmp / "screw.sqlite"
    shutil.copy(SCREW_DB, path)
    tasks = more_tasks(tmp / "parts")
    out = {}
    with Database(path) as db:
        for name in PLATES:
            task = load_task(tasks[name])
            build_for_task(db, task)
            out[name] = planner.plan(db, task, Options(seed=0, time_limit=300)).document
    return out


@pytest.mark.parametrize("name", PLATES)
def test_studs_are_turned_in_all_the_way(plans, name, check_plan):
    plan = plans[name]
    studs = MORE_CASES[name][1]["studs"]
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))[:2000]
    rep = check_plan(plan, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    names = [f"stud{k + 1}" for k in range(studs)]
    assert sorted(plan["search"]["screw"]) == names
    # one sequence: the plate lies where it is assembled, every stud is carried to it
    assert {s["part"] for s in plan["steps"] if s["type"] == "grasp"} == set(names)
    for stud in names:
        info = assert_screwed_in(plan, stud)
        assert info["holds"][-1]["s_to"] == 0.0
        # seated: its final pose is its assembled one, s = 0 on its helix
        sc = _screw(plan, stud)
        final = np.asarray(plan["parts"][stud]["final"])
        last = _last_pose(plan, stud)
        seated = tol.SCREW_IK_POS_TOL / sc.pitch
        assert sc.param(np.linalg.inv(final) @ last[None])[0] == pytest.approx(0.0, abs=seated)
        # the Panda's last joint spans 0.92 of a turn: 1.5 turns take a regrasp at least
        assert info["regrasps"] >= 1 and info["regrasps"] == info["grasps"] - 1
        assert info["regrasps_per_turn"] == pytest.approx(info["regrasps"] / info["turns"], 1e-3)


def _last_pose(plan: dict, part: str) -> np.ndarray:
    """The part's world pose where the plan last releases it (its grasp's hand pose at
    the release's configuration)."""
    robot = Robot(robot_spec(plan["robot"]["model"]), np.asarray(plan["robot"]["base"]))
    E, q, pose = None, None, None
    for st in plan["steps"]:
        if st["type"] == "grasp":
            E = np.asarray(st["ee_in_part"]) if st["part"] == part else None
        elif st["type"] == "move":
            q = np.asarray(st["path"][-1])
        elif st["type"] == "release" and E is not None:
            pose, E = robot.fk(q) @ np.linalg.inv(E), None
    assert pose is not None, part
    return pose


@pytest.mark.parametrize("studs", [2, 4])
def test_stud_plate_task_is_a_threaded_task(tmp_path, studs):
    """The generator's task: a plate and ``studs`` identical studs, each with its screw
    key, at distinct bores of the plate; watertight meshes; other counts refused."""
    task = load_task(stud_plate_task(tmp_path, studs=studs, turns=1.5))
    names = [f"stud{k + 1}" for k in range(studs)]
    assert sorted(task.screws) == names
    assert len({task.part(n).mesh for n in names}) == 1  # identical studs
    xs = {round(float(task.assembled[n][0, 3]), 6) for n in names}
    assert len(xs) == studs
    for p in {task.part(n).mesh for n in [*names, "plate"]}:
        mesh = trimesh.load(p)
        assert mesh.is_watertight and mesh.volume > 0
    for bad in (1, 5):
        with pytest.raises(ValueError, match="studs must be 2-4"):
            stud_plate_task(tmp_path, studs=bad)
