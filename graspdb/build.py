"""The offline builder: pure functions from inputs to rows, one transaction each.

``part_rows`` computes everything stored for one part from the part, the gripper
and the parameters, touching no database, so builds fan out over workers
(``graspdb.fanout``). The entry points here (``build`` for parts and pairs,
``build_tasks`` for tasks, and ``build_parts``, ``build_pair``, ``build_task``)
validate every input first (so a bad mesh, task or pairs file leaves the database
untouched), plan what to compute and what is unchanged (``graspdb.buildplan``), and
write each part and pair in its own transaction as results arrive
(``graspdb.buildrun``), so an interrupted build leaves whole parts and pairs only and a
rerun completes it. What tasks need, and the checks of their poses, are in
``graspdb.taskbuild``; the reports in ``graspdb.buildreport``.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from graspdb import tolerances as tol
from graspdb.assembly import AssemblyParams
from graspdb.buildreport import (  # noqa: F401 (the reports are part of this module's API)
    BuildReport,
    BuildSummary,
    PairReport,
    Report,
    Status,
    raise_failed,
)
from graspdb.decompose import Decomposition
from graspdb.errors import BuildError
from graspdb.grasps import plan_grasps
from graspdb.gripper import Gripper, panda_hand
from graspdb.parts import Part, decomposition, load_part
from graspdb.placements import grasps_clearing_table, stable_placements
from graspdb.repair import RepairReport
from graspdb.store import Database, GraspSetRows, GripperRow, PartRows

# Bump when an algorithm changes what it stores: every part's build key changes
# and ``graspdb build`` rebuilds it instead of reporting it unchanged.
BUILDER_VERSION = "2"  # 2: exact convex pieces (graspdb/decompose.py), repaired meshes

Progress = Callable[[str, str, float], None]  # (part name, stage, fraction done in [0, 1])


@dataclass(frozen=True)
class BuildParams:
    """Parameters of a part build (all of them enter the build key)."""

    mu: float = tol.FRICTION_MU  # friction coefficient for force closure
    seed: int = 0  # surface sampling and coacd seed
    n_samples: int = tol.GRASP_SAMPLES  # surface points sampled by area
    n_rolls: int = tol.GRASP_ROLLS  # palm orientations per contact pair
    min_margin: float = tol.PLACEMENT_MIN_MARGIN  # [m] placement stability threshold
    table_clearance: float = tol.TABLE_CLEARANCE  # [m] open hand above the table
    coacd_threshold: float = tol.COACD_THRESHOLD

    def __post_init__(self) -> None:
        if not (0.0 < self.mu <= 2.0):
            raise BuildError(f"--mu must be in (0, 2], got {self.mu}")
        if self.n_samples < 10:
            raise BuildError(f"n_samples must be at least 10, got {self.n_samples}")
        if self.n_rolls < 1:
            raise BuildError(f"n_rolls must be at least 1, got {self.n_rolls}")
        if self.seed < 0:
            raise BuildError(f"--seed must be a non-negative integer, got {self.seed}")

    def to_dict(self) -> dict:
        return asdict(self)


# The parameters a part's pieces and placements depend on (the rest are its grasps'): a
# part keeps one set of them, shared by the grasps of all its grippers.
PART_PARAMS = ("seed", "coacd_threshold", "min_margin")


def gripper_row(gripper: Gripper) -> GripperRow:
    return GripperRow(name=gripper.name, digest=gripper.digest(), spec=gripper.to_dict())


def build_key(part: Part, gripper: Gripper, params: BuildParams) -> str:
    """The key of a part's grasps for a gripper: sha256 over geometry, gripper,
    parameters and builder version."""
    blob = json.dumps(
        dict(
            geometry=part.geometry_sha256,
            gripper=gripper.digest(),
            params=params.to_dict(),
            builder=BUILDER_VERSION,
        ),
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def part_key(part: Part, params: BuildParams) -> str:
    """The key of what a part stores whatever the gripper (pieces, placements): sha256
    over geometry, the PART_PARAMS and builder version."""
    d = params.to_dict()
    blob = json.dumps(
        dict(
            geometry=part.geometry_sha256,
            params={k: d[k] for k in PART_PARAMS},
            builder=BUILDER_VERSION,
        ),
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


def grasp_set_rows(
    part: Part,
    pieces: list,
    placement_poses: np.ndarray,
    gripper: Gripper,
    params: BuildParams,
    report=lambda stage, frac: None,
) -> GraspSetRows:
    """A part's grasps for one gripper and the ones usable in each placement: a pure
    function of its arguments. placement_poses : (k, 4, 4) the part's placements."""
    t0 = time.perf_counter()
    report("grasps", 0.2)
    grasps = plan_grasps(
        part.mesh,
        part.com,
        pieces,
        gripper,
        mu=params.mu,
        n_samples=params.n_samples,
        n_rolls=params.n_rolls,
        seed=params.seed,
    )
    t = time.perf_counter()
    report("placements", 0.8)
    on_table = grasps_clearing_table(
        _Poses(np.asarray(placement_poses)), grasps, gripper, clearance=params.table_clearance
    )
    now = time.perf_counter()
    return GraspSetRows(
        gripper=gripper_row(gripper),
        build_key=build_key(part, gripper, params),
        params=params.to_dict(),
        hand_in_part=grasps.hand_in_part,
        p0=grasps.p0,
        p1=grasps.p1,
        width=grasps.width,
        quality=grasps.quality,
        clearance=grasps.clearance,
        placement_grasps=[np.asarray(g, dtype=np.int64) for g in on_table],
        build_seconds=now - t0,
        timings={"grasps": t - t0, "grasps_on_table": now - t},
    )


@dataclass(frozen=True)
class _Poses:
    """Placement poses where a PlacementSet is expected (grasps_clearing_table)."""

    part_in_table: np.ndarray

    def __len__(self) -> int:
        return len(self.part_in_table)


def part_rows(
    part: Part,
    gripper: Gripper,
    params: BuildParams,
    progress: Progress | None = None,
    pieces: Decomposition | None = None,
    also: Sequence[Gripper] = (),
) -> PartRows:
    """Everything stored for one part, with its grasps for ``gripper`` (and for each of
    ``also``): a pure function of its arguments.

    pieces : the part's decomposition (convex pieces and their error) if already computed
        with these parameters.
    """

    def report(stage: str, frac: float) -> None:
        if progress is not None:
            progress(part.name, stage, frac)

    t0 = time.perf_counter()
    timings = {"repair": part.repair_seconds}  # spent when the mesh was loaded
    report("convex pieces", 0.0)
    dec = pieces or decomposition(part, seed=params.seed, threshold=params.coacd_threshold)
    timings["convex_pieces"] = time.perf_counter() - t0
    t = time.perf_counter()
    placements = stable_placements(part.mesh, part.com, min_margin=params.min_margin)
    timings["placements"] = time.perf_counter() - t
    part_seconds = time.perf_counter() - t0
    sets = [
        grasp_set_rows(part, dec.pieces, placements.part_in_table, g, params, report)
        for g in (gripper, *also)
    ]
    timings.update(sets[0].timings)
    report("done", 1.0)
    return PartRows(
        name=part.name,
        geometry_sha256=part.geometry_sha256,
        file_sha256=part.file_sha256,
        source_name=part.source_name,
        scale=part.scale,
        vertices=part.vertices,
        faces=part.faces,
        volume=part.volume,
        com=part.com,
        inertia=part.inertia,
        params=params.to_dict(),
        build_key=part_key(part, params),
        repaired="; ".join(part.repaired),
        pieces=dec.pieces,
        placement_part_in_table=placements.part_in_table,
        placement_margin=placements.margin,
        grasp_sets=sets,
        build_seconds=part_seconds + sets[0].build_seconds,
        timings=timings,
        source_bytes=part.source_bytes,
        repair_json=part.repair.to_json(),
        pieces_method=dec.method,
        pieces_excess=dec.excess,
        pieces_deficit=dec.deficit,
    )


def stored_parts(db: Database, names: Sequence[str]) -> list[Part]:
    """Stored parts as :class:`Part` (their stored mesh, already repaired), to build them
    for another gripper without their files. NotFoundError names the stored parts."""
    from graspdb.store import get_part

    with db.session() as s:
        return [stored_part(s, get_part(s, name)) for name in names]


def stored_part(session, rec) -> Part:
    """A stored part (its ``PartRecord``) as :class:`Part`: its stored mesh and bytes."""
    from graspdb.store import read_source

    rep = RepairReport.from_json(json.dumps(rec.repair)) if rec.repair else RepairReport()
    return Part(
        name=rec.name,
        vertices=rec.vertices,
        faces=rec.faces,
        file_sha256=rec.file_sha256,
        source_name=rec.source_name,
        scale=rec.scale,
        repaired=tuple(rep.operations),
        repair=rep,
        source_bytes=read_source(session, rec.id) or b"",
    )


def load_parts(
    meshes: Sequence[str | Path],
    names: Sequence[str] | None = None,
    scale: float = 1.0,
    max_repair: float | None = None,
) -> list[Part]:
    """Load, validate and repair every mesh before anything is written (MeshError on the
    first bad one). max_repair : [m] accepted repair distance (see ``parts.load_part``)."""
    if names is not None and len(names) != len(meshes):
        raise BuildError(f"got {len(names)} --name values for {len(meshes)} meshes")
    parts = [
        load_part(p, name=None if names is None else names[i], scale=scale, max_repair=max_repair)
        for i, p in enumerate(meshes)
    ]
    seen: dict[str, str] = {}
    for p in parts:
        if p.name in seen:
            raise BuildError(
                f"two meshes would both be stored as part {p.name!r} "
                f"({seen[p.name]} and {p.source_name}): give them names with --name"
            )
        seen[p.name] = p.source_name
    return parts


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

    executor : a ``graspdb.fanout`` executor (SerialExecutor(progress) if None).
    pieces : decompositions by part name computed beforehand (see ``part_rows``).
    on_plan(plan) is called once the plan is made (before anything is computed);
    on_report(report) once per item as it finishes.
    Raises BuildFailed (after every other item is written) when some items failed.
    """
    from graspdb.buildplan import plan_build
    from graspdb.buildrun import run_plan
    from graspdb.fanout import SerialExecutor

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

    pieces : precomputed decompositions by part name (see ``part_rows``).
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
    from graspdb.buildplan import PairRequest
    from graspdb.store import get_part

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


def task_gripper_default(tasks: Sequence) -> Gripper:
    """The gripper for tasks built without one: the Franka Hand, for tasks of the default
    robot (the Panda) only; BuildError for another robot's task (this module does not know
    robots: ``planner.build.build_for_task`` finds a task's robot's gripper)."""
    from graspdb.task import DEFAULT_ROBOT

    for task in tasks:
        if task.robot_model != DEFAULT_ROBOT:
            raise BuildError(
                f"{task.source}: which gripper to build for? the task's robot is "
                f"{task.robot_model!r} (graspdb build --task, planner.build.build_for_task, "
                "finds its gripper)"
            )
    return panda_hand()


def build_tasks(
    db: Database,
    tasks: Sequence,
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    executor=None,
    progress: Progress | None = None,
    on_plan: Callable | None = None,
    on_report: Callable[[Report], None] | None = None,
    max_repair: float | None = None,
) -> BuildSummary:
    """Build what the tasks need for a gripper: their parts, their grasps for it and each
    task's pair.

    tasks : task files, or ``graspdb.task.Task`` objects already read.
    gripper : None: the Franka Hand, for tasks of the default robot (the Panda) only;
        BuildError for another robot's task (``task_gripper_default``).
    max_repair : [m] accepted repair distance for the tasks' meshes (``parts.load_part``).
    Every relative pose is checked before anything is written
    (``graspdb.taskbuild.task_request``).
    """
    from graspdb.task import Task, load_task
    from graspdb.taskbuild import task_request

    read = [t if isinstance(t, Task) else load_task(t) for t in tasks]
    if gripper is None:
        gripper = task_gripper_default(read)
    parts, requests, pieces = task_request(db, read, params, force=force, max_repair=max_repair)
    return build(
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
    )


def build_task(
    db: Database,
    task_path,
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[Report], None] | None = None,
    max_repair: float | None = None,
    executor=None,
) -> TaskBuildReport:
    """Build what a task needs for a gripper (the task's robot's: the planner's robot data
    names it, ``planner.build.build_for_task``): its two parts (named by their mesh file
    stems, or reusing a stored part with the same geometry under another name), their
    grasps for the gripper and their pair at the task's relative pose.

    gripper : None: the Franka Hand, for a task of the default robot (the Panda) only;
        BuildError for another robot's task (this module does not know robots).
    task_path : the task file, or a ``graspdb.task.Task`` already read.
    max_repair : [m] accepted repair distance for the task's meshes (``parts.load_part``).
    """
    summary = build_tasks(
        db,
        [task_path],
        params,
        gripper=gripper,
        force=force,
        executor=executor,
        progress=progress,
        on_report=on_report,
        max_repair=max_repair,
    )
    return TaskBuildReport(summary.parts, summary.pairs[0])
