"""Building what a task needs for its robot.

The builder (``graspdb.build.builder``) knows parts and grippers, not robots; a robot's data
file (``planner/robot/robot_data/``) names its gripper. ``build_for_task`` joins the two: the
task's parts, their grasps for the gripper of the task's robot, and their pair.
"""

from __future__ import annotations

from collections.abc import Sequence

from graspdb.build.builder import BuildParams, TaskBuildReport, build_task, build_tasks
from graspdb.build.buildreport import BuildSummary, raise_failed
from graspdb.errors import BuildError, BuildFailed
from graspdb.grippers.gripper import Gripper, load_gripper
from graspdb.parts.task import Task
from graspdb.store import Database
from planner.robot.robots import robot_spec


def task_gripper(task: Task) -> Gripper:
    """The gripper record of the task's robot (its data file's ``gripper``)."""
    return load_gripper(robot_spec(task.robot_model).gripper)


def build_for_task(
    db: Database, task: Task, params: BuildParams | None = None, **kwargs
) -> TaskBuildReport:
    """``graspdb.build.builder.build_task`` for the gripper of the task's robot.

    task : the task, read (``graspdb.parts.task.load_task``); kwargs : those of build_task
    (force, progress, on_report, max_repair). TaskError for an unknown robot model (with
    the known ones).
    """
    return build_task(db, task, params, gripper=task_gripper(task), **kwargs)


def build_for_tasks(
    db: Database,
    tasks: Sequence[Task],
    params: BuildParams | None = None,
    *,
    gripper: str | None = None,
    **kwargs,
) -> BuildSummary:
    """``graspdb.build.builder.build_tasks`` for each task's robot's gripper: one build per
    gripper, in the order the tasks first name it; the reports of all of them.

    tasks : the tasks, read; gripper : a gripper name every task's robot must use
    (BuildError naming the one it uses otherwise); kwargs : those of build_tasks (force,
    executor, progress, on_plan, on_report, max_repair). Every task's robot is checked
    before anything is built. Raises BuildFailed, after every build has run,
    when some items failed (its summary holds every build's reports).
    """
    read = list(tasks)
    groups: dict[str, tuple[Gripper, list[Task]]] = {}
    for task in read:
        g = task_gripper(task)
        if gripper is not None and gripper != g.name:
            raise BuildError(
                f"--gripper {gripper}: the robot of {task.source} ({task.robot_model}) "
                f"uses {g.name}"
            )
        groups.setdefault(g.digest(), (g, []))[1].append(task)
    reports: list = []
    graphs: list = []
    for g, group in groups.values():
        try:
            done = build_tasks(db, group, params, gripper=g, **kwargs)
        except BuildFailed as exc:
            done = exc.summary
        reports += done.reports
        graphs += done.disassemblies
    summary = BuildSummary(reports, graphs)
    raise_failed(summary)
    return summary
