"""Plain records that cross the store boundary: numpy arrays and builtins only.

The builder produces ``PartRows`` (a pure function of its inputs); the store
writes them in one transaction. Readers get ``PartRecord``, ``GraspArrays`` and
``PlacementArrays`` back. Nothing here knows about SQL.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


class CandidateStatus(StrEnum):
    """Whether an assembly candidate is usable online."""

    OK = "ok"
    REJECTED = "rejected"  # its ``reason`` says why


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


@dataclass(frozen=True, eq=False)
class GraspSetRecord:
    """A stored grasp set: which gripper, how it was built, how many grasps."""

    id: int
    gripper_name: str
    gripper_digest: str
    build_key: str
    params: dict
    n_grasps: int
    build_seconds: float


@dataclass(frozen=True, eq=False)
class PartRecord:
    """A stored part (without its grasps and placements; read those separately).

    grasp_sets : its grasps per gripper (``grasp_set`` picks one), in build order
    """

    id: int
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
    n_placements: int
    build_seconds: float
    grasp_sets: tuple[GraspSetRecord, ...] = ()
    repair: dict | None = None  # RepairReport.to_dict(); None: stored before it was kept
    pieces_method: str | None = None  # how the convex pieces were made (None: before 0005)
    pieces_excess: float | None = None  # [m] the pieces stick out of the mesh this much
    pieces_deficit: float | None = None  # [m] the mesh sticks out of the pieces this much

    @property
    def grippers(self) -> list[str]:
        """The names of the grippers this part has grasps for, in build order."""
        return [g.gripper_name for g in self.grasp_sets]

    def grasp_set(self, gripper: str | None = None) -> GraspSetRecord | None:
        """The set for a gripper (its name or digest); None: the only set, or the first
        built when there are several. None when there is no such set."""
        if gripper is None:
            return self.grasp_sets[0] if self.grasp_sets else None
        for g in self.grasp_sets:
            if gripper in (g.gripper_name, g.gripper_digest):
                return g
        return None


@dataclass(frozen=True, eq=False)
class GraspArrays:
    """A part's grasps, ordered by idx (best quality first).

    ids : (g,) int64 database ids;  hand_in_part : (g, 4, 4)
    p0, p1 : (g, 3) contacts [m];  width : (g,) [m];  quality : (g,)
    clearance : (g,) [m] per side: the hand opens to width / 2 + this before closing
    set_id : the grasp set's database id (0: not read from a database)
    """

    ids: np.ndarray
    hand_in_part: np.ndarray
    p0: np.ndarray
    p1: np.ndarray
    width: np.ndarray
    quality: np.ndarray
    clearance: np.ndarray
    set_id: int = 0

    def __len__(self) -> int:
        return len(self.ids)

    def index_of(self, grasp_ids: np.ndarray) -> np.ndarray:
        """Positions in these arrays of the given database ids: (m,) int64."""
        order = np.argsort(self.ids)
        pos = np.searchsorted(self.ids, grasp_ids, sorter=order)
        return order[pos]


@dataclass(frozen=True, eq=False)
class PlacementArrays:
    """A part's stable placements, ordered by idx.

    ids : (k,) int64;  part_in_table : (k, 4, 4);  margin : (k,) [m]
    grasps : k arrays of positions into the part's GraspArrays
    """

    ids: np.ndarray
    part_in_table: np.ndarray
    margin: np.ndarray
    grasps: list[np.ndarray]

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(eq=False)
class CandidateRow:
    """One assembly candidate: a base choice, a base placement and an insertion direction.

    All poses are in the *table frame* of the goal: z up, origin on the table top
    directly below the base's mesh origin (the query adds a yaw and the (x_a, y_a)
    translation). ``direction`` (3,) is the unit retraction direction: the other
    part's retracted pose is its assembled pose translated by
    ``retract_distance * direction``; it is inserted along ``-direction``.

    status : CandidateStatus.OK or REJECTED (then ``reason`` says why, and the grasp arrays
    may be empty). other_grasps : indices into the other part's grasps valid at
    both the retracted and assembled pose; base_grasps : indices into the base's
    grasps usable in its goal placement.
    """

    base: str  # 'A' or 'B': which part of the pair is the base
    placement_idx: int  # index into the base part's placements
    status: CandidateStatus
    reason: str
    direction: np.ndarray  # (3,)
    retract_distance: float  # [m]
    base_pose: np.ndarray  # (4, 4)
    assembled_pose: np.ndarray  # (4, 4) the other part, assembled
    retracted_pose: np.ndarray  # (4, 4) the other part, retracted
    other_grasps: np.ndarray  # (m,) int64
    base_grasps: np.ndarray  # (n,) int64
    score: float = 0.0  # ordering heuristic (higher first), see graspdb/pairs/assembly.py


@dataclass(frozen=True, eq=False)
class AssemblyRecord:
    """A stored pair: B's pose in A's frame (``relative`` (4, 4)), its build key and
    parameters, and the gripper whose grasps its candidates use."""

    id: int
    part_a: str
    part_b: str
    relative: np.ndarray
    key: str
    params: dict
    penetration: float
    n_candidates: int
    n_accepted: int
    build_seconds: float
    gripper_name: str = ""
    gripper_digest: str = ""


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
