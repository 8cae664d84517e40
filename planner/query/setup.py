"""Setting up one planning query, for either task format: the gripper check, the robot at
its base and start, the world with the task's table, boxes and parts, the checks of the
initial state, and the query's ``Context`` (solvers, clock, seeded rng); and the world reset
to the task's initial state before each attempt (``reset``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import PlanningError, TaskError
from planner.query.context import Clock, Context, Options
from planner.robot.robots import robot_for
from planner.world.collision import Overlap, World
from planner.world.ik import IK
from planner.world.motion import JointPlanner

if TYPE_CHECKING:  # only for the annotations: either problem has what setup reads
    from planner.query.problem import Problem
    from planner.query.sequence_problem import SequenceProblem


def setup(problem: Problem | SequenceProblem, options: Options) -> Context:
    """The query's robot, world and solvers (for two parts or N); PlanningError when the
    stored grasps are another gripper's, TaskError for a task that cannot be planned."""
    gripper = problem.gripper
    if gripper.name != problem.spec.gripper:
        raise PlanningError(
            f"the stored grasps are for gripper {gripper.name!r}, not the "
            f"{problem.spec.name} robot's {problem.spec.gripper!r}"
        )
    clock = Clock(options.time_limit)
    task = problem.task
    robot = robot_for(problem.spec, task.robot_base)
    start = robot.home.copy() if task.robot_start is None else np.asarray(task.robot_start)
    if not robot.within_limits(start, 1e-9):
        raise TaskError(
            f"robot.start {np.round(start, 4).tolist()} is outside the joint limits "
            f"[{np.round(robot.lower, 3).tolist()}, {np.round(robot.upper, 3).tolist()}]"
        )
    world = World(
        robot,
        task.table.center,
        task.table.size,
        task.table.height,
        [(o.size, o.pose) for o in task.obstacles],
    )
    for name, p in problem.parts.items():
        world.add_part(name, p.pieces, p.initial, mesh=(p.record.vertices, p.record.faces))
    overlap = Overlap([(o.size, o.pose) for o in task.obstacles])
    parts = list(problem.parts.values())
    for i, part in enumerate(parts):
        others = [(o.name, o.pieces, o.initial) for o in parts[i + 1 :]]
        why = overlap.hits(part.pieces, part.initial, others, tol.INITIAL_OVERLAP_MAX)
        if why:
            raise TaskError(
                f"part {part.name}'s initial pose {why} (by more than "
                f"{tol.INITIAL_OVERLAP_MAX * 1e3:g} mm): the parts cannot be there"
            )
    f_open = gripper.open_value
    if not world.is_valid(start, f_open, 0.0):
        raise TaskError(f"robot.start is in collision: {world.collisions(start, f_open, 0.0)}")
    return Context(
        robot=robot,
        world=world,
        ik=IK(robot),
        joint=JointPlanner(world),
        clock=clock,
        options=options,
        start=start,
        f_open=f_open,
        overlap=overlap,
        gripper=gripper,
        rng=np.random.default_rng(options.seed),
    )


def reset(ctx: Context, problem: Problem | SequenceProblem) -> None:
    """The world as the task starts it, before each attempt: nothing in the hand, every
    part at its initial pose."""
    w = ctx.world
    if w.held is not None:
        w.detach(w.held)
    for name, p in problem.parts.items():
        w.set_part_pose(name, p.initial)


__all__ = ["reset", "setup"]
