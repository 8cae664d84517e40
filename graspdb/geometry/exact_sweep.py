"""Straight-line sweeps of one part's mesh against another's, certified on the meshes.

Parts whose convex pieces stick out of their meshes by more than the fidelity bound
(``CAD_CONTACT_TOL``; coacd's pieces on a curved CAD part: millimetres) cannot be swept
with their pieces (:mod:`graspdb.geometry.sweep`): the pieces' overlap at the assembled pose is
their allowance, so a pin with 0.05 mm clearance in such a bore may be refused, or let
out at 37 degrees through the bore's wall (measured: tests/test_exact_sweep.py). Here the
other part's closed mesh B moves by ``s d`` (s >= 0, d unit, in the base's frame) from
its assembled pose against the base's closed mesh A, and every s of the ray is
certified, never sampled:

- the *depth* at s (:mod:`graspdb.geometry.exact_contact`: the deepest point of either surface
  inside the other part) must stay within ``limit = max(min(contact_tol,
  CAD_CONTACT_TOL), the certified depth at s = 0)``: the fidelity bound, or the
  assembled pose's own contact;
- the *near* set: where the surfaces are within ``clear_gap`` (the retract goes past it).

The argument: every point moves by exactly ``|s' - s|`` between s and s', so both the
distance between the surfaces and the depth are 1-Lipschitz in s. A pose with a
surface distance ``g > 0`` (coal BVH mesh-mesh distance) and neither part inside the
other has depth 0, so every s' with ``|s' - s| <= g + limit`` has depth <= limit, and
every s' with ``|s' - s| <= g - clear_gap`` is not near. A pose where the surfaces touch
has a certified depth upper bound U (exact_contact's branch and bound), so every
``|s' - s| <= limit - U`` is within the limit. Beyond ``s_sep = max_A x.d - min_B x.d +
clear_gap`` a plane normal to d separates the parts by clear_gap (vertices bound a
mesh's projection). The walk places poses so that these intervals chain from 0 to
s_sep with no hole (a pose is accepted only if its interval reaches back to what is
already covered, else the next pose is placed nearer), so the whole ray is certified.
A pose is refused only on a real point: a vertex of one mesh deeper than the limit in
the other (a strided subset first, then all), or the branch and bound's measured depth.
The first time the surfaces meet along a line, before any branch and bound, the vertex
subsets are probed on to s_sep by Lipschitz steps (``limit * 1.5 - v`` for a deepest
vertex v: no place where they go 1.5 limit deep is stepped over): a real overlap
anywhere on the ray blocks it, and a tilted line out of a bore only overlaps near its
far end. Where neither a certificate nor a real point is found (a contact sliding at
the limit: the radius falls below EXACT_SWEEP_MIN_STEP; more than EXACT_SWEEP_MAX_SAMPLES
poses, or EXACT_SWEEP_MAX_DEPTHS touching poses, each a branch and bound of seconds) the
direction counts as blocked, on the safe side, and is counted as ``uncertified``.

Cost: about ``1.8 (g + limit)`` of travel a pose (0.36 mm for a 0.1 mm clearance),
10-20 ms each on a 10k-triangle pair (one coal distance); a clear_gap's worth once the
parts are apart. Sideways directions end at their first overlapping pose (one vertex
probe). Each direction's walk is memoised (a pair's two base choices share the axes).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import coal
import numpy as np

from graspdb import tolerances as tol
from graspdb.geometry.exact_contact import ExactMesh, cached_contact, deepest, exact_mesh

Mesh = tuple[np.ndarray, np.ndarray]  # vertices (n, 3) [m], faces (m, 3) int


def needs_exact(*excess: float | None) -> bool:
    """True when some part's pieces stick out of its mesh by more than CAD_CONTACT_TOL
    (``pieces_excess`` [m]; None: not measured, taken as exact): its part-part sweeps
    run on the meshes. Exact pieces (<= ~0.03 mm) keep the pieces' sweep."""
    return any(float(e or 0.0) > tol.CAD_CONTACT_TOL for e in excess)


@dataclass(frozen=True)
class LineSweep:
    """The other part moving along each direction (nd,), lengths in metres.

    hit : first s found where the meshes overlap deeper than the limit (inf: the whole
        ray certified within it); depth : the depth measured there (nan: uncertified)
    near_lo, near_hi : the first and last s that are not certified farther than
        clear_gap apart (inf, -inf: none)
    samples : poses evaluated;  uncertified : directions blocked without a real point
    """

    hit: np.ndarray
    depth: np.ndarray
    near_lo: np.ndarray
    near_hi: np.ndarray
    samples: int
    uncertified: int


@dataclass(frozen=True)
class _Pose:
    """One pose of the walk: s [m], its certified radii (collision, near) [m], or a hit."""

    s: float
    rho: float = 0.0  # |s' - s| <= rho: depth <= limit
    rho_near: float = -math.inf  # |s' - s| <= rho_near: farther than clear_gap
    depth: float | None = None  # a real overlap deeper than the limit (nan: uncertified)


class _Walker:
    """Base mesh A fixed, other mesh B at ``other_in_base`` moved by s d (base frame)."""

    def __init__(self, base: ExactMesh, other: ExactMesh, other_in_base, limit, clear_gap):
        self.A, self.B = base, other
        T = np.asarray(other_in_base, dtype=np.float64)
        self.R, self.t = T[:3, :3].copy(), T[:3, 3].copy()
        self.limit, self.gap = float(limit), float(clear_gap)
        self.eye, self.req, self.res = (
            coal.Transform3s(),
            coal.DistanceRequest(),
            coal.DistanceResult(),
        )
        self.B_at0 = other.V @ self.R.T + self.t  # (n_b, 3) B's vertices, base frame, s = 0
        self.calls = 0

    def _vertices(self, s: float, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """B's vertices in A's frame and A's in B's, at s along d."""
        return self.B_at0 + s * d, (self.A.V - (self.t + s * d)) @ self.R

    def at(self, s: float, d: np.ndarray, ahead: float = 0.0, exact: bool = True) -> _Pose:
        """The certified radii at s along d, or a hit (module doc). Where the surfaces meet
        at s and no vertex is deeper than the limit: with ``ahead`` > s, the vertices are
        first probed on to there (:meth:`probe`: a real overlap anywhere on the ray blocks
        it, cheaper than the depth's branch and bound); without ``exact``, no branch and
        bound (uncertified)."""
        self.calls += 1
        t = self.t + s * d
        self.res.clear()
        tf = coal.Transform3s(self.R, t)
        g = float(coal.distance(self.A.bvh, self.eye, self.B.bvh, tf, self.req, self.res))
        Bv, Av = self._vertices(s, d)
        if g > 0.0:
            inside = self.A.signed(Bv[:1])[0] > 0 or self.B.signed(Av[:1])[0] > 0
            if not inside:
                return _Pose(s, g + self.limit, g - self.gap)
        deep = self._vertex_depth(Bv, Av)
        if deep > self.limit:
            return _Pose(s, depth=deep)
        if ahead > s:
            hit = self.probe(s, d, ahead)
            if hit is not None:
                return hit
        if not exact:
            return _Pose(s, depth=math.nan)
        # the certified depth: the branch and bound of both surfaces, to half the limit
        # (a bound near the limit would leave no room to move)
        half = self.limit / 2
        budget = tol.EXACT_SWEEP_BUDGET
        fb, ub = deepest(self.B.triangles @ self.R.T + t, self.A, half, budget=budget)
        fa, ua = deepest((self.A.triangles - t) @ self.R, self.B, half, budget=budget)
        found, upper = max(fa, fb, deep), max(ua, ub, 0.0)
        if found > self.limit:
            return _Pose(s, depth=found)
        if self.limit - upper < tol.EXACT_SWEEP_MIN_STEP:
            return _Pose(s, depth=math.nan)
        return _Pose(s, self.limit - upper)

    def probe(self, s: float, d: np.ndarray, end: float) -> _Pose | None:
        """A real overlap deeper than the limit on (s, end], from the vertices (a strided
        subset: EXACT_SWEEP_PROBE each), or None. The subset's deepest vertex v is
        1-Lipschitz in s, so stepping by ``limit * 1.5 - v`` (at least limit / 2) misses
        no place where it goes deeper than 1.5 limit."""
        x, v = s, self._probe_depth(s, d)
        while x < end:
            x = min(x + max(1.5 * self.limit - v, self.limit / 2), end)
            v = self._probe_depth(x, d)
            if v > self.limit:
                return _Pose(x, depth=v)
        return None

    def _probe_depth(self, s: float, d: np.ndarray) -> float:
        """[m] the deepest of the strided vertex subsets at s (-inf: none in a box)."""
        return self._vertex_depth(*self._vertices(s, d), subset_only=True)

    def _vertex_depth(self, Bv: np.ndarray, Av: np.ndarray, subset_only: bool = False) -> float:
        """[m] the deepest vertex of either mesh inside the other (a real point; -inf when
        none is in the other's box): a strided subset of EXACT_SWEEP_PROBE first, then
        all, each only when the subset found nothing deeper than the limit."""
        sets = []
        for pts, host in ((Bv, self.A), (Av, self.B)):
            box = ((pts >= host.lo) & (pts <= host.hi)).all(axis=1)
            sets.append((pts[box], host))
        best = -math.inf
        for full in (False,) if subset_only else (False, True):
            for pts, host in sets:
                if not len(pts):
                    continue
                stride = max(1, len(pts) // tol.EXACT_SWEEP_PROBE)
                sel = pts if full else pts[::stride]
                if full and stride == 1:
                    continue  # the subset was all of them
                best = max(best, float(host.signed(sel).max()))
                if best > self.limit:
                    return best
        return best

    def walk(self, d: np.ndarray, s_end: float, start: _Pose) -> tuple[float, float, list]:
        """(hit s, its depth, the poses) along d from ``start`` (s = 0) to ``s_end``
        (module doc); hit inf when [0, s_end] is certified."""
        poses = [start]
        if start.depth is not None:
            return 0.0, start.depth, poses
        covered, guess = _radius(start), _radius(start)
        probed, depths = False, 0
        while covered < s_end:
            if len(poses) > tol.EXACT_SWEEP_MAX_SAMPLES:
                return covered, math.nan, poses
            s = min(covered + 0.9 * guess, s_end)
            exact = depths < tol.EXACT_SWEEP_MAX_DEPTHS
            p = self.at(s, d, ahead=s_end if not probed else 0.0, exact=exact)
            if p.rho_near == -math.inf:  # the surfaces met: probed ahead, a depth
                probed, depths = True, depths + 1
            poses.append(p)
            if p.depth is not None:
                return p.s, p.depth, poses
            r = _radius(p)
            if r < tol.EXACT_SWEEP_MIN_STEP:
                return s, math.nan, poses
            if s - r <= covered:  # its interval reaches what is covered: no hole
                covered = s + r
            guess = r
        return math.inf, math.nan, poses


def _radius(p: _Pose) -> float:
    """How far a pose's certificate is used to step: its near-free radius once that is a
    good part of its collision radius (the near set is then certified too), else that."""
    return p.rho_near if p.rho_near >= p.rho / 4 else p.rho


def _near(poses: list, s_end: float, hit: float) -> tuple[float, float]:
    """(first, last) s in [0, min(s_end, hit)) not covered by the poses' near-free
    intervals (inf, -inf: all covered). Beyond s_end the parts are certified apart; a hit
    is kept near, so that a removal of that length stays blocked."""
    end = min(s_end, hit)
    balls = sorted((p.s - p.rho_near, p.s + p.rho_near) for p in poses if p.rho_near > 0)
    holes: list[tuple[float, float]] = []
    at = 0.0
    for lo, hi in balls:
        if lo > at:
            holes.append((at, min(lo, end)))
        at = max(at, hi)
        if at >= end:
            break
    if at < end:
        holes.append((at, end))
    holes = [(a, b) for a, b in holes if b > a]
    first = holes[0][0] if holes else math.inf
    last = holes[-1][1] if holes else -math.inf
    if math.isfinite(hit):
        first, last = min(first, hit), max(last, hit)
    return first, last


def line_sweep(
    base: Mesh,
    other: Mesh,
    other_in_base: np.ndarray,
    D: np.ndarray,
    contact_tol: float = tol.SWEEP_CONTACT_TOL,
    clear_gap: float = tol.PLANNING_MARGIN,
) -> LineSweep:
    """The other part's mesh moved along each unit direction of ``D (nd, 3)`` (base frame)
    from ``other_in_base (4, 4)`` against the base's mesh, certified (module doc).

    base, other : closed, outward-wound meshes (V (n, 3) [m], F (m, 3)) in their frames.
    """
    T = np.ascontiguousarray(other_in_base, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64).reshape(-1, 3) + 0.0  # -0.0 folded: one key
    A, B = exact_mesh(*base), exact_mesh(*other)
    c0 = cached_contact(*base, *other, T)  # the assembled pose: what its check measured
    limit = max(min(contact_tol, tol.CAD_CONTACT_TOL), c0.upper)
    w = _Walker(A, B, T, limit, clear_gap)
    if c0.gap > 0.0:
        start = _Pose(0.0, c0.gap + limit, c0.gap - clear_gap)
    elif limit - c0.upper >= tol.EXACT_SWEEP_MIN_STEP:
        start = _Pose(0.0, limit - c0.upper)
    else:
        start = _Pose(0.0, depth=math.nan)  # in contact at the limit: no room to move
    # beyond s_sep a plane normal to d separates the parts by clear_gap (vectorised)
    s_sep = (A.V @ D.T).max(axis=0) - (w.B_at0 @ D.T).min(axis=0) + clear_gap
    nd = len(D)
    out = np.empty((nd, 4))
    key = (_digest(*base), _digest(*other), T.tobytes(), limit, float(clear_gap))
    for k in range(nd):
        # each direction's walk depends on it alone: memoised per process (a pair's two
        # base choices share the axes), the same answer either way
        dk = (*key, D[k].tobytes())
        if dk not in _WALKS:
            if len(_WALKS) >= _WALKS_KEEP:
                _WALKS.pop(next(iter(_WALKS)))
            _WALKS[dk] = _one(w, D[k], float(s_sep[k]), start)
        out[k] = _WALKS[dk]
    hit, depth, near_lo, near_hi = out.T
    uncertified = int((np.isfinite(hit) & np.isnan(depth)).sum())
    return LineSweep(hit, depth, near_lo, near_hi, w.calls, uncertified)


def _digest(*arrays) -> bytes:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.digest()


_WALKS: dict[tuple, tuple[float, float, float, float]] = {}
_WALKS_KEEP = 4096


def _one(w: _Walker, d: np.ndarray, s_sep: float, start: _Pose) -> tuple[float, ...]:
    """(hit, depth, near_lo, near_hi) of one direction (LineSweep's fields)."""
    if s_sep <= 0.0:
        return math.inf, math.nan, math.inf, -math.inf  # apart by clear_gap all along
    h, dep, poses = w.walk(d, s_sep, start)
    return (h, dep, *_near(poses, s_sep, h))


def pair_directions(
    mesh_a: Mesh, mesh_b: Mesh, relative: np.ndarray, D: np.ndarray, params, base: str = "A"
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`graspdb.geometry.sweep.evaluate_directions` of a pair on the meshes: valid mask (nd,)
    (the whole ray certified within the limit) and retract distance (nd,) [m] (past the
    last s within clear_gap, plus retract_extra; at least retract_min).

    relative : (4, 4) B's frame in A's.  D : (nd, 3) unit directions in the base's frame
    (``base`` 'A': B leaves A along them; 'B': A leaves B). Both are swept as B moving in
    A's frame (A leaving B along d is B moving by -R d), so the two base choices ask the
    same pure question, and the assembled pose's contact is the one its check measured."""
    D = np.asarray(D, dtype=np.float64).reshape(-1, 3)
    rel = np.asarray(relative, dtype=np.float64)
    Da = D if base == "A" else -(D @ rel[:3, :3].T)
    ls = line_sweep(mesh_a, mesh_b, rel, Da, params.contact_tol, params.clear_gap)
    valid = ~np.isfinite(ls.hit)
    s_clear = np.where(ls.near_hi >= ls.near_lo, np.maximum(ls.near_hi, 0.0), 0.0)
    return valid, np.maximum(s_clear + params.retract_extra, params.retract_min)
