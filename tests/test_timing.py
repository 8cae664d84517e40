"""planner/timing/trajectory.py: limits hold on the samples' finite differences, rest to rest, ends
exact, no stops where the limits allow none, and collisions make blends smaller / stop."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.errors import PlanningError
from planner.timing.profile import lower_bound
from planner.timing.trajectory import Limits, limit_violation, time_path

# Panda: URDF velocities, Franka's acceleration and jerk limits (../shared/formats)
LIM = Limits(
    np.array([2.175] * 4 + [2.61] * 3),
    np.array([15, 7.5, 10, 12.5, 15, 20, 20.0]),
    np.array([7500, 3750, 5000, 6250, 7500, 10000, 10000.0]),
    np.array([-2.9, -1.76, -2.9, -3.07, -2.9, -0.02, -2.9]),
    np.array([2.9, 1.76, 2.9, -0.07, 2.9, 3.75, 2.9]),
)
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


def _fd_ok(X, dt, lim=LIM):
    assert limit_violation(X, dt, lim) is None


def _chain(rng, n=17, step=0.02, turn=0.02):
    """A chain of IK-like waypoints: small steps, small turns."""
    d = rng.normal(size=7)
    d /= np.linalg.norm(d)
    P = [HOME.copy()]
    for _ in range(n - 1):
        d = d + turn * rng.normal(size=7)
        d /= np.linalg.norm(d)
        P.append(P[-1] + step * d)
    return np.array(P)


def _dist_to_polyline(X, P):
    A, D = P[:-1], np.diff(P, axis=0)
    L2 = (D * D).sum(axis=1)
    t = np.clip(np.einsum("kmj,mj->km", X[:, None] - A[None], D) / L2, 0, 1)
    return np.abs(A[None] + t[..., None] * D[None] - X[:, None]).max(axis=2).min(axis=1)


@pytest.mark.parametrize("dt", [0.01, 0.001, 0.0033, 0.05])
def test_random_paths_respect_every_limit_at_any_dt(dt):
    rng = np.random.default_rng(int(dt * 1e4))
    for k in range(12):
        if k % 3 == 0:
            P = _chain(rng)
        else:  # RRT-like: a few long segments with real corners
            P = HOME + np.cumsum(rng.uniform(-0.6, 0.6, size=(rng.integers(2, 6), 7)), axis=0)
            P[0] = HOME
        tr = time_path(P, LIM, dt)
        X = tr.positions
        _fd_ok(X, dt)
        assert np.abs(X[0] - P[0]).max() == 0 and np.abs(X[-1] - P[-1]).max() == 0
        assert tr.duration == pytest.approx((len(X) - 1) * dt)
        assert tr.duration >= lower_bound(P, LIM) - 1e-9


def test_rest_to_rest_within_the_checker_rule():
    P = np.array([HOME, HOME + 0.8])
    for dt in (0.01, 0.05, 0.002):
        X = time_path(P, LIM, dt).positions
        v0, v1 = (X[1] - X[0]) / dt, (X[-1] - X[-2]) / dt
        assert (np.abs(v0) <= LIM.acceleration * dt).all()
        assert (np.abs(v1) <= LIM.acceleration * dt).all()


def test_single_segment_stays_on_it_and_is_near_time_optimal():
    P = np.array([HOME, HOME + np.array([1.2, -0.4, 0.3, 0.2, 0.0, 0.5, -0.9])])
    tr = time_path(P, LIM, 0.01)
    assert _dist_to_polyline(tr.positions, P).max() < 1e-12
    # the jerk phases and the whole-dt rounding cost little
    assert tr.duration <= 1.05 * lower_bound(P, LIM) + 0.02


def test_chain_of_waypoints_is_not_stopped_at():
    rng = np.random.default_rng(7)
    P = _chain(rng)
    tr = time_path(P, LIM, 0.01)
    base = time_path(P, LIM, 0.01, stop_all=True)
    assert tr.stops == 0 and base.stops == len(P) - 2
    assert tr.duration < 0.4 * base.duration
    assert tr.duration <= 1.3 * lower_bound(P, LIM)
    # splined through the waypoints: close to the polyline
    assert _dist_to_polyline(tr.positions, P).max() < 1e-3


def test_corner_is_blended_without_stopping_when_free():
    P = np.array([HOME, HOME + [0.8, 0, 0, 0, 0, 0, 0], HOME + [0.8, 0.6, 0, 0, 0, 0, 0]])
    tr = time_path(P, LIM, 0.01)
    assert tr.stops == 0 and "blend" in tr.methods
    assert tr.duration < time_path(P, LIM, 0.01, stop_all=True).duration - 0.1
    assert tr.duration <= 1.3 * lower_bound(P, LIM)


def test_blend_that_collides_becomes_smaller_then_an_exact_stop():
    corner = HOME + [0.8, 0, 0, 0, 0, 0, 0]
    P = np.array([HOME, corner, corner + [0, 0.6, 0, 0, 0, 0, 0]])
    calls = []

    def valid_far(q):  # forbids configurations more than 0.02 rad inside the corner
        calls.append(1)
        return not (q[0] < corner[0] - 0.02 and q[1] > corner[1] + 0.02)

    tr = time_path(P, LIM, 0.01, valid_far)
    assert calls and tr.stops == 0  # a smaller blend does
    assert all(valid_far(x) for x in tr.positions)

    def valid_none(q):  # nothing off the polyline is allowed
        return _dist_to_polyline(q[None], P)[0] < 1e-9

    tr = time_path(P, LIM, 0.01, valid_none)
    assert tr.stops == 1
    assert _dist_to_polyline(tr.positions, P).max() < 1e-12
    assert any(np.abs(x - corner).max() < 1e-12 for x in tr.positions)  # a sample on it
    _fd_ok(tr.positions, 0.01)


def test_trajectory_stays_inside_the_joint_limits():
    lo = LIM.lower.copy()
    a = HOME.copy()
    a[3] = LIM.upper[3]  # along the upper limit of joint 4, turning at it
    P = np.array([a - [0.6, 0, 0, 0.5, 0, 0, 0], a, a - [0, 0.7, 0, 0.5, 0, 0, 0]])
    tr = time_path(P, LIM, 0.01, lambda q: True)
    assert (tr.positions <= LIM.upper + 1e-9).all() and (tr.positions >= lo - 1e-9).all()


def test_degenerate_paths():
    one = time_path(HOME[None], LIM, 0.01)
    assert one.positions.shape == (2, 7) and one.duration == pytest.approx(0.01)
    dup = time_path(np.array([HOME, HOME, HOME + 0.1, HOME + 0.1]), LIM, 0.01)
    _fd_ok(dup.positions, 0.01)


@pytest.mark.parametrize("dt", [0, -0.01, 0.0501, float("nan"), float("inf"), "0.01", None])
def test_bad_dt_is_refused(dt):
    with pytest.raises(PlanningError, match="dt must be in"):
        time_path(np.array([HOME, HOME + 0.1]), LIM, dt)


def test_lower_bound_matches_a_trapezoid():
    # one joint, 1 rad: accelerate at 15 to 2.175 rad/s, cruise, brake
    P = np.array([HOME, HOME + [1.0, 0, 0, 0, 0, 0, 0]])
    v, a = 2.175, 15.0
    assert lower_bound(P, LIM) == pytest.approx(1.0 / v + v / a)


def test_same_input_same_trajectory():
    rng = np.random.default_rng(3)
    P = _chain(rng)
    a, b = time_path(P, LIM, 0.01), time_path(P, LIM, 0.01)
    assert np.array_equal(a.positions, b.positions)


def test_clamped_spline_is_scipys():
    """planner.timing.trajectory fits its splines without scipy (import time): same coefficients."""
    from scipy.interpolate import CubicSpline

    from planner.timing.profile import clamped_spline

    rng = np.random.default_rng(4)
    for n in (2, 3, 4, 9, 40):
        P = rng.normal(size=(n, 7))
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
        d0 = (P[1] - P[0]) / (u[1] - u[0])
        d1 = (P[-1] - P[-2]) / (u[-1] - u[-2])
        ref = CubicSpline(u, P, bc_type=((1, d0), (1, d1))).c
        assert np.abs(clamped_spline(u, P) - ref).max() < 1e-10
