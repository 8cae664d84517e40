"""The offline builder's entry points: what to build, computed and written a transaction each.

What is stored for one part, and the keys that tell it unchanged, is computed by
``graspdb.build.partrows`` (a pure function, so builds fan out over workers,
``graspdb.build.fanout``). The entry points here (``build`` for parts and pairs,
``build_tasks`` for tasks, and ``build_parts``, ``build_pair``, ``build_task``)
validate every input first (so a bad mesh, task or pairs file leaves the database
untouched), plan what to compute and what is unchanged (``graspdb.build.buildplan``), and
write each part and pair in its own transaction as results arrive
(``graspdb.build.buildrun``), so an interrupted build leaves whole parts and pairs only and a
rerun completes it. What tasks need, and the checks of their poses, are in
``graspdb.build.taskbuild``; the reports in ``graspdb.build.buildreport``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from graspdb.build.buildplan import PairRequest, plan_build
from graspdb.build.buildreport import (  # noqa: F401 (the reports are part of this module's API)
    BuildReport,
    BuildSummary,
    PairReport,
    Report,
    Status,
    raise_failed,
)
from graspdb.build.buildrun import run_plan
from graspdb.build.fanout import SerialExecutor
from graspdb.build.partrows import BuildParams, Progress
from graspdb.build.sequence_build import SequenceBuildReport, build_disassemblies, sequence_request
from graspdb.build.taskbuild import task_request
from graspdb.errors import BuildError
from graspdb.geometry.decompose import Decomposition
from graspdb.grippers.gripper import Gripper
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.parts.part import Part
from graspdb.parts.task import Task
from graspdb.store import Database, get_part

# ------------------------------------------------------------------ entry points


def build(
    db: Database,
    parts: Sequence[Part],
    pairs: Sequence = (),
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    executor=None,
    progress: Progress | None = None,
    pieces: dict[str, Decomposition] | None = None,
    assembly_params: AssemblyParams | None = None,
    on_plan: Callable | None = None,
    on_report: Callable[[Report], None] | None = None,
) -> BuildSummary:
    """Build ``parts`` and ``pairs`` (``buildplan.PairRequest``), skipping unchanged ones.

    executor : a ``graspdb.build.fanout`` executor (SerialExecutor(progress) if None).
    pieces : decompositions by part name computed beforehand (see ``partrows.part_rows``).
    on_plan(plan) is called once the plan is made (before anything is computed);
    on_report(report) once per item as it finishes.
    Raises BuildFailed (after every other item is written) when some items failed.
    """
    plan = plan_build(
        db,
        parts,
        pairs,
        params,
        gripper=gripper,
        force=force,
        pieces=pieces,
        assembly_params=assembly_params,
    )
    if on_plan is not None:
        on_plan(plan)
    summary = run_plan(db, plan, executor or SerialExecutor(progress), on_report)
    raise_failed(summary)
    return summary


def build_parts(
    db: Database,
    parts: Sequence[Part],
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[Report], None] | None = None,
    pieces: dict[str, Decomposition] | None = None,
    executor=None,
) -> list[BuildReport]:
    """Build and store each part's grasps for ``gripper`` (default: the Franka Hand), one
    transaction per part; the part reports.

    pieces : precomputed decompositions by part name (see ``partrows.part_rows``).
    A part stored under the same name with the same mesh and part parameters keeps its
    pieces and placements and the grasps of its other grippers: only this gripper's are
    added (or rebuilt), and left alone ('unchanged') when their build key is the same.
    A part whose mesh or part parameters changed, or any part with ``force``, is rebuilt
    whole, with the grasps of every gripper it held (their stored records). The
    stored pairs a rebuild removes are rebuilt with it (their reports go to
    ``on_report`` too).
    """
    summary = build(
        db,
        parts,
        (),
        params,
        gripper=gripper,
        force=force,
        executor=executor,
        progress=progress,
        pieces=pieces,
        on_report=on_report,
    )
    return summary.parts


def build_pair(
    db: Database,
    part_a: str,
    part_b: str,
    relative: np.ndarray,
    params: AssemblyParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
) -> PairReport:
    """Build and store the assembly candidates of two stored parts for a gripper (default:
    the Franka Hand) whose grasps both have (one transaction). A pair holds candidates for
    each gripper; rebuilding them for one leaves the others'."""
    with db.session() as s:  # a name or a sha256 prefix
        a, b = get_part(s, part_a).name, get_part(s, part_b).name
    summary = build(
        db, [], [PairRequest(a, b, relative)], gripper=gripper, force=force, assembly_params=params
    )
    return summary.pairs[0]


@dataclass(frozen=True)
class TaskBuildReport:
    parts: list[BuildReport]
    pair: PairReport


def build_tasks(
    db: Database,
    tasks: Sequence[Task],
    params: BuildParams | None = None,
    *,
    gripper: Gripper,
    force: bool = False,
    executor=None,
    progress: Progress | None = None,
    on_plan: Callable | None = None,
    on_report: Callable[[Report], None] | None = None,
    max_repair: float | None = None,
) -> BuildSummary:
    """Build what the tasks need for a gripper: their parts, their grasps for it and each
    task's pair, or for a ``graspdb-task/2`` task its disassembly graph (built after the
    parts, ``summary.disassemblies``; on_report gets their DisassemblyReports too).

    tasks : the tasks, read (``graspdb.parts.task.load_task``: the caller reads the files).
    gripper : the gripper to build for (this module knows grippers, not robots: the robot's
        data names its gripper, ``planner.robot.build.build_for_task``).
    max_repair : [m] accepted repair distance for the tasks' meshes (``parts.load_part``).
    Every relative pose is checked before anything is written
    (``graspdb.build.taskbuild.task_request``).
    """
    read = list(tasks)
    pair_tasks = [t for t in read if not t.multi]
    parts, requests, pieces = task_request(
        db, pair_tasks, params, force=force, max_repair=max_repair, executor=executor,
        gripper=gripper,
    )  # fmt: skip
    multi = [t for t in read if t.multi]  # graspdb-task/2: parts, then disassembly graphs
    if multi:
        more, fresh, assemblies = sequence_request(
            db, multi, params, force=force, max_repair=max_repair
        )
        parts += more
        pieces = {**fresh, **pieces}
    summary = build(
        db,
        parts,
        requests,
        params,
        gripper=gripper,
        force=force,
        executor=executor,
        progress=progress,
        pieces=pieces,
        on_plan=on_plan,
        on_report=on_report,
    )  # raises BuildFailed first if a part failed: no graph is built without its parts
    if not multi:
        return summary
    graphs = build_disassemblies(db, assemblies, gripper, force=force, on_report=on_report)
    return BuildSummary(summary.reports, graphs)


def build_task(
    db: Database,
    task: Task,
    params: BuildParams | None = None,
    *,
    gripper: Gripper,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[Report], None] | None = None,
    max_repair: float | None = None,
    executor=None,
) -> TaskBuildReport | SequenceBuildReport:
    """Build what a task needs for a gripper (the task's robot's: the planner's robot data
    names it, ``planner.robot.build.build_for_task``): its two parts (named by their mesh file
    stems, or reusing a stored part with the same geometry under another name), their
    grasps for the gripper and their pair at the task's relative pose; for a
    ``graspdb-task/2`` task its parts and its disassembly graph (a SequenceBuildReport,
    ``graspdb.build.sequence_build``).

    task : the task, read (``graspdb.parts.task.load_task``).
    gripper : the gripper to build for (this module does not know robots).
    max_repair : [m] accepted repair distance for the task's meshes (``parts.load_part``).
    """
    summary = build_tasks(
        db,
        [task],
        params,
        gripper=gripper,
        force=force,
        executor=executor,
        progress=progress,
        on_report=on_report,
        max_repair=max_repair,
    )
    if summary.disassemblies:  # a graspdb-task/2 task
        return SequenceBuildReport(summary.parts, summary.disassemblies[0])
    return TaskBuildReport(summary.parts, summary.pairs[0])


def build_sequence_task(
    db: Database,
    task: Task,
    params: BuildParams | None = None,
    *,
    gripper: Gripper,
    **kwargs,
) -> SequenceBuildReport:
    """Build the parts of a format-2 task (read) and its disassembly graph for ``gripper``
    (:func:`build_task`)."""
    if not task.multi:
        raise BuildError(f"{task.source}: not a graspdb-task/2 task")
    return build_task(db, task, params, gripper=gripper, **kwargs)
