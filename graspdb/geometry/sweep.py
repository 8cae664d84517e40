"""The exact translational sweep of one part's convex pieces against another's.

Used by the assembly candidates (:mod:`graspdb.pairs.assembly`) to find the straight lines
along which the other part leaves the base, how far it must go to be clear, and how
deeply two parts overlap at a pose.

Insertion directions (:func:`insertion_directions`)
---------------------------------------------------
Candidates, in the base's frame: the 6 axis directions (+x, -x, +y, -y, +z, -z), then
``n_directions`` points of a Fibonacci sphere (even and deterministic), plus any extra
directions the caller asks for (:func:`assembly_rows` adds each placement's table normal).

The sweep is exact rather than sampled. For convex pieces ``O`` (other) and ``K`` (base),
``O + s d`` meets ``K`` iff ``s d`` lies in the Minkowski difference ``M = K - O``, a convex
polytope ``{x : n_k . x <= h_k}`` (the hull of all vertex differences; its planes come
from the pieces' Gauss maps, :mod:`graspdb.geometry.minkowski`). The translational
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
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import coal
import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.convex import coal_convex
from graspdb.geometry.exact_contact import cached_contact
from graspdb.geometry.exact_sweep import pair_directions
from graspdb.geometry.minkowski import Gauss, difference, gauss, moved
from graspdb.transforms import Piece, check_rigid, inverse, transform_points

_PAR_EPS = 1e-12  # |n . d| below this: the ray runs parallel to a half-space's plane
_TOL_EPS = 1e-9  # [m] added to a pair's assembled depth so that s = 0 itself is contact


class SweepLike(Protocol):
    """The sweep's parameters (``SweepParams`` or ``graspdb.pairs.pairparams.AssemblyParams``)."""

    n_directions: int
    contact_tol: float
    clear_gap: float
    retract_extra: float
    retract_min: float


@dataclass(frozen=True)
class SweepParams:
    """Defaults of the sweep, as in ``AssemblyParams`` (lengths in metres)."""

    n_directions: int = tol.INSERTION_DIRECTIONS
    contact_tol: float = tol.SWEEP_CONTACT_TOL
    clear_gap: float = tol.PLANNING_MARGIN
    retract_extra: float = tol.RETRACT_MIN_CLEAR
    retract_min: float = tol.RETRACT_DISTANCE


# ---------------------------------------------------------------------- penetration


def penetration_depth(
    pieces_a: Sequence[Piece], pieces_b: Sequence[Piece], relative: np.ndarray
) -> float:
    """Deepest overlap [m] of A's and B's convex pieces with B at ``relative`` in A's frame.

    The largest translational penetration depth over all piece pairs (coal signed
    distance, GJK + EPA); 0.0 when no pair overlaps.
    """
    relative = check_rigid(relative, "the relative pose")
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    eye = coal.Transform3s()
    tf = coal.Transform3s(relative[:3, :3].copy(), relative[:3, 3].copy())
    geo_a = [coal_convex(v, f) for v, f in pieces_a]
    geo_b = [coal_convex(v, f) for v, f in pieces_b]
    # cheap AABB test first: only overlapping boxes can have a positive depth
    box_a = [(v.min(axis=0), v.max(axis=0)) for v, _ in pieces_a]
    box_b = [transform_points(v, relative) for v, _ in pieces_b]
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
    meshes: tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
) -> float:
    """The penetration depth [m] at ``relative``; BuildError when too deep.

    Without ``meshes``: the depth of the convex pieces, refused beyond ``max_depth``.
    With the parts' closed meshes ``((V_a, F_a), (V_b, F_b))``: pieces that overlap by
    more than INTERPENETRATION_MAX (a tight fit on curved parts, whose pieces bulge) are
    measured again on the meshes (:mod:`graspdb.geometry.exact_contact`), and up to
    CAD_CONTACT_TOL is contact; deeper is refused with the measured depth (``max_depth``,
    the pieces' allowance, no longer applies).
    """
    depth = penetration_depth(pieces_a, pieces_b, relative)
    if meshes is None:
        if depth > max_depth:
            raise BuildError(
                f"{names[0]} and {names[1]} interpenetrate by {depth * 1e3:.2f} mm "
                f"(max {max_depth * 1e3:g} mm) at the relative pose; fix the assembly's "
                "relative pose (B's frame in A's)"
            )
        return depth
    if depth <= tol.INTERPENETRATION_MAX:
        return depth  # the pieces cover the meshes: these overlap no deeper
    (va, fa), (vb, fb) = meshes
    c = cached_contact(va, fa, vb, fb, relative)
    if not c.is_contact:
        deep, host = (names[1], names[0]) if c.into == (1, 0) else (names[0], names[1])
        most = (  # the measured depth is a real point's; the bound of what was left
            f" (at most {c.upper * 1e3:.2f} mm)"
            if c.upper - c.depth > tol.CAD_CONTACT_RESOLUTION
            else ""
        )
        raise BuildError(
            f"{names[0]} and {names[1]} interpenetrate by {c.depth * 1e3:.2f} mm{most} at the "
            f"relative pose (measured on the meshes: {deep}'s surface inside {host}; up to "
            f"{tol.CAD_CONTACT_TOL * 1e3:g} mm is contact); fix the assembly's relative pose "
            "(B's frame in A's)"
        )
    return c.depth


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


def _pair_polytope(gb: Gauss, go: Gauss) -> _PairPolytope:
    """``K - O`` for a base and an other piece's Gauss maps in one frame
    (:mod:`graspdb.geometry.minkowski`)."""
    normals, offsets = difference(gb, go)
    return _PairPolytope(normals, offsets, max(float(offsets.min()), 0.0))


def _digest(pieces: Sequence[Piece]) -> bytes:
    h = hashlib.sha256()
    for v, _ in pieces:
        a = np.ascontiguousarray(v, dtype=np.float64)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


# A pair's build sweeps both base choices: with the parts swapped (pose T^-1) every
# Minkowski difference is the mirror -R^T M of the first (M = K - T O, so T^-1 M =
# T^-1 K - O), its planes {-R^T n . y <= h}: the same polytope without a second hull.
# So that a result never depends on what was computed before (pure builds), each call
# maps to one canonical problem, a function of its own inputs only: the order (base
# digest, pose bytes) <= (other digest, inverse pose bytes), the hulls always computed
# for it and mirrored for the other. The cache holds the last canonical problem's hulls,
# each computed when first needed (:class:`_PairSet`).
_LAST: list[tuple[tuple[bytes, bytes, bytes], dict[int, _PairPolytope]]] = []


def _direct(base_pieces, other_pieces, other_in_base) -> list[_PairPolytope]:
    """Polytopes of all piece pairs, base-major (base piece i, other piece j)."""
    T = np.asarray(other_in_base, dtype=np.float64)
    others = [moved(gauss(v), T) for v, _ in other_pieces]
    return [_pair_polytope(gauss(vb), go) for vb, _ in base_pieces for go in others]


class _PairSet:
    """The piece pairs of one sweep query, base-major (base piece i, other piece j: index
    ``i * n_other + j``): each pair's polytope, computed when first asked for, for the
    canonical problem (mirrored when that is the swapped one), from the pieces' Gauss
    maps (each piece's computed once a query)."""

    def __init__(self, base_pieces, other_pieces, other_in_base: np.ndarray) -> None:
        T = np.ascontiguousarray(other_in_base, dtype=np.float64)
        T_inv = np.ascontiguousarray(inverse(T))
        kb, ko = _digest(base_pieces), _digest(other_pieces)
        self.mirrored = (kb, T.tobytes()) > (ko, T_inv.tobytes())
        key = (ko, kb, T_inv.tobytes()) if self.mirrored else (kb, ko, T.tobytes())
        hit = [polys for k, polys in _LAST if k == key]
        self._canon: dict[int, _PairPolytope] = hit[0] if hit else {}
        if not hit:
            _LAST[:] = [(key, self._canon)]
        self._T, self._T_inv = T, T_inv
        self._raw = (base_pieces, other_pieces)
        self.nb, self.no = len(base_pieces), len(other_pieces)
        self._g: dict[tuple[int, int, bool], Gauss] = {}

    def __len__(self) -> int:
        return self.nb * self.no

    def _gauss(self, side: int, i: int, move: bool) -> Gauss:
        """Piece i of the base (side 0) or the other part (1), in its own frame, or moved
        (the other's by T, the base's by T^-1: each into the other's frame)."""
        key = (side, i, move)
        if key not in self._g:
            if move:
                self._g[key] = moved(self._gauss(side, i, False), self._T if side else self._T_inv)
            else:
                self._g[key] = gauss(np.asarray(self._raw[side][i][0], dtype=np.float64))
        return self._g[key]

    def polytope(self, k: int) -> _PairPolytope:
        """Pair k's Minkowski difference, bit for bit as :func:`_direct` would give it for
        the canonical problem (mirrored here when that is the swapped one)."""
        i, j = divmod(k, self.no)
        if not self.mirrored:
            if k not in self._canon:
                self._canon[k] = _pair_polytope(self._gauss(0, i, False), self._gauss(1, j, True))
            return self._canon[k]
        c = j * self.nb + i  # there base piece j (our other), other piece i (our base)
        if c not in self._canon:
            self._canon[c] = _pair_polytope(self._gauss(1, j, False), self._gauss(0, i, True))
        p, R = self._canon[c], self._T[:3, :3]  # there n . x <= h, here -R n . y <= h
        return _PairPolytope(-(p.normals @ R.T), p.offsets, p.depth0)


def _polytopes(
    base_pieces: Sequence[Piece], other_pieces: Sequence[Piece], other_in_base: np.ndarray
) -> list[_PairPolytope]:
    """Polytopes of all piece pairs, base-major (base piece i, other piece j)."""
    ps = _PairSet(base_pieces, other_pieces, other_in_base)
    return [ps.polytope(k) for k in range(len(ps))]


def _ray_hits(
    a: np.ndarray, offsets: np.ndarray, pos: np.ndarray, neg: np.ndarray, par: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The interval {s >= 0 : s a_k <= offsets_k for all k} per direction, for
    a = n_k . d (m, nd) and its sign masks: lo, hi (nd,), lo > hi where empty."""
    c = offsets[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        q = c / a
    lo = np.maximum(np.where(neg, q, -np.inf).max(axis=0), 0.0)
    hi = np.where(pos, q, np.inf).min(axis=0)
    blocked = (par & (c < 0.0)).any(axis=0)  # parallel to a plane and outside it
    return lo, np.where(blocked, -np.inf, hi)


def _ray_intervals(
    normals: np.ndarray, offsets: np.ndarray, D: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each direction, the interval {s >= 0 : s n_k . d <= offsets_k for all k}.

    Returns lo, hi (nd,) with lo > hi where the interval is empty.
    """
    a = normals @ D.T  # (m, nd)
    return _ray_hits(a, offsets, a > _PAR_EPS, a < -_PAR_EPS, np.abs(a) <= _PAR_EPS)


def _hits(a: np.ndarray, a_pos: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ray_hits` for a = n_k . d (m, nd), ``a_pos`` = a where a > _PAR_EPS else 0,
    offsets c (m,), bit for bit. Only planes the origin is outside of (c < 0, few) can
    raise lo above 0 or block a ray; for the others (c >= 0) only the exits c / a of the
    planes the ray heads out of count, so they get one division and a NaN-skipping min
    (c / 0 = inf, 0 / 0 = NaN: not an exit) instead of the full interval."""
    out = c < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        hi = np.fmin.reduce(np.where(out, np.inf, c)[:, None] / a_pos, axis=0)
    hi = np.where(np.isnan(hi), np.inf, hi)  # no exit at all in that direction
    rows = np.flatnonzero(out)
    if not len(rows):
        return np.zeros(a.shape[1]), hi
    s = a[rows]
    lo, h = _ray_hits(s, c[rows], s > _PAR_EPS, s < -_PAR_EPS, np.abs(s) <= _PAR_EPS)
    return lo, np.minimum(hi, h)


def _both(p: _PairPolytope, D: np.ndarray, contact_tol: float, clear_gap: float):
    """The collision interval (planes moved in by the pair's contact tolerance) and the
    near interval (moved out by clear_gap) of one pair, sharing n . d: (lo, hi) twice."""
    a = p.normals @ D.T  # (m, nd)
    a_pos = np.where(a > _PAR_EPS, a, 0.0)
    tol_p = max(contact_tol, p.depth0) + _TOL_EPS
    return _hits(a, a_pos, p.offsets - tol_p), _hits(a, a_pos, p.offsets + clear_gap)


def _sweep(
    pairs: _PairSet, D: np.ndarray, contact_tol: float, clear_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Valid mask (nd,) and clear distance s_clear (nd,) [m] for directions ``D (nd, 3)``."""
    valid = np.ones(len(D), dtype=bool)
    s_clear = np.zeros(len(D))
    for k in range(len(pairs)):
        (lo, hi), (nlo, nhi) = _both(pairs.polytope(k), D, contact_tol, clear_gap)
        valid &= ~(hi > lo)  # some s > 0 deeper than contact: collision
        s_clear = np.where(nhi >= nlo, np.maximum(s_clear, nhi), s_clear)
    return valid, s_clear


def evaluate_directions(
    base_pieces: Sequence[Piece],
    other_pieces: Sequence[Piece],
    other_in_base: np.ndarray,
    D: np.ndarray,
    params: SweepLike,
    exact: tuple | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Valid mask (nd,) and retract distance (nd,) [m] of unit directions D in the base frame.

    exact : ``(mesh_a, mesh_b, relative, base)`` when a part's pieces are not within the
    fidelity bound of its mesh (:func:`graspdb.geometry.exact_sweep.needs_exact`): the sweep runs
    on the meshes, certified (:func:`graspdb.geometry.exact_sweep.pair_directions`)."""
    if exact is not None:
        return pair_directions(*exact[:3], D, params, base=exact[3])
    pairs = _PairSet(base_pieces, other_pieces, other_in_base)
    valid, s_clear = _sweep(pairs, D, params.contact_tol, params.clear_gap)
    retract = np.maximum(s_clear + params.retract_extra, params.retract_min)
    return valid, retract


def insertion_directions(
    base_pieces: Sequence[Piece],
    other_pieces: Sequence[Piece],
    other_in_base: np.ndarray,
    params: SweepLike | None = None,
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
    params = params or SweepParams()
    other_in_base = check_rigid(other_in_base, "the other part's pose in the base frame")
    D = candidate_directions(params.n_directions, extra_directions)
    valid, retract = evaluate_directions(base_pieces, other_pieces, other_in_base, D, params)
    idx = np.flatnonzero(valid)
    idx = idx[np.argsort(retract[idx], kind="stable")]
    return [(D[i].copy(), float(retract[i]), -float(retract[i])) for i in idx.tolist()]


def candidate_directions(n: int, extra: np.ndarray | None) -> np.ndarray:
    D = sphere_directions(n)
    if extra is not None and len(extra):
        E = np.asarray(extra, dtype=np.float64).reshape(-1, 3)
        nrm = np.linalg.norm(E, axis=1, keepdims=True)
        if not (np.isfinite(E).all() and (nrm > 1e-12).all()):
            raise BuildError("an extra insertion direction is zero or not finite")
        D = np.vstack([D, E / nrm])
    return D


def pair_sweep(
    base_pieces: Sequence[Piece],
    other_pieces: Sequence[Piece],
    other_in_base: np.ndarray,
    D: np.ndarray,
    contact_tol: float = tol.SWEEP_CONTACT_TOL,
    clear_gap: float = tol.PLANNING_MARGIN,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where along each ray the other part meets the base, for directions ``D (nd, 3)``
    (unit, base frame) and the other part moved by ``s d``, s >= 0 (module doc):

    hit (nd,) [m]: the first s at which some piece pair is deeper than its contact
        tolerance (inf: never; 0: at once);
    near_lo, near_hi (nd,) [m]: the first and the last s at which some piece pair is
        within ``clear_gap`` (near_lo inf and near_hi -inf when never).

    Exact (the same Minkowski differences as :func:`evaluate_directions`). The base moved
    by ``s d`` relative to the other part is the other moved by ``-s d``: evaluate ``-D``.
    """
    polys = _polytopes(base_pieces, other_pieces, other_in_base)
    nd = len(D)
    hit = np.full(nd, np.inf)
    near_lo, near_hi = np.full(nd, np.inf), np.full(nd, -np.inf)
    for p in polys:
        (lo, hi), (nlo, nhi) = _both(p, D, contact_tol, clear_gap)
        hit = np.where(hi > lo, np.minimum(hit, lo), hit)
        lo, hi = nlo, nhi
        near = hi >= lo
        near_lo = np.where(near, np.minimum(near_lo, lo), near_lo)
        near_hi = np.where(near, np.maximum(near_hi, hi), near_hi)
    return hit, near_lo, near_hi
