"""One part's rows: what ``graspdb build`` stores for a part, and the keys it is known by.

``part_rows`` computes everything stored for one part (its convex pieces, stable
placements and, per gripper, its grasps and the ones usable in each placement,
``grasp_set_rows``) from the part, the gripper and the parameters (``BuildParams``),
touching no database, so builds fan out over workers (``graspdb.build.fanout``). ``part_key``
(pieces and placements) and ``build_key`` (one gripper's grasps) are what tells a
stored part unchanged (``graspdb.build.buildplan``); ``BUILDER_VERSION`` enters both.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.decompose import Decomposition
from graspdb.grippers.gripper import Gripper
from graspdb.offers.grasps import plan_grasps
from graspdb.offers.placements import grasps_clearing_table, stable_placements
from graspdb.parts.part import Part, decomposition
from graspdb.store import GraspSetRows, GripperRow, PartRows

# Bump when an algorithm changes what it stores: every part's build key changes
# and ``graspdb build`` rebuilds it instead of reporting it unchanged.
BUILDER_VERSION = "4"  # 2: exact convex pieces, repaired meshes; 3: grasps at pad depths,
# exact pieces of curved parts within DECOMPOSE_NEAR_CONVEX (no coacd); 4: the sweep's
# Minkowski planes from the pieces' Gauss maps (retract distances differ by rounding)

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


def pieces_current(stored, part: Part, params: BuildParams, force: bool = False) -> bool:
    """Whether a stored part (its ``PartRecord``, or None) holds what a build of ``part``
    with ``params`` would compute whatever the gripper (its pieces, placements): the same
    part key, and no ``force``. The one place a build decides to keep them."""
    return stored is not None and not force and stored.build_key == part_key(part, params)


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
        placements=np.asarray(placement_poses),  # where fingertip pinches are needed
        table_clearance=params.table_clearance,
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
