"""planner.robot.arm: the Panda spec, FK against the independent checker's URDF kinematics."""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from graspdb.errors import PlanningError
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec

CHECK_PLAN_PY = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_plan.py"


def _load_check_plan():
    spec = importlib.util.spec_from_file_location("check_plan_for_tests", CHECK_PLAN_PY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cp():
    return _load_check_plan()


@pytest.fixture(scope="module")
def base():
    T = np.eye(4)
    c, s = np.cos(0.4), np.sin(0.4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [0.1, -0.2, 0.05]
    return T


@pytest.fixture(scope="module")
def robot(base):
    return Robot(robot_spec("panda"), base)


def test_panda_spec_files_and_dimensions(robot):
    spec = robot.spec
    assert Path(spec.urdf).is_file() and Path(spec.srdf).is_file()
    assert robot.n == 7
    assert robot.full_model.nq == 9
    np.testing.assert_allclose(robot.home, [0, -0.785, 0, -2.356, 0, 1.571, 0.785])
    assert robot.within_limits(robot.home)
    assert (robot.lower < robot.upper).all()
    assert robot.root_link == "panda_link0"
    assert set(robot.finger_links) == {"panda_leftfinger", "panda_rightfinger"}
    assert frozenset(("panda_hand", "panda_link7")) in robot.disabled_pairs
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "other"


def test_fk_matches_independent_urdf_kinematics(robot, base, cp):
    spec = robot.spec
    ref = cp.Robot(spec.urdf, spec.srdf, spec.package_dirs[0])
    rng = np.random.default_rng(0)
    Q = robot.random_q(rng, 50)
    vals = {j: Q[:, i] for i, j in enumerate(spec.arm_joints)}
    for j in spec.finger_joints:
        vals[j] = np.full(len(Q), 0.02)
    T = ref.fk(vals, len(Q))
    for k, q in enumerate(Q):
        np.testing.assert_allclose(robot.fk(q), base @ T["panda_hand"][k], atol=1e-9)
        np.testing.assert_allclose(
            robot.fk(q, "panda_hand_tcp"), base @ T["panda_hand_tcp"][k], atol=1e-9
        )


def test_tcp_is_along_hand_z(robot):
    H, P = robot.fk(robot.home), robot.fk(robot.home, robot.spec.tcp_frame)
    np.testing.assert_allclose(np.linalg.inv(H) @ P[:, 3], [0, 0, 0.1034, 1], atol=1e-9)


def test_frame_jacobian_matches_finite_differences(robot):
    import pinocchio as pin

    q = robot.random_q(np.random.default_rng(1))
    M, J = robot.frame_jacobian(q, robot.ee_frame)
    np.testing.assert_allclose(M.homogeneous, robot.base_inv @ robot.fk(q), atol=1e-12)
    eps = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = eps
        Mi = robot.fk_base(q + dq, robot.ee_frame)
        num = pin.log6(M.actInv(Mi)).vector / eps
        np.testing.assert_allclose(num, J[:, i], atol=1e-5)


def test_full_q_places_arm_and_fingers(robot):
    x = robot.full_q(robot.home, 0.03)
    np.testing.assert_allclose(x[robot.arm_idx_q], robot.home)
    np.testing.assert_allclose(x[robot.finger_idx_q], 0.03)


def test_bad_specs_raise_planning_error():
    spec = robot_spec("panda")
    with pytest.raises(PlanningError, match="joint 'nope'"):
        Robot(dataclasses.replace(spec, arm_joints=(*spec.arm_joints[:6], "nope")))
    with pytest.raises(PlanningError, match="file not found"):
        Robot(dataclasses.replace(spec, urdf="/nonexistent/robot.urdf"))
    with pytest.raises(PlanningError, match="frame 'nohand'"):
        Robot(dataclasses.replace(spec, ee_link="nohand"))
    with pytest.raises(PlanningError, match="base"):
        Robot(spec, np.eye(3))


@pytest.fixture(scope="module")
def gen3(base):
    return Robot(robot_spec("gen3_robotiq_2f85"), base)


def test_gen3_spec_continuous_joints_and_mimic_fingers(gen3):
    r = gen3
    assert r.n == 7 and r.full_model.nq == 13  # 7 arm + the knuckle and its 5 mimic joints
    np.testing.assert_array_equal(r.continuous, [True, False, True, False, True, False, True])
    np.testing.assert_allclose(r.upper[r.continuous], 2 * np.pi)
    np.testing.assert_allclose(r.lower[r.continuous], -2 * np.pi)
    np.testing.assert_allclose(r.upper[~r.continuous], [2.24, 2.57, 2.09])  # the URDF's
    np.testing.assert_allclose(r.velocity_limit, [1.3963] * 4 + [1.2218] * 3)
    assert r.within_limits(r.home) and r.finger_range == (0.0, 0.8) and r.finger_open == 0.0
    assert r.base_links == {"world", "base_link"} and r.root_link == "world"
    assert len(r.finger_links) == 8 and "robotiq_85_base_link" not in r.finger_links
    assert {"end_effector_link", "robotiq_85_base_link"} <= set(r.hand_links)
    assert set(r.finger_links) < set(r.hand_links)
    np.testing.assert_array_equal(r.finger_mult[r.finger_mult < 0].shape, (3,))
    # adjacent links with geometry are allowed to touch even where the SRDF omits them
    assert frozenset(("bracelet_link", "robotiq_85_base_link")) in r.disabled_pairs


def test_gen3_fk_and_fingers_match_the_checkers_kinematics(gen3, base, cp):
    spec = gen3.spec
    ref = cp.load_robot("gen3_robotiq_2f85")
    rng = np.random.default_rng(4)
    Q = gen3.random_q(rng, 30)
    F = rng.uniform(0.0, 0.8, 30)
    vals = {j: Q[:, i] for i, j in enumerate(spec.arm_joints)}
    vals["robotiq_85_left_knuckle_joint"] = F
    T = ref.fk(vals, len(Q))
    import pinocchio as pin

    for k, q in enumerate(Q):
        np.testing.assert_allclose(gen3.fk(q), base @ T["end_effector_link"][k], atol=1e-9)
        pin.framesForwardKinematics(gen3.full_model, gen3.full_data, gen3.full_q(q, F[k]))
        for link in gen3.finger_links:
            fid = gen3.full_model.getFrameId(link)
            np.testing.assert_allclose(gen3.full_data.oMf[fid].homogeneous, T[link][k], atol=1e-9)


def test_unwrap_keeps_the_pose_and_comes_nearest(gen3):
    rng = np.random.default_rng(8)
    for _ in range(20):
        q = gen3.random_q(rng)
        ref = gen3.random_q(rng)
        u = gen3.unwrap(q, ref)
        np.testing.assert_allclose(gen3.fk(u), gen3.fk(q), atol=1e-9)
        np.testing.assert_array_equal(u[~gen3.continuous], q[~gen3.continuous])
        assert gen3.within_limits(u)
        for j in np.flatnonzero(gen3.continuous):  # the nearest turn of q within the limits
            turns = q[j] + 2 * np.pi * np.arange(-3, 4)
            turns = turns[(turns >= gen3.lower[j]) & (turns <= gen3.upper[j])]
            assert np.isclose(u[j], turns[np.argmin(np.abs(turns - ref[j]))], atol=1e-9)
    panda = Robot(robot_spec("panda"))
    q = panda.home + 0.1
    np.testing.assert_array_equal(panda.unwrap(q, panda.home), q)  # no continuous joints
