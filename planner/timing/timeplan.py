"""Timing a found plan: a `trajectory` on every move and the plan's execution time.

The moves are timed by `planner.timing.trajectory` with the robot's limits (velocity from the
URDF, acceleration and jerk from the robot's data). Where a trajectory leaves a
move's path (a rounded corner, a spline through a straight move's IK waypoints), it
is collision-checked in the world as it is during that move: the plan's grasps and
releases are replayed (the held part moves with the hand, a released part stays
where it was put), with the fingers at the move's value and margin 0, as the
straight moves are planned.
"""

from __future__ import annotations

import time

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import PlanningError
from planner.robot.arm import Robot
from planner.timing.trajectory import Limits, check_dt, time_path
from planner.world.collision import World

__all__ = ["check_dt", "robot_limits", "time_steps"]


def robot_limits(robot: Robot) -> Limits:
    """The arm's limits as arrays; PlanningError if its data has no acceleration or jerk
    limits (a trajectory cannot be timed without them)."""
    if robot.acceleration_limit is None or robot.jerk_limit is None:
        raise PlanningError(
            f"robot {robot.spec.name!r} has no acceleration or jerk limits in its data: "
            "its moves cannot be timed"
        )
    return Limits(
        np.asarray(robot.velocity_limit, dtype=np.float64),
        np.asarray(robot.acceleration_limit, dtype=np.float64),
        np.asarray(robot.jerk_limit, dtype=np.float64),
        robot.lower.copy(),
        robot.upper.copy(),
    )


def time_steps(
    steps: list[dict], world: World, initial: dict[str, np.ndarray], dt: float = tol.TRAJECTORY_DT
) -> dict:
    """Add ``trajectory`` {dt, positions} to every move of `steps` (in place).

    world : the query's world, used for the collision checks; `initial` (name -> (4, 4)
        world pose) is where the parts are before the first step. The plan's grasps and
        releases are followed as poses and only put into the world (attach, detach: a
        rebuild each) when a move has configurations to check; the world is left in the
        state of the last move checked.
    Returns what the plan's ``search.execution`` reports: dt [s], duration_s (the sum of
    the moves' durations), per-move durations, the stops at interior waypoints, the
    configurations collision-checked and the time spent [s].
    """
    t0 = time.perf_counter()
    dt = check_dt(dt)
    lim = robot_limits(world.robot)
    poses = {n: np.asarray(T, dtype=np.float64) for n, T in initial.items()}
    held: list = [None, None]  # (part, ee_in_part) along the plan
    shown: list = [False]  # the world is in the state of the current move

    def realise() -> None:
        part, E = held
        if world.held is not None:
            world.detach(world.held)
        for n, T in poses.items():
            world.set_part_pose(n, T)
        if part is not None:
            world.attach(part, E)
        shown[0] = True

    durations, stops, checked, total = [], 0, 0, 0.0
    q = None
    for i, st in enumerate(steps):
        kind = st.get("type")
        if kind == "move" and st.get("label") == "screw" and "trajectory" in st:
            # timed where it was planned, with the thread's own collision rule
            # (planner.assembly.screw_steps): kept as it is
            tr = st["trajectory"]
            durations.append(round((len(tr["positions"]) - 1) * tr["dt"], 6))
            total += durations[-1]
            q = np.asarray(st["path"][-1], dtype=np.float64)
        elif kind == "move":
            P = np.asarray(st["path"], dtype=np.float64)
            finger = float(st["finger"])

            def valid(x, finger=finger):
                if not shown[0]:
                    realise()
                return world.is_valid(x, finger, 0.0)

            tr = time_path(P, lim, dt, valid)
            st["trajectory"] = dict(dt=dt, positions=tr.positions.tolist())
            durations.append(round(tr.duration, 6))
            total += tr.duration
            stops += tr.stops
            checked += tr.checked
            q = P[-1]
        elif kind == "grasp":
            held[:] = [st["part"], np.asarray(st["ee_in_part"], dtype=np.float64)]
            shown[0] = False
        elif kind == "release":
            if q is None or held[0] != st["part"]:
                raise PlanningError(f"step {i}: release of {st['part']!r}, which is not held")
            poses[held[0]] = world.robot.fk(q) @ np.linalg.inv(held[1])
            held[:] = [None, None]
            shown[0] = False
        else:
            raise PlanningError(f"step {i}: unknown step type {kind!r}")
    return dict(
        dt=dt,
        duration_s=round(total, 6),
        move_durations_s=durations,
        stops=stops,
        configs_checked=checked,
        seconds=round(time.perf_counter() - t0, 4),
    )
