"""Plain records that cross the store boundary: numpy arrays and builtins only.

Readers get ``PartRecord``, ``GraspArrays``, ``PlacementArrays``, ``CandidateRow`` and
``AssemblyRecord`` back. What the builder writes (``PartRows``, ``AssemblyRows``,
``DisassemblyRows`` and their parts) is in ``graspdb.store.rows``: the online path does
not build those classes (each dataclass costs about 1 ms at import). Nothing here
knows about SQL.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class CandidateStatus(StrEnum):
    """Whether an assembly candidate is usable online."""

    OK = "ok"
    REJECTED = "rejected"  # its ``reason`` says why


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
