"""Building blocks of the timing (``planner.timing.trajectory``): 1-DoF jerk-limited ruckig
profiles evaluated in numpy, the speeds they reach, the C2 cubic spline through a
chain of waypoints (chord-length parameter), and the time-optimal lower bound along a
polyline that the bench compares trajectories with; the per-joint `Limits` they all
take. Units: rad, s."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig
from ruckig import Trajectory as RuckigTrajectory

from graspdb.errors import PlanningError

_OTG = Ruckig(1)  # offline 1-DoF calculator: no intermediate waypoints, nothing leaves here
_EPS = 1e-12


# ------------------------------------------------------------------ limits


@dataclass(frozen=True)
class Limits:
    """Per-joint limits, each (d,): velocity [rad/s], acceleration [rad/s^2], jerk
    [rad/s^3], position lower / upper [rad]."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self) -> None:
        for k in ("velocity", "acceleration", "jerk"):
            v = np.asarray(getattr(self, k), dtype=np.float64)
            if v.ndim != 1 or not np.isfinite(v).all() or (v <= 0).any():
                raise PlanningError(f"{k} limits must be finite and positive, got {v.tolist()}")

    def fraction(self, f: float) -> Limits:
        """The same limits with velocity, acceleration and jerk times f."""
        return Limits(
            self.velocity * f, self.acceleration * f, self.jerk * f, self.lower, self.upper
        )


# ------------------------------------------------------------------ 1-DoF profiles


class Profile:
    """A 1-DoF ruckig profile s(t) from (0, v0, 0) to (length, v1, 0), evaluated in numpy."""

    def __init__(self, length: float, v0: float, v1: float, vmax: float, amax: float, jmax: float):
        inp = InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [length], [v1], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vmax], [amax], [jmax]
        tr = RuckigTrajectory(1)
        res = _OTG.calculate(inp, tr)
        if res not in (Result.Working, Result.Finished):
            raise PlanningError(f"ruckig: no profile for {length:.4g} rad ({res})")
        p = tr.profiles[0][0]
        if p.brake.duration > 0:  # only when the start exceeds the limits: never here
            raise PlanningError("ruckig: the profile starts outside the limits")
        self.t = np.concatenate([[0.0], np.cumsum(p.t)])  # (8,) phase start times
        self.j, self.a, self.v, self.p = (
            np.asarray(x, dtype=np.float64) for x in (p.j, p.a, p.v, p.p)
        )
        self.duration = float(tr.duration)
        self.length = float(length)
        ext = tr.position_extrema[0]
        self.monotone = ext.min >= -1e-9 and ext.max <= length + 1e-9

    def derivs(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(s, s', s'', s''') (k,) each at times t (k,) in [0, duration] [s]."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, 6)
        h = t - self.t[k]
        j, a, v = self.j[k], self.a[k], self.v[k]
        s = self.p[k] + h * (v + h * (a / 2 + h * j / 6))
        return s, v + h * (a + h * j / 2), a + h * j, j

    def at(self, t: np.ndarray) -> np.ndarray:
        """s(t) (k,) for times t (k,) [s], clamped to [0, duration]."""
        t = np.clip(t, 0.0, self.duration)
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, 6)
        h = t - self.t[k]
        s = self.p[k] + h * (self.v[k] + h * (self.a[k] / 2 + h * self.j[k] / 6))
        return np.where(t >= self.duration, self.length, s)


def speed_change(v0: float, v1: float, a: float, j: float) -> float:
    """Shortest distance [rad] to change speed v0 -> v1 (zero acceleration at both ends)."""
    dv = abs(v1 - v0)
    t = dv / a + a / j if dv >= a * a / j else 2.0 * math.sqrt(dv / j)
    return (v0 + v1) / 2 * t


def reach(v0: float, length: float, vmax: float, a: float, j: float) -> float:
    """Highest speed in [v0, vmax] reachable from v0 within `length` [rad] (and back)."""
    if speed_change(v0, vmax, a, j) <= length:
        return vmax
    c = a * a / j
    # acceleration-limited: (2 v0 + dv)(dv + c) = 2 a length
    b = 2 * v0 + c
    dv = (-b + math.sqrt(b * b - 4 * (2 * v0 * c - 2 * a * length))) / 2
    if dv < c:  # jerk-limited: j x^3 + 2 v0 x = length, dv = j x^2 (one real root)
        p, q = 2 * v0 / j, -length / j
        r = math.sqrt(q * q / 4 + p**3 / 27)
        x = math.copysign(abs(-q / 2 + r) ** (1 / 3), -q / 2 + r) + math.copysign(
            abs(-q / 2 - r) ** (1 / 3), -q / 2 - r
        )
        for _ in range(2):  # polish (Cardano loses digits when p dominates)
            x -= (j * x**3 + 2 * v0 * x - length) / (3 * j * x * x + 2 * v0)
        dv = j * x * x
    return min(vmax, v0 + max(0.0, dv) * (1 - 1e-9))


def rate_along(limit: np.ndarray, d: np.ndarray) -> float:
    """Largest rate along unit direction d (d,) within per-joint limits (d,)."""
    m = np.abs(d) > _EPS
    return float(np.min(limit[m] / np.abs(d[m]))) if m.any() else math.inf


def clamped_spline(x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Coefficients (4, n-1, d) of the C2 cubic spline through P (n, d) at knots x (n,),
    its end slopes those of the end chords: on [x_i, x_i+1], with h = t - x_i,
    c0 h^3 + c1 h^2 + c2 h + c3 (scipy's CubicSpline layout and numbers, without
    importing scipy on the planner's path: tests/test_timing.py compares the two)."""
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P, dtype=np.float64)
    n = len(x)
    h = np.diff(x)  # (n-1,)
    delta = np.diff(P, axis=0) / h[:, None]  # (n-1, d) chord slopes
    m = np.empty_like(P)  # slopes at the knots
    m[0], m[-1] = delta[0], delta[-1]
    if n > 2:  # C2 at the interior knots: a tridiagonal system in their slopes
        diag = 2.0 * (h[:-1] + h[1:])  # (n-2,)
        lower, upper = h[2:], h[:-2]  # (n-3,) below and above the diagonal
        b = 3.0 * (h[1:, None] * delta[:-1] + h[:-1, None] * delta[1:])
        b[0] -= h[1] * m[0]
        b[-1] -= h[-2] * m[-1]
        m[1:-1] = _tridiagonal(lower, diag, upper, b)
    c = np.empty((4, n - 1, P.shape[1]))
    c[3], c[2] = P[:-1], m[:-1]
    c[1] = (3.0 * delta - 2.0 * m[:-1] - m[1:]) / h[:, None]
    c[0] = (m[:-1] + m[1:] - 2.0 * delta) / (h**2)[:, None]
    return c


def _tridiagonal(lower: np.ndarray, diag: np.ndarray, upper: np.ndarray, b: np.ndarray):
    """x (k, d) solving the tridiagonal system (diag (k,), lower / upper (k-1,) the
    sub- and super-diagonal) x = b (k, d): the Thomas algorithm, O(k) where a dense solve
    is O(k^3) (a screw move's spline has ~1300 knots). The spline's system is strictly
    diagonally dominant (2 (h_i + h_i+1) against h_i+1 + h_i-1), so no pivoting."""
    k = len(diag)
    c = np.empty(max(k - 1, 0))
    y = np.empty_like(b)
    w = diag[0]
    y[0] = b[0] / w
    for i in range(1, k):
        c[i - 1] = upper[i - 1] / w
        w = diag[i] - lower[i - 1] * c[i - 1]
        y[i] = (b[i] - lower[i - 1] * y[i - 1]) / w
    for i in range(k - 2, -1, -1):
        y[i] -= c[i] * y[i + 1]
    return y


class Spline:
    """A C2 cubic spline through P (n, d) over chord length, evaluated from its
    coefficients (scipy's per-call overhead dominates at these sizes)."""

    def __init__(self, P: np.ndarray) -> None:
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        self.x, self.c = u, clamped_spline(u, P)  # (n,), (4, n-1, d)
        self.length = float(u[-1])

    def eval(self, s: np.ndarray, order: int = 0) -> tuple[np.ndarray, ...]:
        """Derivatives 0..order at arc parameters s (m,): each (m, d)."""
        i = np.clip(np.searchsorted(self.x, s, side="right") - 1, 0, len(self.x) - 2)
        h = (s - self.x[i])[:, None]
        c0, c1, c2, c3 = self.c[:, i]
        out = [c3 + h * (c2 + h * (c1 + h * c0))]
        if order >= 1:
            out.append(c2 + h * (2 * c1 + h * 3 * c0))
        if order >= 2:
            out.append(2 * c1 + h * 6 * c0)
        if order >= 3:
            out.append(6 * c0)
        return tuple(out)

    def max_slope(self) -> np.ndarray:
        """max |c'| per joint (d,): at the knots, and where c'' (linear) is zero inside."""
        c0, c1, c2, _ = self.c
        h = np.diff(self.x)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = -c1 / (3 * c0)  # c'' = 2 c1 + 6 c0 w = 0
        w = np.where(np.isfinite(w) & (w > 0) & (w < h), w, 0.0)
        inner = c2 + w * (2 * c1 + w * 3 * c0)
        end = c2[-1] + h[-1] * (2 * c1[-1] + h[-1] * 3 * c0[-1])
        return np.maximum(np.abs(np.vstack([c2, inner, end])).max(axis=0), 0.0)


def moving_waypoints(path: np.ndarray) -> np.ndarray:
    """The path (n, d) [rad] as float64 without the waypoints that do not move from the
    one before (by more than _EPS in any joint): (m, d), m >= 1 for n >= 1."""
    P = np.asarray(path, dtype=np.float64)
    return P[np.concatenate([[True], np.abs(np.diff(P, axis=0)).max(axis=1) > _EPS])]


def lower_bound(path: np.ndarray, limits: Limits) -> float:
    """Time-optimal duration [s] along the polyline (n, d) with velocity and acceleration
    limits only (no jerk limit) and each corner passed at whatever speed the two
    segments allow: a lower bound for any rest-to-rest trajectory that follows it."""
    P = moving_waypoints(path)
    if len(P) < 2:
        return 0.0
    D = np.diff(P, axis=0)
    L = np.linalg.norm(D, axis=1)
    d = D / L[:, None]
    v = np.array([rate_along(limits.velocity, x) for x in d])
    a = np.array([rate_along(limits.acceleration, x) for x in d])
    w = np.concatenate([[0.0], np.minimum(v[:-1], v[1:]), [0.0]])
    for i in range(len(L)):
        w[i + 1] = min(w[i + 1], math.sqrt(w[i] ** 2 + 2 * a[i] * L[i]))
    for i in range(len(L) - 1, -1, -1):
        w[i] = min(w[i], math.sqrt(w[i + 1] ** 2 + 2 * a[i] * L[i]))
    total = 0.0
    for i in range(len(L)):
        w0, w1 = w[i], w[i + 1]
        vp = min(v[i], math.sqrt((2 * a[i] * L[i] + w0 * w0 + w1 * w1) / 2))
        cruise = L[i] - (2 * vp * vp - w0 * w0 - w1 * w1) / (2 * a[i])
        total += (2 * vp - w0 - w1) / a[i] + max(0.0, cruise) / vp
    return total
