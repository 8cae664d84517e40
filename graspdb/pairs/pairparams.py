"""What a pair's build reads and is keyed by: its inputs' shapes, parameters and key.

The assembly candidates of a pair (:mod:`graspdb.pairs.assembly`) are computed from parts,
placements and grasps that may be freshly built or read back from the store: the
protocols here (``PartLike``, ``PlacementsLike``, ``GraspsLike``) say what is used of
them. ``AssemblyParams`` are the pair build's parameters, and ``assembly_key`` the key
of its rows (both geometries, the relative pose, the gripper, the parameters and
:data:`ASSEMBLY_VERSION`), by which ``graspdb.build.buildplan`` tells a stored pair unchanged
without computing it. Lengths in metres, poses 4x4 float64.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import BuildError

# Bump when the candidates' algorithm (graspdb.pairs.assembly) changes what it stores: every
# pair's key changes.
ASSEMBLY_VERSION = "3"  # 2: gravity (support, tipping), exact pieces, per-grasp clearance;
# 3: sweeps on the meshes where the pieces bulge past CAD_CONTACT_TOL (exact_sweep)


class PartLike(Protocol):
    """What is used of a part (``graspdb.parts.part.Part`` or a stored ``PartRecord``)."""

    name: str
    vertices: np.ndarray  # (n, 3) part frame [m]
    faces: np.ndarray  # (m, 3)

    @property
    def com(self) -> np.ndarray: ...  # (3,) centre of mass, part frame [m]

    @property
    def volume(self) -> float: ...  # [m^3]

    @property
    def geometry_sha256(self) -> str: ...


class PlacementsLike(Protocol):
    """``PlacementSet`` or ``PlacementArrays``: part_in_table (k, 4, 4), margin (k,) [m]."""

    part_in_table: np.ndarray
    margin: np.ndarray


class GraspsLike(Protocol):
    """``GraspSet`` or ``GraspArrays``: hand_in_part (g, 4, 4), width (g,) [m],
    clearance (g,) [m] per side before closing."""

    hand_in_part: np.ndarray
    width: np.ndarray
    clearance: np.ndarray


@dataclass(frozen=True)
class AssemblyParams:
    """Parameters of a pair build (all of them enter the key)."""

    n_directions: int = tol.INSERTION_DIRECTIONS  # Fibonacci sphere points (plus 6 axes)
    max_directions: int = tol.ASSEMBLY_MAX_DIRECTIONS  # kept per base placement
    direction_dedup: float = tol.ASSEMBLY_DIRECTION_DEDUP  # [rad] near-duplicate directions
    contact_tol: float = tol.SWEEP_CONTACT_TOL  # [m] sweep penetration that is still contact
    clear_gap: float = tol.PLANNING_MARGIN  # [m] the retracted part is this far from the base
    retract_extra: float = tol.RETRACT_MIN_CLEAR  # [m] swept beyond the clear distance
    retract_min: float = tol.RETRACT_DISTANCE  # [m] shortest retract distance
    max_penetration: float = tol.INTERPENETRATION_MAX  # [m] assembled overlap refused beyond
    table_tol: float = tol.ASSEMBLY_TABLE_TOL  # [m] the other part may dip this far below z = 0
    table_clearance: float = tol.TABLE_CLEARANCE  # [m] the hand stays this far above the table

    def __post_init__(self) -> None:
        if self.n_directions < 0 or self.max_directions < 1:
            raise BuildError(
                f"assembly needs n_directions >= 0 and max_directions >= 1 "
                f"(got {self.n_directions}, {self.max_directions})"
            )
        for name in ("contact_tol", "clear_gap", "retract_extra", "retract_min", "table_tol"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise BuildError(f"assembly parameter {name} must be >= 0, got {v}")

    def to_dict(self) -> dict:
        return asdict(self)


def assembly_key(
    geometry_a: str,
    geometry_b: str,
    relative: np.ndarray,
    params: AssemblyParams,
    gripper_digest: str = "",
) -> str:
    """sha256 over both geometry sha256s, the relative pose rounded to 1e-9 (negative zero
    folded), the gripper digest, the parameters and :data:`ASSEMBLY_VERSION`."""
    rel = np.round(np.asarray(relative, dtype=np.float64), 9) + 0.0
    blob = json.dumps(
        dict(
            a=geometry_a,
            b=geometry_b,
            relative=rel.tolist(),
            gripper=gripper_digest,
            params=params.to_dict(),
            version=ASSEMBLY_VERSION,
        ),
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()
