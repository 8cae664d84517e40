"""planner.world.motion: RRTConnect paths (checked by ../shared/tools/check-plan), straight
moves."""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from graspdb.errors import MotionError, PlanningError
from graspdb.tolerances import CARTESIAN_STEP, MAX_JOINT_JUMP
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world.collision import World
from planner.world.ik import IK
from planner.world.motion import (
    JointPlanner,
    _motion_order,
    check_path,
    densify,
    first_invalid_segment,
    line_deviation,
    straight,
)

CHECK_PLAN = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check-plan"
TABLE = dict(height=0.0, center=[0.5, 0.0], size=[1.0, 1.2])
WALL = dict(size=[0.3, 0.04, 0.5], xyz=[0.5, 0.0, 0.25])


def _T(xyz, R=None):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = xyz
    return T


DOWN = np.diag([1.0, -1.0, -1.0])  # hand z (approach) pointing down


@pytest.fixture(scope="module")
def robot():
    return Robot(robot_spec("panda"))


@pytest.fixture(scope="module")
def wall_world(robot):
    return World(
        robot,
        TABLE["center"],
        TABLE["size"],
        TABLE["height"],
        [(np.array(WALL["size"]), _T(WALL["xyz"]))],
    )


@pytest.fixture(scope="module")
def ends(robot, wall_world):
    """Start and goal on either side of the wall, hand pointing down."""
    ik = IK(robot)
    qa = ik.solve(_T([0.5, -0.25, 0.15], DOWN), world=wall_world, finger=0.04, margin=0.01)
    qb = ik.solve(_T([0.5, 0.25, 0.15], DOWN), world=wall_world, finger=0.04, margin=0.01)
    assert qa is not None and qb is not None
    return qa, qb


def test_motion_order_is_every_state_once_end_first():
    """The batched motion check's order covers states 1 .. nd of a motion exactly once,
    the end first, then the middle (OMPL's), so an exact answer however it stops."""
    for nd in (1, 2, 3, 7, 64):
        order = _motion_order(nd)
        assert sorted(order.tolist()) == list(range(nd)) and order[0] == nd - 1
        if nd > 2:
            assert order[1] == nd // 2 - 1  # the middle of 1 .. nd-1, as 0-based index


def test_densify_steps_like_the_checker():
    third = np.full(7, 0.1)
    third[0] += 0.035
    P = np.array([np.zeros(7), np.full(7, 0.1), third])
    D = densify(P, 0.01)
    assert np.allclose(D[0], P[0]) and np.allclose(D[-1], P[-1])
    assert np.abs(np.diff(D, axis=0)).max() <= 0.01 + 1e-12
    assert len(D) == 1 + 10 + 4


def test_rrt_path_is_valid_and_deterministic(wall_world, ends):
    qa, qb = ends
    jp = JointPlanner(wall_world)
    P = jp.plan(qa, qb, 0.04, seed=7)
    assert np.array_equal(P[0], qa) and np.array_equal(P[-1], qb)
    assert len(P) >= 3  # the straight segment goes through the wall
    assert check_path(wall_world, P, 0.04)
    assert not check_path(wall_world, np.stack([qa, qb]), 0.04)
    Q = JointPlanner(wall_world).plan(qa, qb, 0.04, seed=7)
    assert np.array_equal(P, Q)


def test_rrt_rejects_colliding_ends(wall_world, ends, robot):
    qa, _ = ends
    ik = IK(robot)
    inside = ik.solve(_T([0.5, 0.0, 0.15], DOWN))  # the hand inside the wall
    assert inside is not None
    with pytest.raises(MotionError, match="goal configuration in collision"):
        JointPlanner(wall_world).plan(qa, inside, 0.04)
    with pytest.raises(MotionError, match="joint limits"):
        JointPlanner(wall_world).plan(qa, robot.upper + 0.1, 0.04)


def test_first_invalid_segment(wall_world, ends):
    qa, qb = ends
    assert first_invalid_segment(wall_world, np.stack([qa, qa, qb]), 0.04) == 1
    assert first_invalid_segment(wall_world, np.stack([qa]), 0.04) is None
    with pytest.raises(PlanningError):
        densify(np.zeros((0, 7)))


def _plan_document(tmp_path: Path, robot: Robot, path: np.ndarray) -> dict:
    """A minimal complete graspdb-plan/1 document: two parts at rest, one transit move."""
    import trimesh

    parts, task_parts = {}, {}
    initial = {"A": [0.85, -0.5, 0.0], "B": [0.85, 0.5, 0.0]}
    for name, size in (("A", [0.04, 0.04, 0.04]), ("B", [0.03, 0.05, 0.04])):
        m = trimesh.creation.box(size)
        m.apply_translation([0, 0, size[2] / 2])
        f = tmp_path / f"{name}.stl"
        m.export(f)
        pose = {"xyz": initial[name], "rpy": [0.0, 0.0, 0.0]}
        task_parts[name] = {"mesh": str(f), "initial": pose}
        T = _T(initial[name]).tolist()
        parts[name] = {
            "mesh": str(f),
            "sha256": hashlib.sha256(f.read_bytes()).hexdigest(),
            "initial": T,
            "final": T,
        }
    rel = np.linalg.inv(_T(initial["A"])) @ _T(initial["B"])  # final B = final A * relative
    task = {
        "format": "graspdb-task/1",
        "robot": {"model": "panda", "base": {"xyz": [0, 0, 0], "rpy": [0, 0, 0]}},
        "table": TABLE,
        "parts": task_parts,
        "assembly": {
            "relative": {"xyz": rel[:3, 3].tolist(), "rpy": [0.0, 0.0, 0.0]},
            "at": initial["A"][:2],
        },
        "obstacles": [{"size": WALL["size"], "pose": {"xyz": WALL["xyz"], "rpy": [0, 0, 0]}}],
    }
    return {
        "format": "graspdb-plan/1",
        "status": "found",
        "task": task,
        "robot": {
            "model": "panda",
            "base": np.eye(4).tolist(),
            "arm_joints": list(robot.spec.arm_joints),
            "ee_link": robot.spec.ee_link,
            "finger_joints": list(robot.spec.finger_joints),
        },
        "parts": parts,
        "base_part": "A",
        "start": path[0].tolist(),
        "steps": [
            {
                "type": "move",
                "label": "transit",
                "holding": None,
                "finger": 0.04,
                "path": path.tolist(),
            }
        ],
        "search": {"note": "tests/test_motion.py"},
    }


def test_rrt_paths_pass_check_plan(tmp_path, robot, wall_world, ends):
    qa, qb = ends
    jp = JointPlanner(wall_world)
    # out and back with different seeds: two independently planned RRTConnect paths
    P1 = jp.plan(qa, qb, 0.04, seed=1)
    P2 = jp.plan(qb, qa, 0.04, seed=2)
    path = np.vstack([P1, P2[1:]])
    doc = _plan_document(tmp_path, robot, path)
    f = tmp_path / "plan.json"
    f.write_text(json.dumps(doc))
    r = subprocess.run(
        [str(CHECK_PLAN), str(f), "--require-found"],
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    # and the checker does see collisions: the straight line through the wall is refused
    doc["steps"][0]["path"] = [qa.tolist(), qb.tolist(), qa.tolist()]
    f.write_text(json.dumps(doc))
    r = subprocess.run([str(CHECK_PLAN), str(f)], capture_output=True, text=True, check=False)
    assert r.returncode == 1 and "obstacle" in r.stdout, r.stdout


def test_straight_move_follows_the_line(robot, wall_world, ends):
    qa, _ = ends
    ik = IK(robot)
    for delta in ([0.0, 0.0, 0.12], [0.05, -0.04, 0.06]):
        P = straight(wall_world, qa, 0.04, np.array(delta), ik=ik)
        p0 = robot.fk(qa)[:3, 3]
        assert np.array_equal(P[0], qa)
        assert len(P) - 1 >= np.linalg.norm(delta) / CARTESIAN_STEP
        assert np.abs(np.diff(P, axis=0)).max() <= MAX_JOINT_JUMP
        assert line_deviation(robot, P, p0, p0 + delta) <= 1e-3
        end = robot.fk(P[-1])
        np.testing.assert_allclose(end[:3, 3], p0 + delta, atol=2e-4)
        np.testing.assert_allclose(end[:3, :3], robot.fk(qa)[:3, :3], atol=2e-3)
        assert check_path(wall_world, P, 0.04)
        assert np.array_equal(P, straight(wall_world, qa, 0.04, np.array(delta), ik=ik))


def test_straight_move_errors(robot, wall_world, ends):
    qa, _ = ends
    with pytest.raises(MotionError, match="collides.*table"):
        straight(wall_world, qa, 0.04, np.array([0.0, 0.0, -0.2]))
    with pytest.raises(MotionError, match="collides.*obstacle 0"):
        straight(wall_world, qa, 0.04, np.array([0.0, 0.2, 0.0]))
    with pytest.raises(MotionError, match="IK does not follow|jumps"):
        straight(wall_world, qa, 0.04, np.array([1.2, 0.0, 0.0]))
    assert issubclass(MotionError, PlanningError)
