"""Assembly candidates of a pair: base choice, base placement, insertion direction, grasps.

Conventions are those of docs/internals.md: ``relative (4, 4)`` is B's part frame in A's,
poses are 4x4 float64, lengths in metres. Everything here is a pure function of its
inputs (no database, no randomness): the same inputs give identical rows.

Insertion directions come from the exact sweep of :mod:`graspdb.geometry.sweep` (on the meshes,
:mod:`graspdb.geometry.exact_sweep`, when a part's pieces stick out of its mesh by more than
CAD_CONTACT_TOL); the inputs' protocols, the parameters and the key are in
:mod:`graspdb.pairs.pairparams`.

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
   pre-grasp finger (``width / 2 + clearance``, capped at the jaw) and closed
   (``width / 2``) at least ``table_clearance`` above the table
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
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.exact_sweep import needs_exact
from graspdb.geometry.sweep import candidate_directions, check_relative, evaluate_directions
from graspdb.grippers.gripper import Gripper
from graspdb.offers.gravity import assembly_tips, rest, surface_points
from graspdb.pairs.insertion_grasps import GraspCheck, placed_pieces
from graspdb.pairs.pairparams import (
    AssemblyParams,
    GraspsLike,
    PartLike,
    PlacementsLike,
    assembly_key,
)
from graspdb.store.records import CandidateRow, CandidateStatus
from graspdb.store.rows import AssemblyRows
from graspdb.transforms import Piece, check_rigid, inverse

GRAVITY_PREFIX = "gravity: "  # rejections for a part that would not stay where assembled

# ---------------------------------------------------------------------- candidates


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
    exact: tuple | None = (
        None  # the sweep on the meshes (graspdb.geometry.sweep.evaluate_directions)
    )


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
    relative = check_rigid(relative, "the relative pose")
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
        # the pieces are only as exact as measured (stored parts say how exact)
        max_depth=params.max_penetration + _excess(part_a) + _excess(part_b),
        names=(part_a.name, part_b.name),
        meshes=((part_a.vertices, part_a.faces), (part_b.vertices, part_b.faces)),
    )
    exact = None  # pieces that bulge past the fidelity bound: sweep the meshes
    if needs_exact(_excess(part_a), _excess(part_b)):
        exact = ((part_a.vertices, part_a.faces), (part_b.vertices, part_b.faces), relative)
    sides = [
        _Side(
            "A", part_a, part_b, relative, placements_a, clear_a, grasps_b, pieces_a, pieces_b,
            exact and (*exact, "A"),
        ),
        _Side(
            "B", part_b, part_a, inverse(relative), placements_b, clear_b, grasps_a, pieces_b,
            pieces_a, exact and (*exact, "B"),
        ),
    ]  # fmt: skip
    rows: list[tuple[tuple, CandidateRow]] = []
    for side in sides:
        rows.extend(_side_rows(side, gripper, params))
    ok = [(k, r) for k, r in rows if r.status is CandidateStatus.OK]
    bad = [(k, r) for k, r in rows if r.status is not CandidateStatus.OK]
    ok.sort(key=lambda kr: (-kr[1].score, kr[0]))
    bad.sort(key=lambda kr: kr[0])
    contacts = contact_notes(part_a, part_b, depth, [r for _, r in ok])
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
        contacts=contacts,
    )


def contact_notes(
    part_a: PartLike, part_b: PartLike, depth: float, accepted: Sequence[CandidateRow]
) -> list[str]:
    """What the candidates take as contact (within CAD_CONTACT_TOL), one line each: the
    parts' overlap at the relative pose, and how far below the table the other part's
    lowest point is at its assembled pose in the accepted candidates (planned there as
    given: the plan checker allows 1 mm both ways)."""
    out = []
    if depth > tol.CAD_CONTACT_RESOLUTION:
        out.append(f"{part_a.name}-{part_b.name}: {depth * 1e3:.2f} mm overlap taken as contact")
    for label, base, other in (("A", part_a, part_b), ("B", part_b, part_a)):
        V = np.asarray(other.vertices, dtype=np.float64)
        rows = [r for r in accepted if r.base == label]
        low = min(
            (float((V @ r.assembled_pose[2, :3]).min() + r.assembled_pose[2, 3]) for r in rows),
            default=0.0,
        )
        if low < -tol.CAD_CONTACT_RESOLUTION:
            out.append(
                f"{other.name}: {-low * 1e3:.2f} mm below the table taken as contact "
                f"(with {base.name} as the base; planned at the pose as given)"
            )
    return out


def _side_rows(
    side: _Side, gripper: Gripper, params: AssemblyParams
) -> list[tuple[tuple, CandidateRow]]:
    """Rows of one base choice, each with its tie-break key (base, placement, rank).

    Long on purpose: per placement, the rejection tests run in the order a reader
    expects their reasons (below the table, gravity, no insertion direction, no base
    grasp, then the grasps along each direction); each reason is one row."""
    P = np.asarray(side.placements.part_in_table, dtype=np.float64).reshape(-1, 4, 4)
    if not len(P):
        return []
    # base-frame table normal of each placement: R^T e_z, evaluated with the standard set
    normals = P[:, 2, :3].copy()
    D = candidate_directions(params.n_directions, normals)
    n_std = len(D) - len(P)
    valid, retract = evaluate_directions(
        side.base_pieces, side.other_pieces, side.other_in_base, D, params, side.exact
    )

    check = GraspCheck(side.grasps, gripper, params)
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
            out.append(((side.label, p, 0), row(CandidateStatus.REJECTED, reason, up, retract[tn])))
            continue

        why = _gravity(side, base_pose, assembled, other, base)
        if why:
            rej = row(CandidateStatus.REJECTED, why, up, retract[tn])
            out.append(((side.label, p, 0), rej))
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
            out.append(((side.label, p, 0), row(CandidateStatus.REJECTED, reason, up, retract[tn])))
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
            out.append(((side.label, p, 0), row(CandidateStatus.REJECTED, why, up, retract[tn])))
            rank0 = 1
        if not len(base_grasps):
            reason = f"no grasp of the base ({base}) valid in this placement"
            i = chosen[0]
            out.append(
                ((side.label, p, rank0), row(CandidateStatus.REJECTED, reason, Dw[i], retract[i]))
            )
            continue

        at_base = check.at_assembled(assembled, placed_pieces(side.base_pieces, base_pose))
        for rank, i in enumerate(chosen, start=rank0):
            d, r = Dw[i], float(retract[i])
            idx = check.along(at_base, d, r)
            key = (side.label, p, rank)
            if not len(idx):
                reason = f"no grasp of {other} valid at both the retracted and assembled pose"
                out.append((key, row(CandidateStatus.REJECTED, reason, d, r)))
                continue
            score = (
                math.log2(1 + len(idx))
                + 0.5 * math.log2(1 + len(base_grasps))
                + float(d[2])
                + float(margins[p]) / 0.01
            )
            out.append((key, row(CandidateStatus.OK, "", d, r, score, idx)))
    return out


def _excess(part: PartLike) -> float:
    """[m] how far the part's convex pieces stick out of its mesh, where it is known."""
    return float(getattr(part, "pieces_excess", None) or 0.0)


def _foot_area(V: np.ndarray) -> float:
    """[m^2] the area of the convex hull, seen from above, of the points (n, 3) within
    CAD_CONTACT_TOL of the lowest (0 for an edge or a point)."""
    foot = V[V[:, 2] <= V[:, 2].min() + tol.CAD_CONTACT_TOL, :2]
    if len(foot) < 3:
        return 0.0
    try:
        return float(ConvexHull(foot).volume)  # a 2-D hull's volume is its area
    except QhullError:  # collinear
        return 0.0


def check_supported(
    part_a: PartLike,
    part_b: PartLike,
    relative: np.ndarray,
    pieces_a: Sequence[Piece],
    pieces_b: Sequence[Piece],
    placements_a: PlacementsLike,
    placements_b: PlacementsLike,
) -> None:
    """BuildError unless, in some stable placement of A or of B on the table, the other
    part stays where ``relative`` puts it (it does not fall or tip, nor the assembly):
    a task that no base placement can hold is refused before anything is written. Also
    refused: a placement that puts the other part below the table by more than the CAD
    contact tolerance but within the resting tolerance (REST_TOL) on a foot of at least
    SUNK_FOOT_AREA (it was meant to stand on the table too), with the depth; under it by
    an edge or a point, that placement is only not usable."""
    sides = (
        (part_a, part_b, relative, pieces_a, placements_a),
        (part_b, part_a, inverse(relative), pieces_b, placements_b),
    )
    stances = []  # (side, base_pose, assembled, lowest point of the other part [m])
    for base, other, other_in_base, pieces, placements in sides:
        side = _Side("", base, other, other_in_base, placements, [], None, pieces, [])
        for T in np.asarray(placements.part_in_table, dtype=np.float64).reshape(-1, 4, 4):
            base_pose = T.copy()
            base_pose[:2, 3] = 0.0
            assembled = base_pose @ other_in_base
            V = np.asarray(other.vertices) @ assembled[:3, :3].T + assembled[:3, 3]
            low = float(V[:, 2].min())
            if -tol.REST_TOL <= low < -tol.ASSEMBLY_TABLE_TOL and _foot_area(V) >= (
                tol.SUNK_FOOT_AREA
            ):
                # meant to stand on the table with the base (within the checker's resting
                # tolerance, on a foot) but deeper than CAD contact: the relative pose is off
                raise BuildError(
                    f"{other.name} would be {-low * 1e3:.2f} mm below the table with "
                    f"{base.name} standing on it (the table and {other.name}'s lowest point: "
                    f"up to {tol.CAD_CONTACT_TOL * 1e3:g} mm is contact); fix the relative pose"
                )
            stances.append((side, base_pose, assembled, low))
    whys = []
    for side, base_pose, assembled, low in stances:
        if low < -tol.ASSEMBLY_TABLE_TOL:
            continue  # that placement puts the other part under the table
        why = _gravity(side, base_pose, assembled, side.other.name, side.base.name)
        if why is None:
            return
        whys.append(why[len(GRAVITY_PREFIX) :])
    if whys:
        raise BuildError(
            f"{part_b.name} cannot stay at the assembly's relative pose in {part_a.name}: in "
            f"every stable placement of either part something would fall or tip (e.g. "
            f"{whys[0]}); fix the relative pose or the parts"
        )


# _gravity's answers by a digest of all its inputs: a task's pose check and its pair's
# build ask the same questions (a pure function's memo: the same answer either way)
_GRAVITY: dict[bytes, str | None] = {}
_GRAVITY_KEEP = 256


def _gravity_key(side: _Side, base_pose, assembled, other: str, base: str) -> bytes:
    h = hashlib.sha256(f"{other}\0{base}".encode())
    o, b = side.other, side.base
    arrays = [o.vertices, o.faces, o.com, [o.volume], b.vertices, b.com, [b.volume]]
    arrays += [v for v, _ in side.base_pieces] + [base_pose, assembled]
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


def _gravity(side: _Side, base_pose, assembled, other: str, base: str) -> str | None:
    """Why the other part, released at its assembled pose on the base in this placement,
    would not stay (it falls or tips: graspdb.offers.gravity), or the assembly would tip over the
    base's edge; None if it stays."""
    key = _gravity_key(side, base_pose, assembled, other, base)
    if key not in _GRAVITY:
        if len(_GRAVITY) >= _GRAVITY_KEEP:
            _GRAVITY.pop(next(iter(_GRAVITY)))
        _GRAVITY[key] = _gravity_of(side, base_pose, assembled, other, base)
    return _GRAVITY[key]


def _gravity_of(side: _Side, base_pose, assembled, other: str, base: str) -> str | None:
    """_gravity, computed."""
    o = side.other
    samples = surface_points(o.vertices, o.faces, seed=0)
    r = rest(o.vertices, o.com, assembled, [(side.base_pieces, base_pose)], 0.0, samples)
    why = r.why(other, f"neither the table nor {base}")
    if why:
        return GRAVITY_PREFIX + why
    b = side.base
    parts = [(b.com, b.volume, base_pose), (o.com, o.volume, assembled)]
    margin = assembly_tips(parts, b.vertices, base_pose)
    if margin < tol.REST_MARGIN:
        return GRAVITY_PREFIX + (
            f"the assembly would tip over: its centre of mass is {margin * 1e3:.1f} mm "
            f"inside {base}'s support on the table (< 0: outside; needs "
            f"{tol.REST_MARGIN * 1e3:.0f} mm)"
        )
    return None


def _row(
    label: str,
    p: int,
    base_pose: np.ndarray,
    assembled: np.ndarray,
    base_grasps: np.ndarray,
    status: CandidateStatus,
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
