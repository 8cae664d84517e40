"""What a pair's build needs of each of its parts, from fresh rows or from the store.

A pair's candidates (``graspdb.pairs.assembly.assembly_rows``) need each part's geometry
(vertices, faces), mass properties (centre of mass and volume: gravity, whether the
other part stays and the assembly does not tip), convex pieces and how far they stick
out of the mesh (``pieces_excess``: the overlap allowed at the relative pose), grasps
(with each one's pre-grasp clearance), stable placements and, per placement, the grasps
that clear the table.
Grasps are per gripper: a side holds one gripper's (a part's grasp set, ``grasp_sets``
in its rows, ``PartRecord.grasp_sets`` when stored).
A part built in the same run hands these over as its ``PartRows`` (in memory, or as a
Dask task's result), or, when only a gripper's grasps were built on a stored part, as
its stored side with the new grasps (:class:`GraspSetBuild`); a part built earlier is
read back from the database. Both become
the same :class:`PairSide`, field by field (same values, dtypes and order), so a pair
computed from a part's fresh rows is identical to one computed after a round trip
through the database: a distributed build and a serial one store the same rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from graspdb.errors import BuildError
from graspdb.geometry.sweep import check_relative
from graspdb.grippers.gripper import Gripper
from graspdb.pairs.assembly import assembly_rows, check_supported
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.store import (
    AssemblyRows,
    GraspArrays,
    GraspSetRows,
    PartRecord,
    PartRows,
    PlacementArrays,
    get_grasp_set,
    get_part,
    read_grasps,
    read_pieces,
    read_placements,
)
from graspdb.transforms import Piece


@dataclass(frozen=True, eq=False)
class PairSide:
    """One part as a pair build sees it (plain arrays; ``PartLike`` for assembly_rows).

    vertices : (n, 3) float64 [m];  faces : (m, 3) int64;  com : (3,) [m]
    inertia : (3, 3) per unit density;  volume [m^3]
    pieces : convex pieces [(V (k, 3) float64, F (l, 3) int64)], part frame
    pieces_excess : [m] how far the pieces stick out of the mesh (0 where not measured)
    grasps : GraspArrays whose ids are positions 0..g-1 (database ids mean nothing here),
        clearance (g,) [m] per side included
    placements : PlacementArrays (ids are positions too; ``grasps`` per placement:
        sorted int64 positions of the grasps that clear the table in it)
    """

    name: str
    geometry_sha256: str
    vertices: np.ndarray
    faces: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    volume: float
    pieces: list[Piece]
    pieces_excess: float
    grasps: GraspArrays
    placements: PlacementArrays


def _f8(a, shape) -> np.ndarray:
    return np.array(a, dtype=np.float64).reshape(shape)


def _side(
    name, geometry, vertices, faces, com, inertia, volume, pieces, excess, hand, p0, p1, width,
    quality, clearance, part_in_table, margin, clear,
) -> PairSide:  # fmt: skip
    """The one constructor both sources go through: copies, fixed dtypes and shapes."""
    g, k = len(width), len(margin)
    grasps = GraspArrays(
        ids=np.arange(g, dtype=np.int64),
        hand_in_part=_f8(hand, (g, 4, 4)),
        p0=_f8(p0, (g, 3)),
        p1=_f8(p1, (g, 3)),
        width=_f8(width, (g,)),
        quality=_f8(quality, (g,)),
        clearance=_f8(clearance, (g,)),
    )
    placements = PlacementArrays(
        ids=np.arange(k, dtype=np.int64),
        part_in_table=_f8(part_in_table, (k, 4, 4)),
        margin=_f8(margin, (k,)),
        grasps=[np.sort(np.asarray(c, dtype=np.int64).reshape(-1)) for c in clear],
    )
    return PairSide(
        name=name,
        geometry_sha256=geometry,
        vertices=_f8(vertices, (-1, 3)),
        faces=np.array(faces, dtype=np.int64).reshape(-1, 3),
        com=_f8(com, (3,)),
        inertia=_f8(inertia, (3, 3)),
        volume=float(volume),
        pieces=[(_f8(v, (-1, 3)), np.array(f, dtype=np.int64).reshape(-1, 3)) for v, f in pieces],
        pieces_excess=float(excess or 0.0),  # None: stored before it was measured (0005)
        grasps=grasps,
        placements=placements,
    )


@dataclass(frozen=True, eq=False)
class GraspSetBuild:
    """A gripper's grasps built on a stored part: the part's stored side (its pieces and
    placements; its grasps are not these) and the new set's rows."""

    base: PairSide
    rows: GraspSetRows


def _pick(sets: list[GraspSetRows], gripper: Gripper | str | None, name: str) -> GraspSetRows:
    """The set for a gripper (a Gripper, a name or a digest; None: the first)."""
    if gripper is None:
        return sets[0]
    key = gripper.digest() if isinstance(gripper, Gripper) else gripper
    for gs in sets:
        if key in (gs.gripper.digest, gs.gripper.name):
            return gs
    raise BuildError(f"part {name!r} was built without grasps for that gripper")


def side_from_rows(rows: PartRows, gripper: Gripper | str | None = None) -> PairSide:
    """A part's side from the rows its build produced (no database involved), with its
    grasps for ``gripper`` (None: the first set built)."""
    gs = _pick(rows.grasp_sets, gripper, rows.name)
    return _side(
        rows.name, rows.geometry_sha256, rows.vertices, rows.faces, rows.com, rows.inertia,
        rows.volume, rows.pieces, rows.pieces_excess, gs.hand_in_part, gs.p0, gs.p1,
        gs.width, gs.quality, gs.clearance, rows.placement_part_in_table,
        rows.placement_margin, gs.placement_grasps,
    )  # fmt: skip


def side_from_set(built: GraspSetBuild) -> PairSide:
    """A stored part's side with the grasps of a set just built for it."""
    b, gs = built.base, built.rows
    return _side(
        b.name, b.geometry_sha256, b.vertices, b.faces, b.com, b.inertia, b.volume, b.pieces,
        b.pieces_excess, gs.hand_in_part, gs.p0, gs.p1, gs.width, gs.quality, gs.clearance,
        b.placements.part_in_table, b.placements.margin, gs.placement_grasps,
    )  # fmt: skip


def side_from_store(session: Session, name: str, gripper: Gripper | str | None = None) -> PairSide:
    """A stored part's side, read back from the database, with its grasps for ``gripper``
    (a Gripper, a name or a digest; None: its first set). NotFoundError for an unknown
    part or a gripper it has no grasps for; BuildError when its grasps are for another
    version of the gripper (a Gripper whose digest differs)."""
    return side_from_record(session, get_part(session, name), gripper)


def grasp_set_for(rec: PartRecord, gripper: Gripper | str):
    """A stored part's grasp set for ``gripper`` (a name, or a Gripper whose digest its
    grasps must have been built for). NotFoundError when it has none for that name;
    BuildError when they were built for another version of the gripper."""
    name = gripper.name if isinstance(gripper, Gripper) else gripper
    gs = get_grasp_set(rec, name)
    if isinstance(gripper, Gripper) and gs.gripper_digest != gripper.digest():
        raise BuildError(
            f"the grasps of {rec.name} for {name!r} were built for another version of it: "
            f"rebuild the part (graspdb build --gripper {name} --part {rec.name})"
        )
    return gs


def side_from_record(
    session: Session, rec: PartRecord, gripper: Gripper | str | None = None
) -> PairSide:
    """A stored part's side, its grasps (for ``gripper``, as ``side_from_store``),
    placements and pieces read from the database; with ``gripper=False`` its side without
    grasps (its placements with empty grasp lists)."""
    if gripper is False:
        g = GraspArrays(
            ids=np.zeros(0, dtype=np.int64), hand_in_part=np.zeros((0, 4, 4)),
            p0=np.zeros((0, 3)), p1=np.zeros((0, 3)), width=np.zeros(0),
            quality=np.zeros(0), clearance=np.zeros(0),
        )  # fmt: skip
        pl = read_placements(session, rec.id)
    else:
        g = read_grasps(session, grasp_set_for(rec, gripper).id)
        pl = read_placements(session, rec.id, g)
    return _side(
        rec.name, rec.geometry_sha256, rec.vertices, rec.faces, rec.com, rec.inertia,
        rec.volume, read_pieces(session, rec.id), rec.pieces_excess, g.hand_in_part, g.p0,
        g.p1, g.width, g.quality, g.clearance, pl.part_in_table, pl.margin, pl.grasps,
    )  # fmt: skip


def pair_rows(
    a: PairSide,
    b: PairSide,
    relative: np.ndarray,
    gripper: Gripper,
    params: AssemblyParams | None = None,
) -> AssemblyRows:
    """Every assembly candidate of (A, B) at ``relative (4, 4)`` (B's frame in A's).

    Raises BuildError, as a task's build does before writing anything, when the parts
    interpenetrate at ``relative`` (by more than ``max_penetration`` plus their pieces'
    measured excess) or when gravity cannot hold B there in any stable placement of
    either part (``assembly.check_supported``): such a pair has no usable candidate and
    is reported failed instead of stored.
    """
    params = params or AssemblyParams()
    deepest = params.max_penetration + a.pieces_excess + b.pieces_excess
    meshes = ((a.vertices, a.faces), (b.vertices, b.faces))
    check_relative(
        a.pieces, b.pieces, relative, max_depth=deepest, names=(a.name, b.name), meshes=meshes
    )
    check_supported(a, b, relative, a.pieces, b.pieces, a.placements, b.placements)
    rows = assembly_rows(
        a, b, relative, gripper, a.placements, b.placements, a.grasps, b.grasps,
        a.placements.grasps, b.placements.grasps, a.pieces, b.pieces, params,
    )  # fmt: skip
    rows.gripper_digest = gripper.digest()  # the grasp sets its candidates index
    return rows
