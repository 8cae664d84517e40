"""Building what a task needs for its robot.

The builder (``graspdb.build``) knows parts and grippers, not robots; a robot's data
file (``planner/robot_data/``) names its gripper. ``build_for_task`` joins the two: the
task's parts, their grasps for the gripper of the task's robot, and their pair.
"""

from __future__ import annotations

from graspdb.build import BuildParams, TaskBuildReport, build_task
from graspdb.gripper import Gripper, load_gripper
from graspdb.store import Database
from graspdb.task import Task, load_task
from planner.robots import robot_spec


def task_gripper(task: Task) -> Gripper:
    """The gripper record of the task's robot (its data file's ``gripper``)."""
    return load_gripper(robot_spec(task.robot_model).gripper)


def build_for_task(
    db: Database, task_path, params: BuildParams | None = None, **kwargs
) -> TaskBuildReport:
    """``graspdb.build.build_task`` for the gripper of the task's robot.

    task_path : the task file or a Task; kwargs : those of build_task (force, progress,
    on_report, max_repair). TaskError for an unknown robot model (with the known ones).
    """
    task = task_path if isinstance(task_path, Task) else load_task(task_path)
    return build_task(db, task, params, gripper=task_gripper(task), **kwargs)
