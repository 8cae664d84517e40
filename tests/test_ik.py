"""planner.world.ik: success rate on reachable targets, accuracy, determinism, collision-aware
IK."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.errors import PlanningError
from graspdb.tolerances import IK_POS_TOL, IK_ROT_TOL
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world.collision import World
from planner.world.ik import IK


@pytest.fixture(scope="module")
def robot():
    T = np.eye(4)
    T[:3, 3] = [0.2, 0.1, 0.05]  # a moved base: targets are world poses
    return Robot(robot_spec("panda"), T)


@pytest.fixture(scope="module")
def ik(robot):
    return IK(robot)


def _pose_error(A, B):
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2
    return np.linalg.norm(A[:3, 3] - B[:3, 3]), np.arccos(np.clip(c, -1, 1))


def test_success_rate_on_fk_targets(robot, ik):
    rng = np.random.default_rng(2024)
    Q = robot.random_q(rng, 300)
    ok = 0
    for i, q in enumerate(Q):
        T = robot.fk(q)
        s = ik.solve(T, rng=i)
        if s is None:
            continue
        dp, dr = _pose_error(robot.fk(s), T)
        assert dp <= IK_POS_TOL + 1e-12 and dr <= IK_ROT_TOL + 1e-9
        assert robot.within_limits(s)
        ok += 1
    assert ok / len(Q) >= 0.99


def test_deterministic_for_the_same_seed(robot, ik):
    rng = np.random.default_rng(5)
    for q in robot.random_q(rng, 10):
        T = robot.fk(q)
        a = ik.solve(T, seed=robot.home, rng=3)
        b = ik.solve(T, seed=robot.home, rng=3)
        assert (a is None and b is None) or np.array_equal(a, b)


def test_prefers_the_solution_near_the_seed(robot, ik):
    rng = np.random.default_rng(8)
    for q in robot.random_q(rng, 10):
        s = ik.solve(robot.fk(q), seed=q + 0.01)
        assert s is not None and np.abs(s - q).max() < 0.05


def test_tcp_frame_and_unreachable_target(robot):
    ik_tcp = IK(robot, "panda_hand_tcp")
    q = robot.random_q(np.random.default_rng(1))
    T = robot.fk(q, "panda_hand_tcp")
    s = ik_tcp.solve(T)
    assert s is not None
    dp, dr = ik_tcp.error(s, T)
    assert dp <= IK_POS_TOL and dr <= IK_ROT_TOL
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]
    assert ik_tcp.solve(far, restarts=3) is None
    with pytest.raises(PlanningError, match="4, 4"):
        ik_tcp.solve(np.eye(3))


def test_collision_free_solutions_only(robot, ik):
    # a target right above the table with the hand pointing down: many arm postures
    world = World(robot, [0.7, 0.1], [1.0, 1.2], 0.05, [])
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = [0.7, 0.1, 0.05 + 0.13]
    obstacle = np.eye(4)
    obstacle[:3, 3] = [0.45, 0.1, 0.45]
    blocked = World(robot, [0.7, 0.1], [1.0, 1.2], 0.05, [(np.array([0.1, 0.1, 0.1]), obstacle)])
    for w in (world, blocked):
        s = ik.solve(T, world=w, finger=0.04, margin=0.01, rng=0)
        assert s is not None
        assert w.is_valid(s, 0.04, 0.01)
        dp, dr = ik.error(s, T)
        assert dp <= IK_POS_TOL and dr <= IK_ROT_TOL


def test_gen3_ik_reaches_fk_targets_and_unwraps_towards_the_seed():
    """Continuous joints: IK from random restarts answers with the angles nearest the
    seed (the same arm pose, not a full turn away)."""
    gen3 = Robot(robot_spec("gen3_robotiq_2f85"))
    ik = IK(gen3)
    rng = np.random.default_rng(3)
    ok = 0
    for k in range(40):
        q_true = gen3.random_q(rng)
        T = gen3.fk(q_true)
        seed = gen3.unwrap(q_true + rng.normal(0, 0.8, 7), gen3.home)
        q = ik.solve(T, seed=seed, rng=k)
        if q is None:
            continue
        ok += 1
        dp, dr = ik.error(q, T)
        assert dp <= 1e-4 and dr <= 1e-3
        c = gen3.continuous
        assert (np.abs(q[c] - seed[c]) <= np.pi + 1e-6).all()
        assert gen3.within_limits(q)
    assert ok >= 36
