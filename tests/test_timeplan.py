"""planner/timing/timeplan.py: a plan's moves timed in their world; what leaves the path is
collision-free there; the robot's limits come from its data."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.errors import PlanningError
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.timing.timeplan import robot_limits, time_steps
from planner.timing.trajectory import limit_violation
from planner.world.motion import JointPlanner, densify
from tests.test_motion import _T, TABLE, WALL, ends, robot, wall_world  # noqa: F401


def test_limits_come_from_the_urdf_and_the_robot_data(robot):  # noqa: F811
    lim = robot_limits(robot)
    assert np.allclose(lim.velocity, [2.175] * 4 + [2.61] * 3)  # panda.urdf
    assert lim.acceleration.tolist() == [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]
    assert lim.jerk.tolist() == [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0]
    assert np.array_equal(lim.lower, robot.lower) and np.array_equal(lim.upper, robot.upper)


def test_robot_without_acceleration_limits_cannot_be_timed():
    from dataclasses import replace

    r = Robot(replace(robot_spec("panda"), acceleration=None))
    with pytest.raises(PlanningError, match="no acceleration or jerk limits"):
        robot_limits(r)


def test_rrt_path_around_a_wall_is_timed_collision_free(robot, wall_world, ends):  # noqa: F811
    qa, qb = ends
    path = JointPlanner(wall_world).plan(qa, qb, 0.04, seed=1, time_budget=10)
    assert len(path) >= 3  # corners around the wall
    steps = [dict(type="move", label="transit", holding=None, finger=0.04, path=path.tolist())]
    info = time_steps(steps, wall_world, {}, 0.01)
    X = np.array(steps[0]["trajectory"]["positions"])
    assert np.array_equal(X[0], path[0]) and np.array_equal(X[-1], path[-1])
    assert limit_violation(X, 0.01, robot_limits(robot)) is None
    # the checker's view: every configuration between the samples is collision-free
    assert all(wall_world.is_valid(q, 0.04, 0.0) for q in densify(X))
    assert info["duration_s"] == pytest.approx((len(X) - 1) * 0.01)
    assert info["move_durations_s"] == [pytest.approx(info["duration_s"])]


def test_bad_dt_and_bad_steps(wall_world, ends):  # noqa: F811
    qa, qb = ends
    move = dict(type="move", label="transit", holding=None, finger=0.04, path=[qa.tolist()])
    for dt in (0, 0.06, float("nan")):
        with pytest.raises(PlanningError, match="dt must be in"):
            time_steps([dict(move)], wall_world, {}, dt)
    with pytest.raises(PlanningError, match="not held"):
        time_steps([dict(move), dict(type="release", part="A", finger=0.04)], wall_world, {})
