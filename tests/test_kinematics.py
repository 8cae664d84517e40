"""planner.robot.kinematics and IK.local_many against pinocchio; the wrist test against is_valid."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from planner.robot.arm import Robot
from planner.robot.kinematics import Chain, jlog3, jlog6, log3, log6
from planner.robot.robots import robot_spec
from planner.world.collision import World
from planner.world.ik import IK


@pytest.fixture(scope="module")
def robot():
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.05, 0.02]
    return Robot(robot_spec("panda"), T)


def test_chain_matches_pinocchio(robot):
    chain = Chain(robot.model, robot.ee_frame)
    rng = np.random.default_rng(0)
    Q = robot.random_q(rng, 50)
    R, p, J = chain.fk_jacobian(Q)
    aligned = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for i, q in enumerate(Q):
        pin.computeJointJacobians(robot.model, robot.data, q)
        M = pin.updateFramePlacement(robot.model, robot.data, robot.ee_frame)
        Jp = pin.getFrameJacobian(robot.model, robot.data, robot.ee_frame, aligned)
        assert np.abs(R[i] - M.rotation).max() < 1e-12
        assert np.abs(p[i] - M.translation).max() < 1e-12
        assert np.abs(J[i] - Jp).max() < 1e-12


def _rotations(rng, n):
    """Random rotation vectors of every size: tiny, ordinary, and within 1e-9 of pi."""
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    near_pi = np.pi - np.array([1e-3, 1e-6, 1e-9])
    angles = np.concatenate([[0.0, 1e-9, 1e-6, 5e-4, 2e-3], rng.uniform(0, np.pi, n - 8), near_pi])
    return w * angles[:, None]


def test_log_and_its_jacobians_match_pinocchio():
    rng = np.random.default_rng(1)
    W = _rotations(rng, 60)
    R = np.array([pin.exp3(w) for w in W])
    p = rng.normal(size=(60, 3))
    L3, J3 = log3(R), jlog3(np.array([pin.log3(r) for r in R]))
    L6, J6 = log6(R, p), jlog6(R, p)
    for i in range(60):
        M = pin.SE3(R[i], p[i])
        assert np.abs(L3[i] - pin.log3(R[i])).max() < 1e-7
        assert np.abs(J3[i] - pin.Jlog3(R[i])).max() < 1e-6
        assert np.abs(L6[i] - pin.log6(M).vector).max() < 1e-7
        if np.linalg.norm(W[i]) < np.pi - 1e-4:  # Jlog6 is singular at pi
            assert np.abs(J6[i] - pin.Jlog6(M)).max() < 1e-6


def test_local_many_runs_the_descent_of_local_row_by_row(robot):
    ik = IK(robot)
    rng = np.random.default_rng(2)
    targets = np.array([robot.fk(q) for q in robot.random_q(rng, 40)])
    seeds = robot.random_q(rng, 40)
    Q, ok = ik.local_many(targets, seeds)
    for T, s, q, k in zip(targets, seeds, Q, ok, strict=True):
        q1, k1 = ik.local(T, s)
        assert k1 == k and np.abs(q1 - q).max() < 1e-8
    assert 0 < ok.sum() < 40  # random seeds: some converge, some stall


def test_wrist_in_table_means_no_valid_configuration(robot):
    """Whenever the test says the wrist is in the table, is_valid refuses the
    configuration (the test is only ever a shortcut)."""
    world = World(robot, np.array([0.5, 0.0]), np.array([1.2, 1.2]), 0.0)
    rng = np.random.default_rng(3)
    f = robot.finger_range[1]
    Q = robot.random_q(rng, 600)
    H = np.array([robot.fk(q) for q in Q])
    hit = world.wrist_in_table(H)
    assert hit.any() and not hit.all()
    for q in Q[hit]:
        assert not world.is_valid(q, f, 0.0)
    # with a margin it flags more (never fewer)
    assert (world.wrist_in_table(H, margin=0.01) >= hit).all()
