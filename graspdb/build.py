"""The offline builder: pure functions from inputs to rows, one transaction each.

``part_rows`` computes everything stored for one part from the part, the gripper
and the parameters, touching no database: builds can fan out over workers and
a shared database without a redesign. ``build_parts`` validates every input
first (so a bad mesh leaves the database untouched), skips parts whose build
key is unchanged, and writes each part in its own transaction, so an
interrupted build leaves whole parts only and a rerun completes it.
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
from graspdb.assembly import AssemblyParams, assembly_key, assembly_rows, check_supported
from graspdb.decompose import Decomposition
from graspdb.errors import BuildError
from graspdb.grasps import plan_grasps
from graspdb.gripper import Gripper, panda_hand
from graspdb.parts import Part, decomposition, load_part
from graspdb.placements import grasps_clearing_table, stable_placements
from graspdb.repair import RepairReport
from graspdb.store import Database, GripperRow, PartRows, find_part, write_part
from graspdb.sweep import check_relative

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


@dataclass(frozen=True)
class BuildReport:
    """What happened to one part: status is 'built', 'rebuilt' or 'unchanged'."""

    name: str
    status: str
    n_grasps: int
    n_placements: int
    seconds: float
    repaired: tuple[str, ...] = ()
    timings: dict | None = None
    repair: RepairReport | None = None  # None when unchanged (nothing was loaded anew)


def gripper_row(gripper: Gripper) -> GripperRow:
    return GripperRow(name=gripper.name, digest=gripper.digest(), spec=gripper.to_dict())


def build_key(part: Part, gripper: Gripper, params: BuildParams) -> str:
    """sha256 over geometry, gripper, parameters and builder version."""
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


def part_rows(
    part: Part,
    gripper: Gripper,
    params: BuildParams,
    progress: Progress | None = None,
    pieces: Decomposition | None = None,
) -> PartRows:
    """Everything stored for one part: a pure function of its arguments.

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
    pieces = dec.pieces
    timings["convex_pieces"] = time.perf_counter() - t0
    report("grasps", 0.2)
    t = time.perf_counter()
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
    timings["grasps"] = time.perf_counter() - t
    report("placements", 0.8)
    t = time.perf_counter()
    placements = stable_placements(part.mesh, part.com, min_margin=params.min_margin)
    on_table = grasps_clearing_table(placements, grasps, gripper, clearance=params.table_clearance)
    timings["placements"] = time.perf_counter() - t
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
        gripper=gripper_row(gripper),
        params=params.to_dict(),
        build_key=build_key(part, gripper, params),
        repaired="; ".join(part.repaired),
        pieces=pieces,
        grasp_hand_in_part=grasps.hand_in_part,
        grasp_p0=grasps.p0,
        grasp_p1=grasps.p1,
        grasp_width=grasps.width,
        grasp_quality=grasps.quality,
        grasp_clearance=grasps.clearance,
        placement_part_in_table=placements.part_in_table,
        placement_margin=placements.margin,
        placement_grasps=[np.asarray(g, dtype=np.int64) for g in on_table],
        build_seconds=time.perf_counter() - t0,
        timings=timings,
        source_bytes=part.source_bytes,
        repair_json=part.repair.to_json(),
        pieces_method=dec.method,
        pieces_excess=dec.excess,
        pieces_deficit=dec.deficit,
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


def build_parts(
    db: Database,
    parts: Sequence[Part],
    params: BuildParams | None = None,
    *,
    gripper: Gripper | None = None,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[BuildReport], None] | None = None,
    pieces: dict[str, Decomposition] | None = None,
) -> list[BuildReport]:
    """Build and store each part; one transaction per part.

    pieces : precomputed decompositions by part name (see ``part_rows``).

    A part already stored under the same name with the same build key is left
    alone ('unchanged') unless ``force``.
    """
    params = params or BuildParams()
    gripper = gripper or panda_hand()
    reports = []
    for part in parts:
        key = build_key(part, gripper, params)
        with db.session() as s:
            old = find_part(s, name=part.name)
        if old is not None and old.build_key == key and not force:
            rep = BuildReport(part.name, "unchanged", old.n_grasps, old.n_placements, 0.0)
        else:
            rows = part_rows(part, gripper, params, progress, (pieces or {}).get(part.name))
            with db.transaction() as s:
                write_part(s, rows)
            rep = BuildReport(
                part.name,
                "built" if old is None else "rebuilt",
                len(rows.grasp_width),
                len(rows.placement_margin),
                rows.build_seconds,
                part.repaired,
                rows.timings,
                part.repair,
            )
        reports.append(rep)
        if on_report is not None:
            on_report(rep)
    return reports


# ------------------------------------------------------------------ pairs


@dataclass(frozen=True)
class PairReport:
    """What happened to one pair: status 'built', 'rebuilt' or 'unchanged'."""

    part_a: str
    part_b: str
    status: str
    accepted: int
    rejected: int
    seconds: float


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
    """Build and store the assembly candidates of two stored parts (one transaction)."""
    from graspdb.store import (
        find_assembly,
        get_part,
        read_grasps,
        read_pieces,
        read_placements,
        write_assembly,
    )

    params = params or AssemblyParams()
    gripper = gripper or panda_hand()
    with db.session() as s:
        a, b = get_part(s, part_a), get_part(s, part_b)
        key = assembly_key(a.geometry_sha256, b.geometry_sha256, relative, params, gripper.digest())
        old = find_assembly(s, a.name, b.name, relative)
        if old is not None and old.key == key and not force:
            return PairReport(
                a.name, b.name, "unchanged", old.n_accepted, old.n_candidates - old.n_accepted, 0.0
            )
        ga, gb = read_grasps(s, a.id), read_grasps(s, b.id)
        pa, pb = read_placements(s, a.id, ga), read_placements(s, b.id, gb)
        pieces_a, pieces_b = read_pieces(s, a.id), read_pieces(s, b.id)
    rows = assembly_rows(
        a, b, relative, gripper, pa, pb, ga, gb, pa.grasps, pb.grasps, pieces_a, pieces_b, params
    )
    with db.transaction() as s:
        if old is not None and old.key != key:
            from graspdb.store import delete_assembly

            delete_assembly(s, old.id)
        write_assembly(s, rows)
    acc = sum(c.status == "ok" for c in rows.candidates)
    return PairReport(
        a.name,
        b.name,
        "built" if old is None else "rebuilt",
        acc,
        len(rows.candidates) - acc,
        rows.build_seconds,
    )


@dataclass(frozen=True)
class TaskBuildReport:
    parts: list[BuildReport]
    pair: PairReport


def build_task(
    db: Database,
    task_path,
    params: BuildParams | None = None,
    *,
    force: bool = False,
    progress: Progress | None = None,
    on_report: Callable[[BuildReport], None] | None = None,
    max_repair: float | None = None,
) -> TaskBuildReport:
    """Build what a task needs: its two parts (named by their mesh file stems, or reusing
    a stored part with the same geometry) and their pair at the task's relative pose; for
    a ``graspdb-task/2`` task its parts and its disassembly graph
    (``sequence_build.build_sequence_task``, which returns a SequenceBuildReport).

    task_path : the task file, or a ``graspdb.task.Task`` already read.
    max_repair : [m] accepted repair distance for the task's meshes (``parts.load_part``).
    """
    from graspdb.store import part_by_geometry, read_pieces
    from graspdb.task import Task, load_task

    params = params or BuildParams()
    gripper = panda_hand()
    task = task_path if isinstance(task_path, Task) else load_task(task_path)
    if task.multi:  # graspdb-task/2: the parts and the disassembly graph
        from graspdb.sequence_build import build_sequence_task

        return build_sequence_task(
            db, task, params, force=force, progress=progress, on_report=on_report,
            max_repair=max_repair, gripper=gripper,
        )  # fmt: skip
    parts = [load_part(tp.mesh, max_repair=max_repair) for tp in task.parts]
    todo, names, fresh, both, excess = [], [], {}, [], []
    for part in parts:
        with db.session() as s:
            stored = part_by_geometry(s, part.geometry_sha256)
            kept = stored is not None and (
                stored.name != part.name  # the same shape under another name: reuse it
                or (stored.build_key == build_key(part, gripper, params) and not force)
            )
            if kept:
                both.append(read_pieces(s, stored.id))
                excess.append(stored.pieces_excess or 0.0)
        if stored is not None and stored.name != part.name:
            names.append(stored.name)
            continue
        names.append(part.name)
        todo.append(part)  # an unchanged one is reported as such by build_parts
        if not kept:
            fresh[part.name] = decomposition(
                part, seed=params.seed, threshold=params.coacd_threshold
            )
            both.append(fresh[part.name].pieces)
            excess.append(fresh[part.name].excess)
    # Refuse an interpenetrating relative pose, or one that gravity cannot hold, before
    # anything is written. The pieces are only as exact as measured: that much more
    # overlap than INTERPENETRATION_MAX may be theirs, not the parts'.
    deepest = tol.INTERPENETRATION_MAX + sum(excess)
    check_relative(both[0], both[1], task.relative, max_depth=deepest, names=(names[0], names[1]))
    stable = [stable_placements(p.mesh, p.com, min_margin=params.min_margin) for p in parts]
    check_supported(parts[0], parts[1], task.relative, both[0], both[1], *stable)
    reports = build_parts(
        db,
        todo,
        params,
        gripper=gripper,
        force=force,
        progress=progress,
        on_report=on_report,
        pieces=fresh,
    )
    pair = build_pair(db, names[0], names[1], task.relative, force=force)
    return TaskBuildReport(reports, pair)
