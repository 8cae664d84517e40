"""The assembled poses of a graspdb-task/2 assembly: the canonical order of its parts,
its content keys, and the checks of bad input (interpenetrating parts, a part that
touches nothing), shared by the builder and the planner; the parameters of an assembly's
build (``DisassemblyParams``), which enter its key and the checks.

Canonical order: by geometry sha256, then by assembled pose rounded to 1e-9, so the
order and the names of a task's parts change nothing.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import coal
import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import BuildError, TaskError
from graspdb.geometry.convex import coal_convex
from graspdb.geometry.exact_contact import cached_contact
from graspdb.geometry.sweep import penetration_depth
from graspdb.transforms import Piece, check_rigid, inverse, transform_points


@dataclass(frozen=True)
class DisassemblyParams:
    """Parameters of an assembly's build (all of them enter the key)."""

    n_directions: int = tol.INSERTION_DIRECTIONS  # Fibonacci sphere points (plus 6 axes)
    max_directions: int = tol.ASSEMBLY_MAX_DIRECTIONS  # kept per removal
    direction_dedup: float = tol.ASSEMBLY_DIRECTION_DEDUP  # [rad]
    contact_tol: float = tol.SWEEP_CONTACT_TOL  # [m] sweep penetration that is contact
    clear_gap: float = tol.PLANNING_MARGIN  # [m] the retracted part is this far from all
    retract_extra: float = tol.RETRACT_MIN_CLEAR  # [m]
    retract_min: float = tol.RETRACT_DISTANCE  # [m]
    max_penetration: float = tol.INTERPENETRATION_MAX  # [m] assembled overlap refused beyond
    touch_gap: float = tol.ASSEMBLY_TOUCH_GAP  # [m] farther from every part: touches none
    table_tol: float = tol.ASSEMBLY_TABLE_TOL  # [m]
    table_clearance: float = tol.TABLE_CLEARANCE  # [m] the hand stays this far above the table
    nodes_per_part: int = tol.DISASSEMBLY_NODES_PER_PART  # budget (disassembly_search)
    max_stances: int = tol.DISASSEMBLY_MAX_STANCES
    max_checks: int = tol.DISASSEMBLY_MAX_CHECKS

    def __post_init__(self) -> None:
        for name in ("max_directions", "nodes_per_part", "max_stances", "max_checks"):
            if getattr(self, name) < 1:
                raise BuildError(f"disassembly parameter {name} must be >= 1")

    def to_dict(self) -> dict:
        return asdict(self)


class KeyParams(Protocol):
    """The parameters that enter a key (``DisassemblyParams``)."""

    def to_dict(self) -> dict: ...


class CheckParams(Protocol):
    max_penetration: float
    touch_gap: float


# ---------------------------------------------------------------------- keys


def _pose_key(T: np.ndarray) -> tuple:
    return tuple((np.round(np.asarray(T, dtype=np.float64), 9) + 0.0).ravel().tolist())


def canonical_order(geometry: Sequence[str], poses: Sequence[np.ndarray]) -> list[int]:
    """Positions of the parts in canonical order (module doc)."""
    return sorted(range(len(poses)), key=lambda i: (geometry[i], _pose_key(poses[i])))


def content_key(
    geometry: Sequence[str], poses: Sequence[np.ndarray], screws: Sequence | None = None
) -> str:
    """sha256 over the parts' geometries and assembled poses (canonical order), and their
    screw joints (``graspdb.parts.screw.Screw`` or None each, the parts' order) when any: an
    assembly without threads keeps the key it had before screw joints existed."""
    order = canonical_order(geometry, poses)
    entries = [[geometry[i], list(_pose_key(poses[i]))] for i in order]
    if screws is not None and any(s is not None for s in screws):
        for e, i in zip(entries, order, strict=True):
            e.append(None if screws[i] is None else screws[i].to_dict())
    blob = json.dumps(entries)
    return hashlib.sha256(blob.encode()).hexdigest()


def assembly_key(
    geometry: Sequence[str],
    build_keys: Sequence[str],
    poses: Sequence[np.ndarray],
    gripper_digest: str,
    params: KeyParams,
    version: str = "",
    screws: Sequence | None = None,
) -> str:
    """sha256 over the content key, the parts' build keys (the grasps stored per removal
    index into their builds), the gripper, the parameters and the code's ``version``."""
    order = canonical_order(geometry, poses)
    blob = json.dumps(
        dict(
            content=content_key(geometry, poses, screws),
            builds=[build_keys[i] for i in order],
            gripper=gripper_digest,
            params=params.to_dict(),
            version=version,
        ),
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode()).hexdigest()


# ---------------------------------------------------------------------- bad input


def _boxes(pieces: Sequence[Sequence[Piece]], poses: Sequence[np.ndarray]):
    V = [
        np.vstack([transform_points(np.asarray(v, np.float64), T) for v, _ in pcs])
        for pcs, T in zip(pieces, poses, strict=True)
    ]
    return np.array([v.min(axis=0) for v in V]), np.array([v.max(axis=0) for v in V])


def _distance(pa: Sequence[Piece], Ta: np.ndarray, pb: Sequence[Piece], Tb: np.ndarray) -> float:
    """[m] smallest distance between two parts' convex pieces at their poses (< 0: overlap)."""
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    ta = coal.Transform3s(Ta[:3, :3].copy(), Ta[:3, 3].copy())
    tb = coal.Transform3s(Tb[:3, :3].copy(), Tb[:3, 3].copy())
    best = math.inf
    for ga in [coal_convex(v, f) for v, f in pa]:
        for gb in [coal_convex(v, f) for v, f in pb]:
            res.clear()
            best = min(best, float(coal.distance(ga, ta, gb, tb, req, res)))
    return best


def _thread_depth(screws: Sequence | None, i: int, j: int) -> tuple[float, int] | None:
    """(depth, part) of the deeper screw joint of parts i and j, or None: neither threaded."""
    if screws is None:
        return None
    got = [(screws[k].depth, k) for k in (i, j) if screws[k] is not None]
    return max(got) if got else None


def check_assembly(
    names: Sequence[str],
    pieces: Sequence[Sequence[Piece]],
    poses: Sequence[np.ndarray],
    excess: Sequence[float],
    params: CheckParams | None = None,
    meshes: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    screws: Sequence | None = None,
) -> list[str]:
    """TaskError unless the assembled poses are usable: no two parts interpenetrate
    deeper than ``max_penetration`` (plus what their pieces are measured to stick out of
    their meshes), and every part touches another (within ``touch_gap``).

    meshes : each part's closed mesh (V (n, 3), F (m, 3)); given, two parts whose pieces
    overlap by more than INTERPENETRATION_MAX are measured on their meshes
    (:mod:`graspdb.geometry.exact_contact`): up to CAD_CONTACT_TOL is contact, deeper is refused
    with that depth (the pieces' allowance no longer applies).
    Returns what was taken as contact, one line per pair that overlaps (by more than
    CAD_CONTACT_RESOLUTION), as a format-1 pair's build reports it.

    screws : per part its screw joint (``graspdb.parts.screw.Screw``) or None: seated on its
    helix (s = 0), a threaded part may overlap the others by its ``depth`` (the format's
    rule; measured on the meshes), deeper is refused naming the thread."""
    if params is None:
        params = DisassemblyParams()
    poses = [check_rigid(T, f"parts.{n}.assembled") for n, T in zip(names, poses, strict=True)]
    lo, hi = _boxes(pieces, poses)
    n = len(names)
    touching = np.zeros(n, dtype=bool)
    notes = []
    for i in range(n):
        for j in range(i + 1, n):
            gap = np.maximum(lo[j] - hi[i], lo[i] - hi[j])
            if float(np.linalg.norm(np.maximum(gap, 0.0))) > params.touch_gap:
                continue
            rel = inverse(poses[i]) @ poses[j]
            depth = penetration_depth(pieces[i], pieces[j], rel)
            limit = params.max_penetration + excess[i] + excess[j]
            thread = _thread_depth(screws, i, j)
            if thread is not None:
                limit += thread[0]
            if meshes is not None and depth > tol.INTERPENETRATION_MAX:
                c = cached_contact(*meshes[i], *meshes[j], rel)
                if thread is not None and not c.is_contact:
                    if c.depth > max(thread[0], tol.CAD_CONTACT_TOL):
                        raise TaskError(
                            f"the thread of {names[thread[1]]} overlaps "
                            f"{names[j if thread[1] == i else i]} by {c.depth * 1e3:.2f} mm "
                            "at its assembled pose (measured on the meshes), deeper than its "
                            f"screw depth {thread[0] * 1e3:.2f} mm: fix "
                            f"parts.{names[thread[1]]}.screw.depth or the assembled poses"
                        )
                    depth = limit = c.depth
                elif not c.is_contact:
                    raise TaskError(
                        f"parts {names[i]} and {names[j]} interpenetrate by "
                        f"{c.depth * 1e3:.2f} mm at their assembled poses (measured on the "
                        f"meshes; up to {tol.CAD_CONTACT_TOL * 1e3:g} mm is contact): fix "
                        f"parts.{names[i]}.assembled or parts.{names[j]}.assembled"
                    )
                depth = limit = c.depth
            if depth > limit:
                raise TaskError(
                    f"parts {names[i]} and {names[j]} interpenetrate by {depth * 1e3:.2f} mm "
                    f"at their assembled poses (max {limit * 1e3:.3g} mm): fix "
                    f"parts.{names[i]}.assembled or parts.{names[j]}.assembled"
                )
            if depth > tol.CAD_CONTACT_RESOLUTION:
                what = (
                    "taken as contact" if thread is None else
                    f"allowed on the helix of {names[thread[1]]} (screw depth "
                    f"{thread[0] * 1e3:.2f} mm)"
                )  # fmt: skip
                notes.append(f"{names[i]}-{names[j]}: {depth * 1e3:.2f} mm overlap {what}")
            if depth > 0 or _distance(pieces[i], poses[i], pieces[j], poses[j]) <= params.touch_gap:
                touching[i] = touching[j] = True
    for i in np.flatnonzero(~touching).tolist():
        d, j = min(
            (_distance(pieces[i], poses[i], pieces[k], poses[k]), k) for k in range(n) if k != i
        )
        raise TaskError(
            f"part {names[i]} touches nothing in the assembly: at its assembled pose it is "
            f"{d * 1e3:.1f} mm from the nearest part ({names[j]}; touching is within "
            f"{params.touch_gap * 1e3:g} mm): fix parts.{names[i]}.assembled"
        )
    return notes
