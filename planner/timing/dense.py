"""Timing a dense chain of waypoints that must stay in a narrow band: a screw move's IK
waypoints along its helix (planner.assembly.screw_steps), ~0.005 rad apart.

``time_path`` splines such a chain only where no waypoint turns sharply (else it blends
every corner), and cannot know the band: a fast spline's chords between samples cut
inside the curved path by micrometres, which on a 4 mm pitch read as milliradians of turn
(the format infers s from the axial offset), and its caller's only fallback was a stop at
every waypoint (the four-legged table's screw moves took 6.8x their time-optimal bound,
one turn 23x). Here:

- the chain is cut only at its sharp corners (a turn > SMOOTH_MAX_TURN between two
  segments: the exact IK step onto the helix at a turn's start, the last steps before a
  joint limit), where the trajectory stops; each piece between is one C2 spline run
  (``trajectory._smooth``: one jerk-limited profile along the spline through all its
  waypoints), its velocity limit times each of DENSE_SPEED_FRACTIONS in turn;
- its samples, every dt, are *chord-centred*: the checker interpolates linearly between
  samples (at CHECK_STEP), and a chord of a curved path cuts inside it by its sagitta
  c'' h^2 / 8 (h = dt): every interior sample is moved outwards by half of that,
  -(X[k+1] - 2 X[k] + X[k-1]) / 16, so samples and chords straddle the curve, each at most
  half the sagitta off it (a filter that adds up to a quarter of the highest-frequency
  content of the differences: the spline is timed with its acceleration and jerk limits
  times DENSE_CENTRING_MARGIN, and the samples are checked);
- the samples and every configuration between them at CHECK_STEP (as the checker cuts
  them) must pass ``accept`` (e.g. the thread's collision rule, which holds only on the
  helix band) and the joint limits (position box, finite-difference velocity, acceleration
  and jerk); the fastest fraction that passes is kept;
- where no fraction passes, the piece stops at the waypoint nearest the slowest attempt's
  first failure and both halves are timed the same way (at most DENSE_MAX_SPLITS such
  stops a move); a piece shorter than DENSE_MIN_CHAIN waypoints, or beyond that budget,
  stops at every waypoint (its samples on the path's segments), and is checked too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import PlanningError
from planner.timing.profile import Limits, Spline, lower_bound, moving_waypoints
from planner.timing.trajectory import (
    Timed,
    _sample,
    _smooth,
    _straight,
    _turns,
    check_dt,
    finite_path,
    limit_violation,
)


def chords(X: np.ndarray, step: float = tol.CHECK_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(Q (m, d), chord (m,)): the configurations the plan checker checks along samples X
    (n, d) [rad] (each chord cut into ceil(max |dq| / step) parts, X[0] first, as
    planner.world.motion.densify) and the index k of the chord X[k] -> X[k+1] each lies on."""
    D = np.diff(X, axis=0)
    m = np.maximum(1, np.ceil(np.abs(D).max(axis=1) / step - 1e-9)).astype(np.int64)
    k = np.repeat(np.arange(len(D)), m)
    frac = (np.arange(len(k)) - np.repeat(np.cumsum(m) - m, m) + 1) / m[k]
    Q = np.vstack([X[:1], X[k] + D[k] * frac[:, None]])
    return Q, np.concatenate([[0], k])


def centre(X: np.ndarray) -> np.ndarray:
    """Samples X (n, d) with each interior one moved out by half its chords' sagitta
    (module doc); the end samples stay."""
    Y = X.copy()
    Y[1:-1] -= (X[2:] - 2.0 * X[1:-1] + X[:-2]) / 16.0
    return Y


def first_violation(X: np.ndarray, dt: float, lim: Limits) -> int | None:
    """Index of the first sample of X (n, d) at which a joint leaves its position range, or
    a finite-difference velocity / acceleration / jerk there exceeds lim, or the ends are
    not at rest; None if none (limit_violation's rules)."""
    out = np.flatnonzero(((X < lim.lower - 1e-9) | (X > lim.upper + 1e-9)).any(axis=1))
    first = [int(out[0])] if len(out) else []
    Y = X
    for limit in (lim.velocity, lim.acceleration, lim.jerk):
        Y = np.diff(Y, axis=0) / dt
        bad = np.flatnonzero((np.abs(Y) > limit * (1 + 1e-6)).any(axis=1))
        if len(bad):
            first.append(int(bad[0]))
    if limit_violation(X, dt, lim) is not None and not first:  # the rest rule
        first.append(0)
    return min(first) if first else None


@dataclass
class _Acc:
    blocks: list
    stops: int = 0
    checked: int = 0
    splits: int = 0
    methods: tuple = ()


def _check(X: np.ndarray, accept: Callable, acc: _Acc) -> int | None:
    """The sample index whose chord first fails ``accept``, or None."""
    Q, k = chords(X)
    acc.checked += len(Q)
    n = int(accept(Q))
    return None if n >= len(Q) else int(k[n])


def _every_waypoint(P, lim, dt, accept, acc: _Acc) -> None:
    X = [P[:1]]
    for i in range(len(P) - 1):
        _, Y, _ = _sample(_straight(P[i], P[i + 1], 0, lim), dt, P[i : i + 2])
        X.append(Y[1:])
    X = np.vstack(X)
    if _check(X, accept, acc) is not None:
        raise PlanningError("a stop at every waypoint leaves the band: the path itself does")
    acc.blocks.append(X)
    acc.stops += len(P) - 2
    acc.methods += ("straight",)


def _chain(P, lim, limits, dt, accept, acc: _Acc) -> None:
    """Time the smooth chain P (n, d) from rest to rest into acc (module doc)."""
    if len(P) < max(tol.DENSE_MIN_CHAIN, 3) or acc.splits >= tol.DENSE_MAX_SPLITS:
        _every_waypoint(P, lim, dt, accept, acc)
        return
    sp = Spline(P)
    bad = 0
    for f in tol.DENSE_SPEED_FRACTIONS:
        m = tol.DENSE_CENTRING_MARGIN
        slow = Limits(lim.velocity * f, lim.acceleration * m, lim.jerk * m, lim.lower, lim.upper)
        _, X, _ = _sample(_smooth(P, slow, sp), dt, P)
        X = centre(X)
        bad = first_violation(X, dt, limits)
        if bad is None:
            bad = _check(X, accept, acc)
        if bad is None:
            acc.blocks.append(X)
            acc.methods += (f"dense {f:g}",)  # the speed fraction it holds at
            return
    # stop where the slowest attempt first failed, and time the two halves
    j = int(np.argmin(np.abs(P - X[bad]).max(axis=1)))
    j = min(max(j, 1), len(P) - 2)
    acc.splits += 1
    acc.stops += 1
    _chain(P[: j + 1], lim, limits, dt, accept, acc)
    _chain(P[j:], lim, limits, dt, accept, acc)


def time_dense(
    path: np.ndarray,
    limits: Limits,
    dt: float,
    accept: Callable[[np.ndarray], int],
) -> Timed:
    """A timed trajectory along the dense joint path (n, d) [rad], sampled every dt [s]
    (module doc), within ``limits`` and accepted by ``accept`` at every configuration the
    plan checker checks.

    accept(Q) : how many of the configurations Q (m, d), from the first, are acceptable
        (m: all; e.g. planner.assembly.screw_steps.ThreadCheck.free).
    Raises PlanningError for a bad dt or path, or where even a stop at every waypoint of
    some piece is not accepted (the path itself is not)."""
    check_dt(dt)
    P = moving_waypoints(finite_path(path))
    acc = _Acc([])
    if len(P) == 1:
        return Timed(np.stack([P[0], P[0]]), dt, 0, (), 0)
    lim = limits.fraction(tol.TIMING_LIMIT_FRACTION)
    sharp = np.flatnonzero(_turns(P) > tol.SMOOTH_MAX_TURN) + 1 if len(P) > 2 else []
    cut = [0, *list(sharp), len(P) - 1]
    acc.stops += len(cut) - 2
    for a, b in zip(cut[:-1], cut[1:], strict=True):
        _chain(P[a : b + 1], lim, limits, dt, accept, acc)
    X = np.vstack([acc.blocks[0]] + [x[1:] for x in acc.blocks[1:]])
    why = limit_violation(X, dt, limits)
    if why is not None:  # each block is within them and joins at rest: a bug
        raise PlanningError(f"dense timing: the trajectory breaks a limit: {why}")
    return Timed(X, dt, acc.stops, acc.methods, acc.checked)


def stop_bound(path: np.ndarray, limits: Limits) -> float:
    """The time-optimal bound [s] along the path (n, d) (profile.lower_bound) resting at
    its sharp corners (turn > SMOOTH_MAX_TURN), where ``time_dense`` stops and any
    trajectory that follows the path must (lower_bound passes them at speed)."""
    P = moving_waypoints(path)
    if len(P) < 3:
        return lower_bound(P, limits)
    cut = [0, *(np.flatnonzero(_turns(P) > tol.SMOOTH_MAX_TURN) + 1).tolist(), len(P) - 1]
    return sum(lower_bound(P[a : b + 1], limits) for a, b in zip(cut[:-1], cut[1:], strict=True))
