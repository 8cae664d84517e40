"""What tasks ask the builder for: their parts, their pairs, and checks of their poses.

A task names two mesh files and B's pose in A's frame. Its parts are named by their
file stems, or reuse a stored part with the same geometry under another name (which is
then built for the task's gripper, if it has no grasps for it yet). Two task parts of
one geometry (one file twice, or two files of one shape) are two copies of one stored
part: the pair is of that part with itself, checked like any other. Before
anything is written, each task's relative pose is refused if the parts interpenetrate
(``graspdb.geometry.sweep.check_relative``, allowing for the measured excess of their convex
pieces) or if gravity cannot hold it in any stable placement of either part
(``graspdb.pairs.assembly.check_supported``). The convex pieces computed for these checks
are handed to the part builds, so that none is computed twice.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from graspdb import tolerances as tol
from graspdb.build.buildplan import PairRequest
from graspdb.build.fanout import SerialExecutor, part_task, transport_part
from graspdb.build.partrows import BuildParams, pieces_current
from graspdb.build.partsource import check_one_mesh_per_name, stored_part
from graspdb.errors import BuildError, GraspdbError
from graspdb.geometry.decompose import Decomposition
from graspdb.geometry.sweep import check_relative
from graspdb.grippers.gripper import Gripper
from graspdb.offers.placements import stable_placements
from graspdb.pairs.assembly import check_supported
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.parts.part import Part, decomposition, load_part
from graspdb.parts.task import Task
from graspdb.store import Database, PartRows, part_by_geometry, read_pieces
from graspdb.transforms import Piece, check_rigid


class _Shape:
    """One geometry the tasks use: its part (as loaded), stored name, pieces, excess."""

    def __init__(self, part: Part, name: str, pieces: list[Piece] | None, excess: float, new=False):
        self.part, self.name, self.pieces, self.excess = part, name, pieces, excess
        self.new = new  # no part of this name or geometry is stored: built whole
        self.placements = None  # its stable placements, once known

    def stable(self, params: BuildParams):
        """The part's stable placements (as its build computes them)."""
        if self.placements is None:
            self.placements = stable_placements(
                self.part.mesh, self.part.com, min_margin=params.min_margin
            )
        return self.placements


def task_request(
    db: Database,
    tasks: Sequence[Task],
    params: BuildParams | None = None,
    *,
    force: bool = False,
    max_repair: float | None = None,
    executor=None,
    gripper: Gripper | None = None,
) -> tuple[list[Part], list[PairRequest], dict[str, Decomposition]]:
    """What tasks need: (parts to build, pair requests, decompositions computed here).

    tasks : the tasks, read (``graspdb.parts.task.load_task``).
    The pieces depend on the part's parameters only (``partrows.part_key``), not on the
    gripper: stored ones are reused whatever gripper is built (unless ``force``).
    max_repair : [m] accepted repair distance for the tasks' meshes (``parts.load_part``).
    executor : a ``graspdb.build.fanout`` executor whose ``map`` loads the meshes and computes
        the pieces (on forked processes, ``graspdb.build.localpool``); None: one after another.
    gripper : the gripper the parts will be built for: on a pool, a new part's rows are
        computed with its pieces (``pieces_and_rows``) and handed to the executor.
    Raises TaskError, MeshError, PoseError, and BuildError (two meshes under one name, a
    relative pose that interpenetrates or that gravity cannot hold), all before anything
    is written.
    """
    params = params or BuildParams()
    executor = executor or SerialExecutor()
    read = list(tasks)
    meshes = list(dict.fromkeys(tp.mesh for task in read for tp in task.parts))
    # Loaded (and below, decomposed) at once on a pool; any error is raised by get(),
    # in the order a serial build meets it.
    loads = executor.map(load_part, [(m, None, 1.0, max_repair) for m in meshes])
    pre = dict(zip(meshes, loads, strict=True))
    loaded: dict[Path, Part] = {}
    shapes: dict[str, _Shape] = {}  # geometry sha256 -> its shape
    parts: list[Part] = []
    fresh: list[_Shape] = []
    wanted: list[tuple[Task, _Shape, _Shape]] = []
    with db.session() as s:
        for task in read:
            both = []
            for tp in task.parts:
                if tp.mesh not in loaded:
                    loaded[tp.mesh] = pre[tp.mesh].get()
                part = loaded[tp.mesh]
                geo = part.geometry_sha256
                if geo not in shapes:
                    shapes[geo] = _shape(s, part, parts, params, force)
                    if shapes[geo].pieces is None:
                        fresh.append(shapes[geo])
                both.append(shapes[geo])
            wanted.append((task, both[0], both[1]))
    computed: dict[str, Decomposition] = {}
    # On a pool, a new part's rows are computed with its pieces (what the build's part
    # task computes from them: the executor adopts them), so that each process runs
    # one part's whole build rather than waiting for the others' pieces.
    eager = gripper is not None and executor.eager_parts and len(fresh) >= 2
    spec = gripper.to_dict() if eager else None
    args = [(transport_part(sh.part), params, spec if sh.new else None) for sh in fresh]
    ahead: dict[str, PartRows] = {}  # shape name -> its rows computed ahead
    for sh, out in zip(fresh, executor.map(pieces_and_rows, args), strict=True):
        dec, rows, stable = out.get()
        computed[sh.name], sh.pieces, sh.excess = dec, dec.pieces, dec.excess
        if rows is not None:
            executor.adopt(dec, spec, params, rows)
            if isinstance(rows, PartRows):
                ahead[sh.name] = rows
        if stable is not None:
            sh.placements = stable
    if ahead:  # each pair of two parts computed ahead, on the pool, while poses are checked
        _pairs_ahead(executor, wanted, ahead, spec)
    requests = []
    for task, a, b in wanted:
        _check(task, a, b, params)  # two copies of one shape (a is b) too
        requests.append(PairRequest(a.name, b.name, task.relative, where=task.source))
    return parts, requests, computed


def _pairs_ahead(executor, wanted, ahead: dict[str, PartRows], spec: dict) -> None:
    """Start each task's pair whose two parts' rows were computed ahead (the pair item
    the build plans takes its rows: ``ForkExecutor.pair_ahead``), at the relative pose
    the plan checks it to be, with the plan's default AssemblyParams."""
    todo = []
    for task, a, b in wanted:
        if a.name in ahead and b.name in ahead:
            try:
                rel = check_rigid(task.relative, "the relative pose")
            except GraspdbError:  # the plan refuses it, with its own words
                continue
            todo.append((ahead[a.name], ahead[b.name], rel, spec, AssemblyParams()))
    executor.pairs_ahead(todo)


def pieces_and_rows(part: Part, params: BuildParams, gripper: dict | None):
    """A part's decomposition and, given a gripper (``Gripper.to_dict``), its rows as the
    build's part task computes them on these pieces (``fanout.part_task``: rows or an
    ItemError) and its stable placements (which the rows' build computed: for the pose
    checks); (Decomposition, rows or None, PlacementSet or None). Raises what
    ``decomposition`` raises."""
    dec = decomposition(part, seed=params.seed, threshold=params.coacd_threshold)
    if gripper is None:
        return dec, None, None
    rows = part_task(part, gripper, params, dec)
    try:  # stable_placements' cache: what the rows' build computed
        stable = stable_placements(part.mesh, part.com, min_margin=params.min_margin)
    except GraspdbError:  # raised again by the pose checks, where a serial build does
        stable = None
    return dec, rows, stable


def _shape(s, part: Part, parts: list[Part], params: BuildParams, force: bool) -> _Shape:
    """The shape of a newly seen geometry; appends its part to ``parts`` if it is built."""
    stored = part_by_geometry(s, part.geometry_sha256)
    if stored is not None and stored.name != part.name:
        # the same shape under another name: reuse it (never rebuilt under a second name),
        # built as stored for this gripper's grasps (unchanged if it has them)
        pieces, excess = read_pieces(s, stored.id), stored.pieces_excess or 0.0
        if all(p.name != stored.name for p in parts):
            parts.append(stored_part(s, stored))
        return _Shape(dataclasses.replace(part, name=stored.name), stored.name, pieces, excess)
    check_one_mesh_per_name([*parts, part], "rename one file")
    parts.append(part)
    # same part key: its stored pieces are the ones a build would compute
    if pieces_current(stored, part, params, force):
        return _Shape(part, part.name, read_pieces(s, stored.id), stored.pieces_excess or 0.0)
    return _Shape(part, part.name, None, 0.0, new=stored is None)


def _check(task: Task, a: _Shape, b: _Shape, params: BuildParams) -> None:
    """Refuse the task's relative pose if its parts interpenetrate or would not stay."""
    # The pieces are only as exact as measured: that much more overlap than
    # INTERPENETRATION_MAX may be theirs, not the parts'.
    deepest = tol.INTERPENETRATION_MAX + a.excess + b.excess
    try:
        check_relative(
            a.pieces, b.pieces, task.relative, max_depth=deepest, names=(a.name, b.name),
            meshes=((a.part.vertices, a.part.faces), (b.part.vertices, b.part.faces)),
        )  # fmt: skip
        check_supported(
            a.part, b.part, task.relative, a.pieces, b.pieces, a.stable(params), b.stable(params)
        )
    except BuildError as exc:
        raise BuildError(f"{task.source}: {exc}") from None
