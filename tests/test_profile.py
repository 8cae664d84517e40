"""The timing's building blocks: 1-DoF ruckig profiles, reachable speeds, the spline."""

import numpy as np
import pytest

from planner.timing.profile import Profile, Spline, rate_along, reach, speed_change


@pytest.mark.parametrize("v0,v1", [(0.0, 0.0), (0.3, 0.0), (0.0, 0.5), (0.4, 0.4)])
def test_a_profile_runs_from_its_start_to_its_end_within_its_limits(v0, v1):
    vmax, amax, jmax = 1.0, 2.0, 10.0
    p = Profile(0.8, v0, v1, vmax, amax, jmax)
    t = np.linspace(0.0, p.duration, 2001)
    s, sd, sdd, sddd = p.derivs(t)
    assert s[0] == pytest.approx(0.0, abs=1e-12) and s[-1] == pytest.approx(0.8, abs=1e-9)
    assert sd[0] == pytest.approx(v0, abs=1e-9) and sd[-1] == pytest.approx(v1, abs=1e-9)
    assert np.abs(sd).max() <= vmax + 1e-9 and np.abs(sdd).max() <= amax + 1e-9
    assert np.abs(sddd).max() <= jmax + 1e-9
    assert np.allclose(p.at(t), s) and p.at(np.array([p.duration + 1.0]))[0] == p.length


def test_reach_is_the_speed_that_the_length_allows():
    a, j = 2.0, 10.0
    for length in (1e-3, 0.01, 0.1, 1.0):
        v = reach(0.1, length, 5.0, a, j)
        # speeding up to v (and back) fits in the length; a little faster does not
        assert speed_change(0.1, v, a, j) <= length + 1e-9
        if v < 5.0:
            assert speed_change(0.1, v * 1.001 + 1e-6, a, j) > length
    assert reach(0.0, 100.0, 0.7, a, j) == 0.7


def test_rate_along_a_direction_is_limited_by_its_tightest_joint():
    lim = np.array([1.0, 2.0, 4.0])
    d = np.array([0.6, 0.8, 0.0])
    assert rate_along(lim, d) == pytest.approx(min(1.0 / 0.6, 2.0 / 0.8))
    assert rate_along(lim, np.zeros(3)) == np.inf


def test_the_spline_passes_through_its_waypoints_with_a_bounded_slope():
    P = np.array([[0.0, 0.0], [0.1, 0.05], [0.2, 0.05], [0.3, 0.0]])
    sp = Spline(P)
    (X,) = sp.eval(sp.x)
    assert np.allclose(X, P, atol=1e-12)
    s = np.linspace(0.0, sp.length, 4001)
    _, d1 = sp.eval(s, 1)
    assert np.abs(d1).max(axis=0) == pytest.approx(sp.max_slope(), rel=1e-3)
