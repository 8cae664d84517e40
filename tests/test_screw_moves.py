"""planner/world/screw_moves.py: the arm turns a threaded part in along its helix, as far as
its joints allow per grasp, regrasping between turns; every waypoint, and every point
of the joint-space segments between them, holds the part on its helix (check-plan's
1 mm / 0.01 rad)."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.grippers.gripper import panda_hand
from graspdb.parts.screw import Hand, Screw
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world.screw_moves import screw_in

HEAD_Z = 0.022  # [m] the grasp's contact midpoint above the part frame's origin


def _grasps(n=32):
    """n grasps of a round head from above (approach -z), yawed about the axis."""
    pc = panda_hand().pad_center(0.013)
    out = []
    for k in range(n):
        a = 2 * np.pi * k / n
        c, s = np.cos(a), np.sin(a)
        R = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = np.array([0.0, 0.0, HEAD_Z]) - R @ pc
        out.append(T)
    return np.stack(out)


def _check_on_helix(robot, sc, home, res):
    """Every waypoint and the midpoints of the segments between them hold the part on
    its helix, within check-plan's tolerances."""
    inv_home = np.linalg.inv(home)
    for t in res.turns:
        P = t.path
        Q = np.vstack([P, (P[1:] + P[:-1]) / 2])
        G = np.stack([inv_home @ robot.fk(q) @ np.linalg.inv(t.hand_in_part) for q in Q])
        assert sc.on(G).all()
        assert np.allclose(sc.param(G[: len(P)]), t.s, atol=1e-3 / sc.pitch)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_panda_regrasps_at_least_three_times_for_three_turns(hand):
    robot = Robot(robot_spec("panda"), np.eye(4))
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.004, 3.0, Hand(hand), 0.002)
    home = np.eye(4)
    home[:3, 3] = [0.5, 0.0, 0.0005]
    res = screw_in(robot, sc, home, _grasps(), np.asarray(robot.spec.home))
    assert res.complete, res.reason
    assert res.reached == 0.0
    # the last joint spans 0.92 of a turn: three turns need four grasps at least
    assert res.regrasps >= 3
    per = [t.s[0] - t.s[-1] for t in res.turns]
    assert max(per) <= (robot.upper[-1] - robot.lower[-1]) / (2 * np.pi) + 1e-6
    assert sum(per) == pytest.approx(3.0)
    _check_on_helix(robot, sc, home, res)


def test_gen3_turns_longer_per_grasp():
    """Its last joint is continuous: it turns farther in one grasp than the Panda can."""
    robot = Robot(robot_spec("gen3_robotiq_2f85"), np.eye(4))
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.004, 1.5, Hand.RIGHT, 0.002)
    home = np.eye(4)
    home[:3, 3] = [0.5, 0.0, 0.0005]
    res = screw_in(robot, sc, home, _grasps(), np.asarray(robot.spec.home))
    assert res.complete, res.reason
    assert res.turns[0].s[0] - res.turns[0].s[-1] > 0.93
    _check_on_helix(robot, sc, home, res)
