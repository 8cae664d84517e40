"""A task resolved against the database: the parts' stored grasps, placements and
convex pieces, the pair's assembly candidates, and the robot.

Parts are found by the sha256 of their mesh file (then, for a file not stored as it is,
of their geometry), so a task may name its mesh files anything; their grasps are those of
the gripper the task's robot names (``RobotSpec.gripper``), and so are the pair's
candidates. Reading a stored part needs no mesh library: the online path never imports
trimesh. When something is missing (a part, its grasps for this gripper, the pair) the
NotFoundError carries the ``graspdb build`` command that makes it.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspdb.errors import NotFoundError, TaskError
from graspdb.grippers.gripper import Gripper
from graspdb.parts.task import Task, resting_error
from graspdb.store import (
    CandidateRow,
    Database,
    GraspArrays,
    GraspSetRecord,
    PartRecord,
    PlacementArrays,
    reads,
)
from planner.robot.arm import RobotSpec
from planner.robot.robots import robot_spec


@dataclass(eq=False)
class PartData:
    """One task part with everything stored about it.

    name : the task's name ('A' or 'B', or a format-2 name);  record : the stored part
    (copies of one shape are PartData of their own sharing one record and its arrays)
    grasp_set : which of its grasp sets ``grasps`` are (the robot's gripper's)
    mesh_path : absolute path (None for service requests naming stored parts)
    initial : (4, 4) world pose;  pieces : convex pieces in the part frame
    """

    name: str
    record: PartRecord
    grasp_set: GraspSetRecord
    mesh_path: Path | None
    file_sha256: str
    initial: np.ndarray
    grasps: GraspArrays
    placements: PlacementArrays
    pieces: list[tuple[np.ndarray, np.ndarray]]


@dataclass(eq=False)
class Problem:
    task: Task
    spec: RobotSpec
    parts: dict[str, PartData]  # by task name, A then B
    candidates: list[CandidateRow]
    assembly_id: int
    gripper: Gripper  # the record the stored grasps were made for

    @property
    def names(self) -> list[str]:
        return list(self.parts)


def build_command(task: Task, gripper: str | None = None, parts=()) -> list[str]:
    """The ``graspdb`` arguments that build what ``task`` needs: ``build --task`` for a
    task with mesh files (it builds for the task's robot's gripper); for one that names
    stored parts (a service request), ``build --gripper G --part NAME...`` builds their
    grasps for ``gripper`` from their stored meshes."""
    if gripper is None or all(tp.mesh is not None for tp in task.parts):
        return ["build", "--task", task.source]
    return ["build", "--gripper", gripper, *(a for p in parts for a in ("--part", p))]


def mesh_cache_dir() -> Path:
    """Where stored meshes are written for plans of tasks that name stored parts."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "graspdb" / "meshes"


def export_mesh(rec: PartRecord, source: bytes | None = None) -> Path:
    """A stored part's mesh as a file named by its geometry sha256 (written once).

    source : the mesh file as given, when stored: written as it is, so the plan
    reports the original sha256; otherwise a binary STL of the stored geometry.
    """
    import trimesh  # heavy (and optional online): only a stored part's mesh written out

    suffix = Path(rec.source_name).suffix.lower() if source else ".stl"
    path = mesh_cache_dir() / f"{rec.geometry_sha256}{suffix or '.stl'}"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        if source:
            tmp.write_bytes(source)
        else:
            trimesh.Trimesh(rec.vertices, rec.faces, process=False).export(tmp, file_type="stl")
        os.replace(tmp, path)  # atomic: concurrent workers never see half a file
    return path


def _load_stored(db: Database, task: Task, tp) -> tuple[PartRecord, str | None]:
    """(record, file sha256) of a task part: by its mesh file's sha256, else by the
    geometry of the mesh (loaded and repaired as the builder does), or by stored name."""
    if tp.mesh is None:
        with db.read() as c:
            return reads.get_part(c, tp.stored), None
    try:
        data = tp.mesh.read_bytes()
    except OSError as exc:
        raise TaskError(f"parts.{tp.name}.mesh: cannot read {tp.mesh} ({exc.strerror})") from None
    file_sha = hashlib.sha256(data).hexdigest()
    with db.read() as c:
        rec = reads.part_by_file(c, file_sha)
    if rec is None:  # the same shape stored from another file or format
        from graspdb.parts.part import parse_part  # heavy (trimesh): only an unknown file

        part = parse_part(data, tp.mesh.name, tp.mesh.stem, max_repair=math.inf)
        with db.read() as c:
            rec = reads.part_by_geometry(c, part.geometry_sha256)
    if rec is None:
        raise NotFoundError(
            f"part {tp.name} ({tp.mesh.name}) is not in the database",
            command=build_command(task),
        )
    return rec, file_sha


# Stored rows never change under the same id and build key (a rebuild deletes and
# inserts anew), so what a long-running worker read for one query serves the next
# ones without any invalidation. Arrays are made read-only: the planner only reads.
_CACHE: OrderedDict = OrderedDict()
_CACHE_SIZE = 32


def _cached(key: tuple, load):
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    value = load()
    _CACHE[key] = value
    if len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return value


def _freeze(obj):
    """Make every numpy array reachable from obj (dataclasses, lists, tuples) read-only."""
    if isinstance(obj, np.ndarray):
        obj.setflags(write=False)
    elif isinstance(obj, list | tuple):
        for x in obj:
            _freeze(x)
    elif hasattr(obj, "__dataclass_fields__"):
        for name in obj.__dataclass_fields__:
            _freeze(getattr(obj, name))
    return obj


def _read_part(db: Database, part_id: int, set_id: int):
    with db.read() as c:
        grasps = reads.read_grasps(c, set_id)
        return _freeze(
            (grasps, reads.read_placements(c, part_id, grasps), reads.read_pieces(c, part_id))
        )


def _read_candidates(db: Database, assembly_id: int):
    with db.read() as c:
        return reads.read_candidates(c, assembly_id)


def _export(db: Database, rec: PartRecord) -> tuple[Path, str]:
    with db.read() as c:
        source = reads.read_source(c, rec.id)
    path = export_mesh(rec, source)
    return path, hashlib.sha256(path.read_bytes()).hexdigest()


def load_parts(db: Database, task: Task) -> tuple[RobotSpec, dict[str, PartData], Gripper]:
    """The task's robot, its stored parts by task name (initial poses checked, in the
    task's order) and the gripper they were built for."""
    spec = robot_spec(task.robot_model)
    if task.robot_start is not None and len(task.robot_start) != len(spec.arm_joints):
        raise TaskError(
            f"robot.start has {len(task.robot_start)} values; the {task.robot_model} arm has "
            f"{len(spec.arm_joints)} joints ({', '.join(spec.arm_joints)})"
        )
    parts: dict[str, PartData] = {}
    # Copies of one part name one file (or stored part): it is read and resolved once.
    found: dict[object, tuple[PartRecord, str | None]] = {}
    records = []
    for tp in task.parts:
        key = tp.mesh or ("stored", tp.stored)
        if key not in found:
            found[key] = _load_stored(db, task, tp)
        records.append((tp, *found[key]))
    missing = [rec.name for _, rec, _ in records if rec.grasp_set(spec.gripper) is None]
    if missing:
        has = sorted({g for _, rec, _ in records for g in rec.grippers})
        raise NotFoundError(
            f"the task's robot ({spec.name}) grasps with {spec.gripper!r}, and "
            f"{' and '.join(missing)} {'has' if len(missing) == 1 else 'have'} no grasps for "
            f"it in the database (grasps for {', '.join(map(repr, has)) or 'no gripper'})",
            command=build_command(task, spec.gripper, [rec.name for _, rec, _ in records]),
        )
    for tp, rec, file_sha in records:
        gs = rec.grasp_set(spec.gripper)
        mesh_path = tp.mesh
        if mesh_path is None:  # a stored part named by a service request
            mesh_path, file_sha = _cached(
                ("mesh", db.url, rec.id, rec.build_key), lambda rec=rec: _export(db, rec)
            )
        why = resting_error(rec.vertices, rec.com, tp.initial, task.table)
        if why:
            raise TaskError(f"part {tp.name}'s initial pose does not rest on the table: {why}")
        grasps, placements, pieces = _cached(
            ("part", db.url, rec.id, rec.build_key, gs.id, gs.build_key),
            lambda rec=rec, gs=gs: _read_part(db, rec.id, gs.id),
        )
        parts[tp.name] = PartData(
            name=tp.name,
            record=rec,
            grasp_set=gs,
            mesh_path=mesh_path,
            file_sha256=file_sha,
            initial=tp.initial,
            grasps=grasps,
            placements=placements,
            pieces=pieces,
        )
    sets = [p.grasp_set for p in parts.values()]
    names = [p.record.name for p in parts.values()]
    if len({g.gripper_digest for g in sets}) != 1:
        raise NotFoundError(
            f"the grasps of {' and '.join(names)} for {spec.gripper!r} were built for "
            "different versions of it",
            command=build_command(task, spec.gripper, names) + ["--force"],
        )
    digest = sets[0].gripper_digest
    gripper = _cached(("gripper", db.url, digest), lambda: _read_gripper(db, digest))
    if gripper.hand_link not in (None, spec.ee_link):
        raise TaskError(
            f"gripper {gripper.name!r} is mounted at {gripper.hand_link!r}, but the "
            f"{spec.name} robot's hand frame is {spec.ee_link!r}"
        )
    return spec, parts, gripper


def load_problem(db: Database, task: Task) -> Problem:
    """Resolve a task: robot, stored parts (initial poses checked) and candidates, all
    read in one read transaction (one connection, one snapshot: ``Database.read``)."""
    with db.read():
        return _load_problem(db, task)


def _load_problem(db: Database, task: Task) -> Problem:
    spec, parts, gripper = load_parts(db, task)
    digest = next(iter(parts.values())).grasp_set.gripper_digest  # one for all (load_parts)
    a, b = (parts[tp.name].record.name for tp in task.parts)
    with db.read() as c:
        asm = reads.find_assembly(c, a, b, task.relative, gripper=digest)
    if asm is None:
        raise NotFoundError(
            f"the assembly of {a} and {b} at this relative pose is not in the database "
            f"for {spec.gripper!r}",
            command=build_command(task),
        )
    # Candidates index into both parts' grasps: key them by both builds too (SQLite may
    # reuse a deleted row's id, and the assembly key does not cover the part builds).
    builds = tuple((p.record.build_key, p.grasp_set.build_key) for p in parts.values())
    candidates = _cached(
        ("candidates", db.url, asm.id, asm.key, builds),
        lambda: _freeze(_read_candidates(db, asm.id)),
    )
    return Problem(task, spec, parts, candidates, asm.id, gripper)


def _read_gripper(db: Database, digest: str) -> Gripper:
    with db.read() as c:
        return Gripper.from_dict(reads.read_gripper(c, digest))
