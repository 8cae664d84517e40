"""Assembly candidates of a pair: base choice, base placement, insertion direction, grasps.

Conventions are those of docs/internals.md: ``relative (4, 4)`` is B's part frame in A's,
poses are 4x4 float64, lengths in metres. Everything here is a pure function of its
inputs (no database, no randomness): the same inputs give identical rows.

Insertion directions (:func:`insertion_directions`)
---------------------------------------------------
Candidates, in the base's frame: the 6 axis directions (+x, -x, +y, -y, +z, -z), then
``n_directions`` points of a Fibonacci sphere (even and deterministic), plus any extra
directions the caller asks for (:func:`assembly_rows` adds each placement's table normal).

The sweep is exact rather than sampled. For convex pieces ``O`` (other) and ``K`` (base),
``O + s d`` meets ``K`` iff ``s d`` lies in the Minkowski difference ``M = K - O``, a convex
polytope ``{x : n_k . x <= h_k}`` (the hull of all vertex differences). The translational
penetration depth at ``s d`` is ``min_k (h_k - s n_k . d)`` when positive, so along the ray
every piece pair reduces to a 1-D interval per set of shifted half-spaces:

- the path *collides* when, for some s > 0, the depth exceeds the pair's contact
  tolerance ``max(contact_tol, depth at s = 0)``: touching at the assembled pose is
  expected (the parts are in contact or nearly so), sliding along a contact face is fine,
  going deeper than the assembled pose already is, or than ``contact_tol``
  (``SWEEP_CONTACT_TOL``), is a collision;
- the part is *clear* after the last s at which some pair is within ``clear_gap`` of each
  other (half-spaces pushed out by the gap: a slight over-estimate at sharp edges of M,
  so on the safe side). The default gap is the planner's ``PLANNING_MARGIN``: the
  retracted pose must be reachable by a sampling planner that keeps that margin.

The retract distance is ``max(s_clear + RETRACT_MIN_CLEAR, RETRACT_DISTANCE)``, and since
nothing comes within the gap beyond ``s_clear``, the whole straight path from the
assembled to the retracted pose is checked, not samples of it. (``SWEEP_STEP`` is what a
sampled sweep would use; the tests cross-check the exact sweep with one at that step.)
Directions are ranked by score = -retract distance (shortest first).

Candidates (:func:`assembly_rows`)
----------------------------------
For each base choice (A, then B; with B as base the other part sits at ``inv(relative)``)
and each stable placement of the base, in the goal's table frame:
``base_pose = part_in_table``, ``assembled = base_pose @ other_in_base``, ``retracted =
assembled`` translated by ``retract_distance * d_world`` with ``d_world = R_base @ d_base``.

1. The other part must be on or above the table (lowest mesh vertex >= -table_tol) at
   the assembled pose, else one rejected row ("B would be 23.0 mm below the table ...").
2. Directions collision-free against the base (above) that do not drive the other part
   into the table (its lowest point moves linearly along the path, so checking the
   retracted pose covers the sweep). The table normal comes first when it is valid (if it
   is not, a rejected row says why); then the others by how much they point up (the hand
   comes from above), then by retract distance; near-duplicates (within
   ``direction_dedup`` rad of a kept one) are skipped and at most ``max_directions`` are
   kept per placement.
3. Per kept direction, the other part's grasps (hand poses ``pose @ hand_in_part``) that
   are valid at both the retracted and the assembled pose: the whole hand open at the
   pre-grasp finger (``width / 2 + JAW_CLEARANCE``, capped at the jaw) and closed
   (``width / 2 + GRASP_CLOSED_EPS``) at least ``table_clearance`` above the table
   (hand_min_z), the open hand free of the base's pieces at both poses, and the closed
   hand (palm and fingers) free of the base along the whole insertion path: the hand at
   the assembled pose against each base piece swept by ``-retract * d_world`` (the hull of
   the piece at both ends: exact for a translation). Grasps are checked in stages, each
   stage one vectorised HandCollision call over all survivors.
4. The base's grasps are those clearing the table in that placement (``clear_base``).
   A triple with no grasp of either part is rejected with that reason.

Ordering: accepted rows by descending ``score`` (below), ties by base (A first),
placement index and direction rank; then rejected rows in base / placement / direction
order. ``score = log2(1 + n_other) + 0.5 log2(1 + n_base) + d_world_z + margin / 1 cm``:
each doubling of the other part's valid grasps (what the online search most often runs
out of: the paper's first two candidates failed for lack of an accessible grasp) is worth
as much as going from a sideways to a top-down insertion, base grasps count half (the
base is placed with nothing around it), and 1 cm of placement stability margin counts
like one doubling.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import coal
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspdb import tolerances as tol
from graspdb.errors import BuildError, PoseError
from graspdb.grasps import HandCollision, _coal_convex, hand_min_z, open_finger
from graspdb.gripper import Gripper
from graspdb.store.records import AssemblyRows, CandidateRow

# Bump when the algorithm changes what it stores: every pair's key changes.
ASSEMBLY_VERSION = "1"

Piece = tuple[np.ndarray, np.ndarray]  # (vertices (k, 3) float64, faces (l, 3) int64)

_PAR_EPS = 1e-12  # |n . d| below this: the ray runs parallel to a half-space's plane
_TOL_EPS = 1e-9  # [m] added to a pair's assembled depth so that s = 0 itself is contact


class PartLike(Protocol):
    """What is used of a part (``graspdb.parts.Part`` or a stored ``PartRecord``)."""

    name: str
    vertices: np.ndarray  # (n, 3) part frame [m]

    @property
    def geometry_sha256(self) -> str: ...


class PlacementsLike(Protocol):
    """``PlacementSet`` or ``PlacementArrays``: part_in_table (k, 4, 4), margin (k,) [m]."""

    part_in_table: np.ndarray
    margin: np.ndarray


class GraspsLike(Protocol):
    """``GraspSet`` or ``GraspArrays``: hand_in_part (g, 4, 4), width (g,) [m]."""

    hand_in_part: np.ndarray
    width: np.ndarray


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


# ---------------------------------------------------------------------- poses


def check_pose(T: np.ndarray, what: str = "pose") -> np.ndarray:
    """``T`` as a (4, 4) float64 rigid transform; raises PoseError otherwise."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise PoseError(f"{what} must be a 4x4 matrix, got shape {T.shape}")
    if not np.isfinite(T).all():
        raise PoseError(f"{what} has NaN or infinite entries")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise PoseError(f"{what}: the rotation is not orthonormal with determinant +1")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise PoseError(f"{what}: the last row must be 0 0 0 1")
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse (4, 4) of a rigid transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def _transform(V: np.ndarray, T: np.ndarray) -> np.ndarray:
    return V @ T[:3, :3].T + T[:3, 3]


# ---------------------------------------------------------------------- penetration


def penetration_depth(
    pieces_a: Sequence[Piece], pieces_b: Sequence[Piece], relative: np.ndarray
) -> float:
    """Deepest overlap [m] of A's and B's convex pieces with B at ``relative`` in A's frame.

    The largest translational penetration depth over all piece pairs (coal signed
    distance, GJK + EPA); 0.0 when no pair overlaps.
    """
    relative = check_pose(relative, "the relative pose")
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    eye = coal.Transform3s()
    tf = coal.Transform3s(relative[:3, :3].copy(), relative[:3, 3].copy())
    geo_a = [_coal_convex(v, f) for v, f in pieces_a]
    geo_b = [_coal_convex(v, f) for v, f in pieces_b]
    # cheap AABB test first: only overlapping boxes can have a positive depth
    box_a = [(v.min(axis=0), v.max(axis=0)) for v, _ in pieces_a]
    box_b = [_transform(v, relative) for v, _ in pieces_b]
    box_b = [(v.min(axis=0), v.max(axis=0)) for v in box_b]
    worst = 0.0
    for ga, (lo_a, hi_a) in zip(geo_a, box_a, strict=True):
        for gb, (lo_b, hi_b) in zip(geo_b, box_b, strict=True):
            if (lo_a > hi_b).any() or (lo_b > hi_a).any():
                continue
            res.clear()
            d = coal.distance(ga, eye, gb, tf, req, res)
            worst = max(worst, -float(d))
    return worst


def check_relative(
    pieces_a: Sequence[Piece],
    pieces_b: Sequence[Piece],
    relative: np.ndarray,
    *,
    max_depth: float = tol.INTERPENETRATION_MAX,
    names: tuple[str, str] = ("A", "B"),
) -> float:
    """The penetration depth [m] at ``relative``; BuildError when deeper than ``max_depth``."""
    depth = penetration_depth(pieces_a, pieces_b, relative)
    if depth > max_depth:
        raise BuildError(
            f"{names[0]} and {names[1]} interpenetrate by {depth * 1e3:.2f} mm "
            f"(max {max_depth * 1e3:g} mm) at the relative pose; fix the assembly's relative "
            "pose (B's frame in A's)"
        )
    return depth


# ---------------------------------------------------------------------- directions


def sphere_directions(n: int) -> np.ndarray:
    """Candidate unit directions (6 + n, 3): the axes +x, -x, +y, -y, +z, -z, then a
    Fibonacci sphere of n points (z from near +1 to near -1, golden-angle longitudes)."""
    axes = np.array(
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
    )
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / max(n, 1)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    fib = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return np.vstack([axes, fib])


@dataclass(frozen=True)
class _PairPolytope:
    """Minkowski difference ``K - O`` of a base piece and an other piece: n . x <= h."""

    normals: np.ndarray  # (m, 3) unit outward
    offsets: np.ndarray  # (m,)
    depth0: float  # [m] penetration depth at s = 0 (0 when apart)


def _polytopes(
    base_pieces: Sequence[Piece], other_pieces: Sequence[Piece], other_in_base: np.ndarray
) -> list[_PairPolytope]:
    out = []
    others = [_transform(np.asarray(v, dtype=np.float64), other_in_base) for v, _ in other_pieces]
    for vb, _ in base_pieces:
        vb = np.asarray(vb, dtype=np.float64)
        for vo in others:
            diff = (vb[:, None, :] - vo[None, :, :]).reshape(-1, 3)
            try:
                hull = ConvexHull(diff)
            except QhullError as e:
                raise BuildError(f"degenerate convex piece in the assembly sweep ({e})") from e
            eq = hull.equations  # n . x + c <= 0 inside, n unit
            normals, offsets = eq[:, :3], -eq[:, 3]
            out.append(_PairPolytope(normals, offsets, max(float(offsets.min()), 0.0)))
    return out


def _ray_intervals(
    normals: np.ndarray, offsets: np.ndarray, D: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each direction, the interval {s >= 0 : s n_k . d <= offsets_k for all k}.

    Returns lo, hi (nd,) with lo > hi where the interval is empty.
    """
    a = normals @ D.T  # (m, nd)
    c = offsets[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = c / a
    neg, pos, par = a < -_PAR_EPS, a > _PAR_EPS, np.abs(a) <= _PAR_EPS
    lo = np.maximum(np.where(neg, q, -np.inf).max(axis=0), 0.0)
    hi = np.where(pos, q, np.inf).min(axis=0)
    blocked = (par & (c < 0.0)).any(axis=0)  # parallel to a plane and outside it
    hi = np.where(blocked, -np.inf, hi)
    return lo, hi


def _sweep(
    polys: Sequence[_PairPolytope], D: np.ndarray, contact_tol: float, clear_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Valid mask (nd,) and clear distance s_clear (nd,) [m] for directions ``D (nd, 3)``."""
    valid = np.ones(len(D), dtype=bool)
    s_clear = np.zeros(len(D))
    for p in polys:
        tol_p = max(contact_tol, p.depth0) + _TOL_EPS
        lo, hi = _ray_intervals(p.normals, p.offsets - tol_p, D)
        valid &= ~(hi > lo)  # some s > 0 deeper than contact: collision
        lo, hi = _ray_intervals(p.normals, p.offsets + clear_gap, D)
        s_clear = np.where(hi >= lo, np.maximum(s_clear, hi), s_clear)
    return valid, s_clear


def _evaluate(
    base_pieces: Sequence[Piece],
    other_pieces: Sequence[Piece],
    other_in_base: np.ndarray,
    D: np.ndarray,
    params: AssemblyParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Valid mask (nd,) and retract distance (nd,) [m] of unit directions D in the base frame."""
    polys = _polytopes(base_pieces, other_pieces, other_in_base)
    valid, s_clear = _sweep(polys, D, params.contact_tol, params.clear_gap)
    retract = np.maximum(s_clear + params.retract_extra, params.retract_min)
    return valid, retract


def insertion_directions(
    base_pieces: Sequence[Piece],
    other_pieces: Sequence[Piece],
    other_in_base: np.ndarray,
    params: AssemblyParams | None = None,
    extra_directions: np.ndarray | None = None,
) -> list[tuple[np.ndarray, float, float]]:
    """Straight-line directions along which the other part leaves the base without collision.

    base_pieces, other_pieces : convex pieces [(V (k, 3), F (l, 3))], each in its part frame.
    other_in_base : (4, 4) the other part's assembled pose in the base's frame.
    params : n_directions, contact_tol, clear_gap, retract_extra, retract_min are used.
    extra_directions : (e, 3) more candidate directions (normalised here), after the
        standard ones (:func:`sphere_directions`).
    Returns ``[(direction (3,) unit in the base frame, retract_distance [m], score)]``,
    best (highest score = shortest retract) first; ties keep the candidate order.
    The algorithm is in the module docstring.
    """
    params = params or AssemblyParams()
    other_in_base = check_pose(other_in_base, "the other part's pose in the base frame")
    D = _candidates(params.n_directions, extra_directions)
    valid, retract = _evaluate(base_pieces, other_pieces, other_in_base, D, params)
    idx = np.flatnonzero(valid)
    idx = idx[np.argsort(retract[idx], kind="stable")]
    return [(D[i].copy(), float(retract[i]), -float(retract[i])) for i in idx.tolist()]


def _candidates(n: int, extra: np.ndarray | None) -> np.ndarray:
    D = sphere_directions(n)
    if extra is not None and len(extra):
        E = np.asarray(extra, dtype=np.float64).reshape(-1, 3)
        nrm = np.linalg.norm(E, axis=1, keepdims=True)
        if not (np.isfinite(E).all() and (nrm > 1e-12).all()):
            raise BuildError("an extra insertion direction is zero or not finite")
        D = np.vstack([D, E / nrm])
    return D


# ---------------------------------------------------------------------- candidates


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


def _placed(pieces: Sequence[Piece], T: np.ndarray) -> list[Piece]:
    return [(_transform(np.asarray(v, dtype=np.float64), T), np.asarray(f)) for v, f in pieces]


def _swept(pieces: Sequence[Piece], shift: np.ndarray) -> list[Piece]:
    """Each convex piece swept by the translation ``shift (3,)``: hull of both ends."""
    out = []
    for v, _ in pieces:
        pts = np.vstack([v, v + shift])
        hull = ConvexHull(pts)
        out.append((pts[hull.vertices], _reindex(hull)))
    return out


def _reindex(hull: ConvexHull) -> np.ndarray:
    remap = np.full(len(hull.points), -1, dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    return remap[hull.simplices].astype(np.int64)


@dataclass
class _Side:
    """One base choice: which part is the base and everything needed about both."""

    label: str  # 'A' or 'B': the base
    base: PartLike
    other: PartLike
    other_in_base: np.ndarray
    placements: PlacementsLike
    clear: Sequence[np.ndarray]
    grasps: GraspsLike  # the other part's
    base_pieces: Sequence[Piece]
    other_pieces: Sequence[Piece]


def assembly_rows(
    part_a: PartLike,
    part_b: PartLike,
    relative: np.ndarray,
    gripper: Gripper,
    placements_a: PlacementsLike,
    placements_b: PlacementsLike,
    grasps_a: GraspsLike,
    grasps_b: GraspsLike,
    clear_a: Sequence[np.ndarray],
    clear_b: Sequence[np.ndarray],
    pieces_a: Sequence[Piece],
    pieces_b: Sequence[Piece],
    params: AssemblyParams | None = None,
) -> AssemblyRows:
    """Every assembly candidate of the pair (A, B) at ``relative`` (algorithm: module doc).

    part_a, part_b : the parts (name, vertices (n, 3), geometry_sha256).
    relative : (4, 4) B's part frame in A's.
    gripper : the hand the grasps are for.
    placements_a, placements_b : stable placements (part_in_table (k, 4, 4), margin (k,)).
    grasps_a, grasps_b : the parts' grasps (hand_in_part (g, 4, 4), width (g,)).
    clear_a, clear_b : per placement of that part, an int array of indices into its grasps
        usable with the part resting in the placement (``grasps_clearing_table``'s output,
        ``PartRows.placement_grasps``, ``PlacementArrays.grasps``); len = its placements.
    pieces_a, pieces_b : convex pieces [(V (k, 3), F (l, 3))] in each part's frame.
    params : AssemblyParams (defaults if None).
    Returns AssemblyRows, candidates accepted first (by score), then rejected.
    Raises BuildError (interpenetration, inconsistent inputs) and PoseError.
    """
    t0 = time.perf_counter()
    params = params or AssemblyParams()
    relative = check_pose(relative, "the relative pose")
    for lbl, pl, cl in (("A", placements_a, clear_a), ("B", placements_b, clear_b)):
        if len(cl) != len(pl.part_in_table):
            raise BuildError(
                f"part {lbl}: {len(cl)} table-clearing grasp lists for "
                f"{len(pl.part_in_table)} placements"
            )
    depth = check_relative(
        pieces_a,
        pieces_b,
        relative,
        max_depth=params.max_penetration,
        names=(part_a.name, part_b.name),
    )
    sides = [
        _Side("A", part_a, part_b, relative, placements_a, clear_a, grasps_b, pieces_a, pieces_b),
        _Side(
            "B", part_b, part_a, inverse(relative), placements_b, clear_b, grasps_a, pieces_b,
            pieces_a,
        ),
    ]  # fmt: skip
    rows: list[tuple[tuple, CandidateRow]] = []
    for side in sides:
        rows.extend(_side_rows(side, gripper, params))
    ok = [(k, r) for k, r in rows if r.status == "ok"]
    bad = [(k, r) for k, r in rows if r.status != "ok"]
    ok.sort(key=lambda kr: (-kr[1].score, kr[0]))
    bad.sort(key=lambda kr: kr[0])
    return AssemblyRows(
        part_a=part_a.name,
        part_b=part_b.name,
        relative=relative.copy(),
        key=assembly_key(
            part_a.geometry_sha256, part_b.geometry_sha256, relative, params, gripper.digest()
        ),
        params=params.to_dict(),
        candidates=[r for _, r in ok] + [r for _, r in bad],
        penetration=depth,
        build_seconds=time.perf_counter() - t0,
    )


def _side_rows(
    side: _Side, gripper: Gripper, params: AssemblyParams
) -> list[tuple[tuple, CandidateRow]]:
    """Rows of one base choice, each with its tie-break key (base, placement, rank)."""
    P = np.asarray(side.placements.part_in_table, dtype=np.float64).reshape(-1, 4, 4)
    if not len(P):
        return []
    # base-frame table normal of each placement: R^T e_z, evaluated with the standard set
    normals = P[:, 2, :3].copy()
    D = _candidates(params.n_directions, normals)
    n_std = len(D) - len(P)
    valid, retract = _evaluate(side.base_pieces, side.other_pieces, side.other_in_base, D, params)

    g = side.grasps
    H_part = np.asarray(g.hand_in_part, dtype=np.float64).reshape(-1, 4, 4)
    width = np.asarray(g.width, dtype=np.float64)
    f_open = open_finger(width, gripper)
    f_closed = width / 2.0 + tol.GRASP_CLOSED_EPS
    V_other = np.asarray(side.other.vertices, dtype=np.float64)
    other = "the other part" if not side.other.name else side.other.name
    base = side.base.name or "the base"
    margins = np.asarray(side.placements.margin, dtype=np.float64)

    out: list[tuple[tuple, CandidateRow]] = []
    for p in range(len(P)):
        base_pose = P[p].copy()
        base_pose[:2, 3] = 0.0  # the table frame is directly below the base's origin
        R = base_pose[:3, :3]
        assembled = base_pose @ side.other_in_base
        base_grasps = np.asarray(side.clear[p], dtype=np.int64)

        row = functools.partial(_row, side.label, p, base_pose, assembled, base_grasps)

        up = np.array([0.0, 0.0, 1.0])
        tn = n_std + p  # the table normal's index in D
        low = float((V_other @ assembled[2, :3]).min() + assembled[2, 3])
        if low < -params.table_tol:
            reason = f"{other} would be {-low * 1e3:.1f} mm below the table when assembled"
            out.append(((side.label, p, 0), row("rejected", reason, up, retract[tn])))
            continue

        Dw = D @ R.T  # candidate directions in the table frame
        Dw[tn] = up  # exactly, not R @ R^T e_z
        into_table = low + retract * np.minimum(Dw[:, 2], 0.0) < -params.table_tol
        usable = valid & ~into_table
        if not usable.any():
            reason = (
                f"no collision-free insertion direction for {other} in {base}"
                if not valid.any()
                else f"every collision-free insertion direction drives {other} into the table"
            )
            out.append(((side.label, p, 0), row("rejected", reason, up, retract[tn])))
            continue
        chosen = _choose(Dw, retract, usable, tn, params)
        rank0 = 0
        if chosen[0] != tn:
            # the paper's insertion (along the table normal) is not possible: say why
            why = (
                f"inserting {other} along the table normal collides with {base}"
                if not valid[tn]
                else f"inserting {other} along the table normal drives it into the table"
            )
            out.append(((side.label, p, 0), row("rejected", why, up, retract[tn])))
            rank0 = 1
        if not len(base_grasps):
            reason = f"no grasp of the base ({base}) valid in this placement"
            i = chosen[0]
            out.append(((side.label, p, rank0), row("rejected", reason, Dw[i], retract[i])))
            continue

        # stage 1, independent of the direction: table and open hand at the assembled pose
        H_ass = assembled @ H_part
        ok0 = (hand_min_z(gripper, H_ass, f_open) >= params.table_clearance) & (
            hand_min_z(gripper, H_ass, f_closed) >= params.table_clearance
        )
        placed = _placed(side.base_pieces, base_pose)
        hc = HandCollision(gripper, placed)
        k = np.flatnonzero(ok0)
        ok0[k[hc.collides(H_ass[k], f_open[k])]] = False
        for rank, i in enumerate(chosen, start=rank0):
            d, r = Dw[i], float(retract[i])
            H_ret = H_ass.copy()
            H_ret[:, :3, 3] += r * d
            ok = ok0 & (hand_min_z(gripper, H_ret, f_open) >= params.table_clearance)
            ok &= hand_min_z(gripper, H_ret, f_closed) >= params.table_clearance
            k = np.flatnonzero(ok)
            ok[k[hc.collides(H_ret[k], f_open[k])]] = False
            # closed hand along the whole path: base pieces swept back by -r d
            k = np.flatnonzero(ok)
            if len(k):
                swept = HandCollision(gripper, _swept(placed, -r * d))
                ok[k[swept.collides(H_ass[k], f_closed[k])]] = False
            idx = np.flatnonzero(ok).astype(np.int64)
            key = (side.label, p, rank)
            if not len(idx):
                reason = f"no grasp of {other} valid at both the retracted and assembled pose"
                out.append((key, row("rejected", reason, d, r)))
                continue
            score = (
                math.log2(1 + len(idx))
                + 0.5 * math.log2(1 + len(base_grasps))
                + float(d[2])
                + float(margins[p]) / 0.01
            )
            out.append((key, row("ok", "", d, r, score, idx)))
    return out


def _row(
    label: str,
    p: int,
    base_pose: np.ndarray,
    assembled: np.ndarray,
    base_grasps: np.ndarray,
    status: str,
    reason: str,
    d_world: np.ndarray,
    r: float,
    score: float = 0.0,
    other_grasps: np.ndarray | None = None,
) -> CandidateRow:
    """A CandidateRow; the retracted pose is ``assembled`` moved by ``r * d_world``."""
    retracted = assembled.copy()
    retracted[:3, 3] += r * d_world
    return CandidateRow(
        base=label,
        placement_idx=p,
        status=status,
        reason=reason,
        direction=np.asarray(d_world, dtype=np.float64).copy(),
        retract_distance=float(r),
        base_pose=base_pose.copy(),
        assembled_pose=assembled.copy(),
        retracted_pose=retracted,
        other_grasps=np.zeros(0, np.int64) if other_grasps is None else other_grasps,
        base_grasps=base_grasps.copy(),
        score=float(score),
    )


def _choose(
    Dw: np.ndarray, retract: np.ndarray, usable: np.ndarray, tn: int, params: AssemblyParams
) -> list[int]:
    """Indices of the directions kept for one placement, in rank order (module doc)."""
    idx = np.flatnonzero(usable)
    # most upward first (rounded so that float noise does not reorder equal ones), then
    # the shortest retract; the index breaks remaining ties
    up = np.round(Dw[idx, 2], 9)
    idx = idx[np.lexsort((idx, np.round(retract[idx], 9), -up))]
    if usable[tn]:
        idx = np.r_[tn, idx[idx != tn]]
    cos_dup = math.cos(params.direction_dedup)
    kept: list[int] = []
    for i in idx.tolist():
        if all(float(Dw[i] @ Dw[j]) < cos_dup for j in kept):
            kept.append(i)
            if len(kept) == params.max_directions:
                break
    return kept
