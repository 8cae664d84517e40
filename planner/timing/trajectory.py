"""Time parameterisation of a joint path: a jerk-limited trajectory sampled every dt.

Pure numpy in, numpy out, robot-agnostic: the limits come in as arrays (`Limits`),
collision checking as a callable. A path is a polyline of configurations (n, d) that
was collision-checked along its segments; the trajectory returned is sampled every
`dt` seconds from rest to rest and keeps every joint's velocity, acceleration and
jerk within the limits as continuous functions of time, so the finite differences of
the samples (what ../shared/tools/check_plan.py measures) are within them too (a
k-th difference / dt^k is a weighted mean of the k-th derivative over k samples).

A move is cut into *runs* at the waypoints where it stops; each run is one of:

- ``straight``: a single segment, a 1-DoF ruckig profile along its arc length
  (exact on the segment, time-optimal with jerk);
- ``smooth``: a chain of closely spaced waypoints with small turns (the IK waypoints
  of a straight Cartesian move): a C2 cubic spline through the waypoints
  (chord-length parameter) timed by one ruckig profile whose limits leave room for
  the spline's curvature terms;
- ``blend``: a polyline with real corners (a simplified RRT path): straight parts
  timed by ruckig with non-zero speeds at their ends, joined at each corner by a
  blend that turns the velocity from ``sigma d_a`` to ``sigma d_b`` along a
  smoothstep in time (quartic positions, continuous acceleration, bounded jerk).

Samples that are not on the path's segments (splines, blends, chords across them)
are checked with `valid` at the plan checker's resolution and against the joint
position limits; where they fail, the blend is made smaller, then the run stops at
that corner (an exact stop: the run ends at rest on the waypoint, on a sample).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import PlanningError
from planner.timing.profile import Limits, Profile, Spline, moving_waypoints, rate_along, reach

_EPS = 1e-12
GRID_STEP = 2e-3  # [s] where a spline run's joint rates are evaluated
GRID_MARGIN = 0.01  # extra time stretch beyond what the grid shows (rates between points)


@dataclass
class Timed:
    """A timed move. positions (m, d) [rad]: the arm at k * dt [s]; duration = (m-1) dt;
    stops: interior waypoints it stops at; methods: the run kinds used; checked: the
    configurations collision-checked (off the path)."""

    positions: np.ndarray
    dt: float
    stops: int
    methods: tuple[str, ...]
    checked: int

    @property
    def duration(self) -> float:
        return (len(self.positions) - 1) * self.dt


# ------------------------------------------------------------------ runs


@dataclass
class _Run:
    """A rest-to-rest piece of a move. at(t) -> (positions (k, d), segment index (k,),
    -1 where off the path's segments)."""

    duration: float
    at: Callable
    method: str


def _straight(a: np.ndarray, b: np.ndarray, seg: int, lim: Limits) -> _Run:
    D = b - a
    L = float(np.linalg.norm(D))
    d = D / L
    pr = Profile(
        L, 0.0, 0.0, *(rate_along(x, d) for x in (lim.velocity, lim.acceleration, lim.jerk))
    )

    def at(t):
        s = pr.at(t)
        return a + np.outer(s / L, D), np.full(len(t), seg)

    return _Run(pr.duration, at, "straight")


def _smooth(P: np.ndarray, lim: Limits, sp: Spline | None = None) -> _Run:
    """One ruckig profile along a C2 spline through P (n, d), stretched in time until the
    joint rates it makes (curvature terms included, on a GRID_STEP grid) are within lim.
    sp : that spline, if the caller has it already (planner.timing.dense tries several lim)."""
    sp = Spline(P) if sp is None else sp
    c1max = sp.max_slope()
    m = c1max > _EPS
    vtop = float(np.min(lim.velocity[m] / c1max[m]))
    amax = float(np.min(lim.acceleration[m] / c1max[m]))
    jmax = float(np.min(lim.jerk[m] / c1max[m]))
    # every candidate speed cap at once: one spline evaluation for all their grids
    prs = [Profile(sp.length, 0.0, 0.0, vtop * f, amax, jmax) for f in tol.SMOOTH_SPEED_FRACTIONS]
    grids = [np.append(np.arange(0.0, p.duration, GRID_STEP), p.duration) for p in prs]
    s, sd, sdd, sddd = (
        np.concatenate(x)
        for x in zip(*(p.derivs(t) for p, t in zip(prs, grids, strict=True)), strict=True)
    )
    _, g1, g2, g3 = sp.eval(s, 3)
    q2 = np.abs(g2 * sd[:, None] ** 2 + g1 * sdd[:, None]) / lim.acceleration
    q3 = (
        np.abs(g3 * sd[:, None] ** 3 + 3 * g2 * (sd * sdd)[:, None] + g1 * sddd[:, None]) / lim.jerk
    )
    at_ = np.cumsum([0] + [len(t) for t in grids[:-1]])
    r2 = np.maximum.reduceat(q2.max(axis=1), at_)
    r3 = np.maximum.reduceat(q3.max(axis=1), at_)
    ks = (1 + GRID_MARGIN) * np.maximum(1.0, np.maximum(np.sqrt(r2), np.cbrt(r3)))
    best = int(np.argmin(ks * np.array([p.duration for p in prs])))
    k, pr = float(ks[best]), prs[best]

    def at(t):
        (X,) = sp.eval(pr.at(t / k))
        X[t <= 0] = P[0]
        X[t >= k * pr.duration] = P[-1]
        return X, np.full(len(t), -1)

    return _Run(k * pr.duration, at, "smooth")


class _Fallback(Exception):
    """This way of timing a run does not apply or does not hold: try the next one."""


def _blend(P: np.ndarray, lim: Limits, radius: np.ndarray) -> _Run:
    """Straight parts + corner blends; radius (n-1,) per interior waypoint [rad] (> 0)."""
    D = np.diff(P, axis=0)
    L = np.linalg.norm(D, axis=1)
    d = D / L[:, None]
    n = len(L)  # segments
    r = np.concatenate([[0.0], radius, [0.0]])  # (n+1,) per waypoint
    ell = L - r[:-1] - r[1:]  # straight part of each segment
    if (ell < -1e-12).any():
        raise PlanningError("blend radii overlap")
    ell = np.maximum(ell, 0.0)
    seg = [
        tuple(rate_along(x, d[i]) for x in (lim.velocity, lim.acceleration, lim.jerk))
        for i in range(n)
    ]
    cap = np.zeros(n + 1)
    for k in range(1, n):
        dl = np.abs(d[k] - d[k - 1])
        vel = lim.velocity / np.maximum(np.maximum(np.abs(d[k]), np.abs(d[k - 1])), _EPS)
        with np.errstate(divide="ignore"):
            acc = np.sqrt(lim.acceleration * r[k] / (0.75 * dl))
            jrk = np.cbrt(lim.jerk * r[k] ** 2 / (1.5 * dl))
        cap[k] = float(np.min(np.minimum(vel, np.minimum(acc, jrk))))
    sig = cap.copy()
    for i in range(n):  # forward, then backward: each straight part can make its change
        sig[i + 1] = min(sig[i + 1], reach(sig[i], ell[i] * (1 - 1e-9), *seg[i]))
    for i in range(n - 1, -1, -1):
        sig[i] = min(sig[i], reach(sig[i + 1], ell[i] * (1 - 1e-9), *seg[i]))
    if (sig[1:-1] < tol.BLEND_MIN_SPEED).any():
        raise _Fallback("a corner would be passed almost at rest")
    pieces = []  # (t0, duration, kind, data)
    t0 = 0.0
    for i in range(n):
        if i > 0:  # blend at waypoint i
            tau = 2 * r[i] / sig[i]
            pieces.append((t0, tau, "blend", i))
            t0 += tau
        if ell[i] > 0:
            pr = Profile(float(ell[i]), float(sig[i]), float(sig[i + 1]), *seg[i])
            if not pr.monotone:
                raise _Fallback("a straight part would overshoot")
            pieces.append((t0, pr.duration, "line", (i, pr)))
            t0 += pr.duration
    starts = np.array([p[0] for p in pieces])

    def at(t):
        X = np.empty((len(t), P.shape[1]))
        where = np.full(len(t), -1)
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
        for pi in sorted(set(k.tolist())):  # not np.unique: it loads numpy.ma
            sel = k == pi
            t_start, tau, kind, data = pieces[pi]
            h = np.clip(t[sel] - t_start, 0.0, tau)
            if kind == "line":
                i, pr = data
                s = r[i] + pr.at(h)
                X[sel] = P[i] + np.outer(s, d[i])
                where[sel] = i
            else:
                i = data
                x = (h / tau)[:, None]
                A = P[i] - r[i] * d[i - 1]
                X[sel] = A + sig[i] * tau * (x * d[i - 1] + (x**3 - x**4 / 2) * (d[i] - d[i - 1]))
        X[t <= 0] = P[0]
        X[t >= t0] = P[-1]
        return X, where

    run = _Run(t0, at, "blend")
    run.pieces = pieces  # for blaming a blend when a chord collides
    return run


# ------------------------------------------------------------------ sampling and checks


def _turns(P: np.ndarray) -> np.ndarray:
    """(n-1,) angle [rad] between consecutive segments of the polyline P (n, d)."""
    D = np.diff(P, axis=0)
    u = D / np.linalg.norm(D, axis=1)[:, None]
    return np.arccos(np.clip((u[1:] * u[:-1]).sum(axis=1), -1.0, 1.0))


def _sample(run: _Run, dt: float, P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times (m,), positions (m, d), segment index (m,)): the run stretched to a whole
    number of dt (slower, so within the limits) and sampled every dt."""
    n = max(1, math.ceil(run.duration / dt - 1e-9))
    t = np.arange(n + 1) * (run.duration / n)
    X, where = run.at(t)
    X[0], X[-1] = P[0], P[-1]
    return t, X, where


def _first_bad(
    X: np.ndarray, where: np.ndarray, valid: Callable | None, lim: Limits, P: np.ndarray
) -> tuple[int | None, int]:
    """(index k of the first chord X[k] -> X[k+1] off the path that collides or leaves the
    joint limits, or None; configurations checked).

    Chords on one segment of the path P (n, d) are skipped; the others are cut as the
    plan checker cuts them (CHECK_STEP), and of those configurations the ones within
    TRAJECTORY_UNCHECKED_DEVIATION of the path (every joint) are not collision-checked
    (module doc of planner.timing.timeplan: what that tolerance is worth at the hand)."""
    ks = np.flatnonzero((where[:-1] != where[1:]) | (where[:-1] < 0))
    if not len(ks):
        return None, 0
    dq = X[ks + 1] - X[ks]
    m = np.maximum(1, np.ceil(np.abs(dq).max(axis=1) / tol.CHECK_STEP - 1e-9)).astype(int)
    chord = np.repeat(np.arange(len(ks)), m)
    step = np.arange(len(chord)) - np.repeat(np.cumsum(m) - m, m) + 1  # 1..m per chord
    Q = X[ks][chord] + dq[chord] * (step / m[chord])[:, None]
    out = ((Q < lim.lower - 1e-9) | (Q > lim.upper + 1e-9)).any(axis=1)
    need = out | (_deviation(Q, P) > tol.TRAJECTORY_UNCHECKED_DEVIATION)
    checked = 0
    for i in np.flatnonzero(need):
        if out[i]:
            return int(ks[chord[i]]), checked
        if valid is None:
            continue
        checked += 1
        if not valid(Q[i]):
            return int(ks[chord[i]]), checked
    return None, checked


def _deviation(Q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(m,) distance (max over joints) of each configuration Q (m, d) from the polyline P."""
    A, D = P[:-1], np.diff(P, axis=0)
    L2 = np.maximum((D * D).sum(axis=1), _EPS)
    t = np.clip(np.einsum("kmj,mj->km", Q[:, None, :] - A[None], D) / L2, 0.0, 1.0)
    return np.abs(A[None] + t[..., None] * D[None] - Q[:, None, :]).max(axis=2).min(axis=1)


def limit_violation(X: np.ndarray, dt: float, lim: Limits) -> str | None:
    """What the plan checker would say about samples X (m, d) every dt [s], or None:
    finite-difference velocity, acceleration, jerk within the limits, rest at both ends."""
    V = np.diff(X, axis=0) / dt
    Acc = np.diff(V, axis=0) / dt
    for what, Y, lim_ in (
        ("velocity", V, lim.velocity),
        ("acceleration", Acc, lim.acceleration),
        ("jerk", np.diff(Acc, axis=0) / dt, lim.jerk),
    ):
        if len(Y) and (np.abs(Y) > lim_ * (1 + 1e-6)).any():
            k, j = np.unravel_index(int((np.abs(Y) / lim_).argmax()), Y.shape)
            return f"joint {j} {what} {abs(Y[k, j]):.4g} exceeds {lim_[j]:.4g} at sample {k}"
    rest = lim.acceleration * dt * (1 + 1e-6) + 1e-9
    if len(V) and ((np.abs(V[0]) > rest).any() or (np.abs(V[-1]) > rest).any()):
        return "does not start and end at rest"
    return None


@dataclass
class _Out:
    samples: list
    stops: int = 0
    checked: int = 0
    methods: tuple = ()


def _time_run(P, lim, dt, valid, stop_all, radius, out: _Out) -> None:
    """Time waypoints P (n, d) from rest to rest, appending sample blocks to out."""
    if len(P) == 2 or stop_all:
        for i in range(len(P) - 1):
            _, X, _ = _sample(_straight(P[i], P[i + 1], 0, lim), dt, P[i : i + 2])
            out.samples.append(X)
            out.methods += ("straight",)
        out.stops += len(P) - 2
        return
    turns = _turns(P)
    if turns.max() <= tol.SMOOTH_MAX_TURN:
        try:
            run = _smooth(P, lim)
            _, X, where = _sample(run, dt, P)
            bad, n = _first_bad(X, where, valid, lim, P)
            out.checked += n
            if bad is None and limit_violation(X, dt, lim) is None:
                out.samples.append(X)
                out.methods += ("smooth",)
                return
        except _Fallback:
            pass
    if radius is None:
        L = np.linalg.norm(np.diff(P, axis=0), axis=1)
        radius = tol.BLEND_FRACTION * np.minimum(L[:-1], L[1:])
    stop = turns > tol.BLEND_MAX_TURN
    halvings = np.zeros(len(radius), dtype=int)
    while not stop.any():
        try:
            run = _blend(P, lim, radius)
        except _Fallback:
            stop[:] = True
            break
        t, X, where = _sample(run, dt, P)
        bad, n = _first_bad(X, where, valid, lim, P)
        out.checked += n
        if bad is None:
            if limit_violation(X, dt, lim) is not None:
                stop[:] = True  # never seen; exact stops are the safe way
                break
            out.samples.append(X)
            out.methods += ("blend",)
            return
        # blame the blends the bad chord touches (t is stretched: scale back)
        scale = run.duration / t[-1]
        t0, t1 = t[bad] * scale, t[bad + 1] * scale
        hit = [
            i
            for (ts, tau, kind, i) in run.pieces
            if kind == "blend" and ts <= t1 and ts + tau >= t0
        ]
        for i in hit or range(1, len(P) - 1):
            halvings[i - 1] += 1
            radius[i - 1] /= 2
            if halvings[i - 1] > tol.BLEND_HALVINGS:
                stop[i - 1] = True
    # stop at the marked corners: time the pieces between them on their own
    cut = [0, *(np.flatnonzero(stop) + 1).tolist(), len(P) - 1]
    out.stops += len(cut) - 2
    for a, b in zip(cut[:-1], cut[1:], strict=True):
        sub = None if radius is None else radius[a : b - 1].copy()
        _time_run(P[a : b + 1], lim, dt, valid, False, sub, out)


def finite_path(path: np.ndarray) -> np.ndarray:
    """The path as a float64 (n, d) array [rad]; PlanningError unless it is one, finite,
    with at least one waypoint."""
    P = np.asarray(path, dtype=np.float64)
    if P.ndim != 2 or len(P) < 1 or not np.isfinite(P).all():
        raise PlanningError(f"a path must be a finite (n, d) array, got shape {P.shape}")
    return P


def time_path(
    path: np.ndarray,
    limits: Limits,
    dt: float = tol.TRAJECTORY_DT,
    valid: Callable[[np.ndarray], bool] | None = None,
    stop_all: bool = False,
) -> Timed:
    """A timed trajectory along the joint path (n, d) [rad], sampled every dt [s].

    valid(q) : is configuration q (d,) collision-free (None: not checked, e.g. free space);
        called only where the trajectory leaves the path's segments.
    stop_all : stop at every waypoint (the baseline; every sample on the path).
    Raises PlanningError for a dt outside (0, TRAJECTORY_MAX_DT] or a bad path.
    """
    check_dt(dt)
    P = finite_path(path)
    Q = moving_waypoints(P)
    if len(Q) == 1:  # nothing moves: two samples at the start
        return Timed(np.stack([P[0], P[-1]]), dt, 0, (), 0)
    lim = limits.fraction(tol.TIMING_LIMIT_FRACTION)
    for stop in (stop_all, True):  # stopping at every waypoint: on the path, always safe
        out = _Out([])
        _time_run(Q, lim, dt, valid, stop, None, out)
        X = np.vstack([out.samples[0]] + [s[1:] for s in out.samples[1:]])
        X[0], X[-1] = P[0], P[-1]
        why = limit_violation(X, dt, limits)
        if why is None:
            return Timed(X, dt, out.stops, out.methods, out.checked)
    # a bug, not an input problem: say so rather than return a trajectory that breaks it
    raise PlanningError(f"timing: the trajectory breaks a limit: {why}")


def check_dt(dt) -> float:
    """dt [s] if it is a number in (0, TRAJECTORY_MAX_DT], else PlanningError."""
    ok = isinstance(dt, int | float) and not isinstance(dt, bool) and math.isfinite(dt)
    if not ok or not 0 < dt <= tol.TRAJECTORY_MAX_DT:
        raise PlanningError(f"dt must be in (0, {tol.TRAJECTORY_MAX_DT:g}] s, got {dt!r}")
    return float(dt)
