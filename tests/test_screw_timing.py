"""planner.timing.dense on screw moves (issue 26 item 4): the turns of generated bolts
(random hand, pitch, turns and place; planner.world.screw_moves.screw_in's IK waypoints
along the helix) are timed close to their time-optimal bound, within the arm's limits,
with every configuration check-plan checks on the trajectory (samples and the chords
between them at 0.01 rad) on the helix within the band the planner trusts the thread's
overlap in (SCREW_TRUST_POS / SCREW_TRUST_ANG, far inside check-plan's); where a caller
refuses the spline, the move stops locally, its samples on the path."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb import tolerances as tol
from graspdb.errors import PlanningError
from graspdb.parts.screw import Hand, Screw
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.timing.dense import chords, stop_bound, time_dense
from planner.timing.profile import lower_bound
from planner.timing.timeplan import robot_limits
from planner.timing.trajectory import _deviation, limit_violation, time_path
from planner.world.screw_moves import Turn, screw_in
from tests.test_screw_moves import _grasps

DT = tol.TRAJECTORY_DT
# a turn's duration against its bound (velocity and acceleration only, corners at speed):
# measured 1.06-1.09 on the plans' full turns; the margin is for the jerk-limited starts
RATIO = 1.2


def _bolt(seed: int):
    rng = np.random.default_rng(seed)
    hand = Hand("right" if rng.random() < 0.5 else "left")
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), rng.uniform(0.003, 0.005),
               round(rng.uniform(1.0, 1.6), 2), hand, 0.002)  # fmt: skip
    home = np.eye(4)
    home[:3, 3] = [rng.uniform(0.4, 0.6), rng.uniform(-0.2, 0.2), 0.0005]
    return sc, home


def _band(robot, sc, home, E):
    """accept(Q): how many configurations from the first hold the part in the trust band."""
    inv_home, inv_E = np.linalg.inv(home), np.linalg.inv(E)

    def accept(Q):
        G = np.stack([inv_home @ robot.fk(q) @ inv_E for q in Q])
        off = np.flatnonzero(~sc.on(G, tol.SCREW_TRUST_POS, tol.SCREW_TRUST_ANG))
        return int(off[0]) if len(off) else len(Q)

    return accept


@pytest.fixture(scope="module")
def turns():
    robot = Robot(robot_spec("panda"), np.eye(4))
    out = []
    for seed in range(3):
        sc, home = _bolt(seed)
        res = screw_in(robot, sc, home, _grasps(), np.asarray(robot.spec.home))
        assert res.complete, res.reason
        for t in res.turns:
            # as the planner does (screw_steps.Screwer.turn_in): the turn ends before the
            # path itself leaves the band, at a waypoint or a segment's midpoint (near a
            # joint limit its steps grow)
            band = _band(robot, sc, home, t.hand_in_part)
            Q, k = chords(t.path)
            n = band(Q)
            P = t.path if n == len(Q) else t.path[: k[n] + 1]
            P = P[: band((P[1:] + P[:-1]) / 2.0) + 1]
            if len(P) > 20:
                out.append((robot, sc, home, Turn(t.s[: len(P)], P, t.hand_in_part)))
    return out


def test_turns_are_timed_near_their_bound_on_the_helix(turns):
    assert len(turns) >= 5
    for robot, sc, home, t in turns:
        lim = robot_limits(robot)
        accept = _band(robot, sc, home, t.hand_in_part)
        tr = time_dense(t.path, lim, DT, accept)
        assert limit_violation(tr.positions, DT, lim) is None
        assert np.abs(tr.positions[[0, -1]] - t.path[[0, -1]]).max() < 1e-9
        Q, _ = chords(tr.positions)
        assert accept(Q) == len(Q)  # every configuration check-plan checks
        assert len(Q) > len(tr.positions)  # ... which includes points between the samples
        bound = lower_bound(t.path, lim)
        assert tr.duration <= RATIO * bound, (tr.duration, bound, tr.methods)
        assert tr.duration <= RATIO * stop_bound(t.path, lim)


def test_stopping_at_every_waypoint_is_far_slower(turns):
    """The old fallback (a stop at every waypoint) against the dense timing: what the
    ratio above measures is not there by construction."""
    robot, sc, home, t = max(turns, key=lambda x: len(x[3].path))
    lim = robot_limits(robot)
    slow = time_path(t.path, lim, DT, None, stop_all=True)
    fast = time_dense(t.path, lim, DT, _band(robot, sc, home, t.hand_in_part))
    assert slow.duration > 3 * fast.duration


def test_a_refused_spline_stops_locally_on_the_path(turns):
    """A caller that accepts only configurations on the path's segments: the spline is
    refused, the move stops where it failed and finally at every waypoint of what is
    left, its samples on the path; a caller that refuses everything: PlanningError."""
    robot, sc, home, t = turns[0]
    lim = robot_limits(robot)
    P = t.path[:60]

    def on_path(Q):
        off = np.flatnonzero(_deviation(Q, P) > 1e-9)
        return int(off[0]) if len(off) else len(Q)

    tr = time_dense(P, lim, DT, on_path)
    assert tr.stops > 0 and "straight" in tr.methods
    assert _deviation(chords(tr.positions)[0], P).max() <= 1e-9
    assert limit_violation(tr.positions, DT, lim) is None
    with pytest.raises(PlanningError, match="band"):
        time_dense(P, lim, DT, lambda Q: 0)


def test_a_sharp_corner_is_a_stop(turns):
    """A kink (the exact IK step onto the helix at a turn's start) is a stop, and the
    smooth stretch after it is still one spline run."""
    robot, sc, home, t = turns[0]
    lim = robot_limits(robot)
    kink = t.path[0] + np.array([1e-4, 0, 0, 0, 0, 0, 0])
    P = np.vstack([kink, t.path])
    tr = time_dense(P, lim, DT, lambda Q: len(Q))
    assert tr.stops == 1 and tr.methods[0] == "straight" and tr.methods[1].startswith("dense")
    assert tr.duration <= RATIO * stop_bound(P, lim)
