"""What the builder writes, as plain records (numpy arrays and builtins only): ``PartRows``
for a part (a pure function of its inputs), ``AssemblyRows`` for a pair and
``DisassemblyRows`` for an assembly of N parts; the store writes each in one transaction.
What is read back is in ``graspdb.store.records``. Nothing here knows about SQL.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from graspdb.store.records import CandidateRow, CandidateStatus


@dataclass(frozen=True, eq=False)
class GripperRow:
    name: str
    digest: str
    spec: dict


@dataclass(eq=False)
class GraspSetRows:
    """A part's grasps for one gripper.

    gripper : the gripper;  build_key : sha256(geometry, gripper, params, code)
    hand_in_part : (g, 4, 4);  p0, p1 : (g, 3) [m];  width : (g,) jaw gap at the contacts [m]
    quality : (g,);  clearance : (g,) pre-grasp clearance per side [m]
    placement_grasps : one array of grasp indices per placement of the part (its g_p)
    """

    gripper: GripperRow
    build_key: str
    params: dict
    hand_in_part: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    width: np.ndarray
    quality: np.ndarray
    clearance: np.ndarray
    placement_grasps: list[np.ndarray]
    build_seconds: float = 0.0
    timings: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.width)


@dataclass(eq=False)
class PartRows:
    """Everything stored for one part that does not depend on the gripper, and the grasps
    of the gripper it is being built for (``grasp_sets``; more than one when a rebuild of
    the part rebuilds the grasps of every gripper it held).

    vertices : (n, 3) float64 [m];  faces : (m, 3) int64
    com : (3,) [m];  inertia : (3, 3) per unit density
    pieces : [(vertices (k, 3) float64, faces (l, 3) int64)], part frame
    placement_part_in_table : (k, 4, 4);  placement_margin : (k,) [m]
    build_key : sha256(geometry, the part's parameters, code)
    """

    name: str
    geometry_sha256: str
    file_sha256: str
    source_name: str
    scale: float
    vertices: np.ndarray
    faces: np.ndarray
    volume: float
    com: np.ndarray
    inertia: np.ndarray
    params: dict
    build_key: str
    repaired: str
    pieces: list[tuple[np.ndarray, np.ndarray]]
    placement_part_in_table: np.ndarray
    placement_margin: np.ndarray
    grasp_sets: list[GraspSetRows] = field(default_factory=list)
    build_seconds: float = 0.0
    timings: dict = field(default_factory=dict)
    source_bytes: bytes = b""  # the mesh file as given
    repair_json: str | None = None  # graspdb.parts.repair.RepairReport.to_json()
    pieces_method: str | None = None  # graspdb.geometry.decompose.Decomposition.method
    pieces_excess: float | None = None  # [m] pieces outside the mesh, at most
    pieces_deficit: float | None = None  # [m] mesh outside the pieces, at most


@dataclass(eq=False)
class AssemblyRows:
    """Everything stored for one ordered pair (A, B), relative pose and gripper.

    relative : (4, 4) pose of B's mesh frame in A's. ``candidates`` are in the
    order the planner should try them: accepted first (by score), then rejected.
    gripper_digest : the gripper whose grasps the candidates use.
    """

    part_a: str
    part_b: str
    relative: np.ndarray
    key: str
    params: dict
    candidates: list[CandidateRow]
    penetration: float = 0.0  # [m] deepest overlap of A and B at the relative pose
    build_seconds: float = 0.0
    gripper_digest: str = ""
    # what was taken as contact (CAD_CONTACT_TOL), one line each; reported, not stored
    contacts: list[str] = field(default_factory=list)


# ------------------------------------------------------------------ disassemblies


@dataclass(eq=False)
class RemovalRow:
    """One way to take a part out of a sub-assembly (in assembly: to put it in).

    direction : (3,) unit, assembly frame: the part leaves along it by
    ``retract_distance`` [m] (and is inserted along its opposite);
    grasps : (n,) int64 positions in the part's grasps valid at both ends of the path
    """

    direction: np.ndarray
    retract_distance: float
    grasps: np.ndarray


@dataclass(eq=False)
class EdgeRow:
    """A removal tried: ``part`` taken out of the sub-assembly ``parent`` (a bit mask over
    the assembly's parts) in stance ``stance``, leaving ``parent`` without it.

    status OK: ``removals`` are its directions, best first (kind 'screw': a threaded part
    unscrewed along its helix, its directions from the thread's start,
    :mod:`graspdb.sequences.screw_removal`). REJECTED: ``reason`` (a
    template in which ``{i}`` names part i) says why and ``kind`` what failed first:
    'blocked' (no free direction), 'falls' (what stays would not stand) or 'grasps'.
    """

    stance: int
    parent: int
    part: int
    status: CandidateStatus
    reason: str
    kind: str
    score: float
    removals: list[RemovalRow] = field(default_factory=list)


@dataclass(eq=False)
class NodeRow:
    """A sub-assembly (bit mask) reached in a stance.

    stands : it stands on the table (``reason``, a template, says why not);
    expanded : its removals were checked;  base : a single part resting in one of its
    stable placements (where an assembly can start);  complete : some chain of removals
    leads from it to a base (so it is on a disassembly sequence)
    """

    stance: int
    mask: int
    stands: bool
    reason: str
    expanded: bool
    base: bool
    complete: bool


@dataclass(eq=False)
class StanceRow:
    """How the whole assembly stands on the table.

    frame : (4, 4) the assembly frame in a table frame (z up, z = 0 the top), with the
    part that defines it (``part``, its placement ``placement``) over the origin.
    bases : [(part, placement)] the parts that rest on the table alone in one of their
    stable placements: where an assembly can start. status REJECTED: ``reason`` (a
    template) says why (the assembly would not stand); searched : its graph was built
    (False: left out by the budget). rests_on : per part of the whole assembly, what it
    rests on (part indices; -1: the table).
    """

    idx: int
    part: int
    placement: int
    frame: np.ndarray
    status: CandidateStatus
    reason: str
    score: float
    bases: list[tuple[int, int]]
    searched: bool
    rests_on: list[list[int]] = field(default_factory=list)  # per part: parts, -1 the table


@dataclass(eq=False)
class DisassemblyRows:
    """Everything stored for one assembly: its parts in canonical order (by geometry
    sha256, then assembled pose: the order of a task's parts does not matter), their
    assembled poses, the stances and the disassembly graph of each searched stance.

    part_names : stored part names;  poses : (4, 4) each, assembly frame.
    key : sha256 of the parts' geometries, build keys and poses, the gripper and the
    parameters;  content : sha256 of the geometries and poses only.
    stats : checks (removals checked), truncated (the budget stopped a search), ...
    """

    key: str
    content: str
    part_names: list[str]
    poses: list[np.ndarray]
    gripper_digest: str
    params: dict
    stances: list[StanceRow]
    nodes: list[NodeRow]
    edges: list[EdgeRow]
    stats: dict = field(default_factory=dict)
    build_seconds: float = 0.0
