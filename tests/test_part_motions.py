"""planner.regrasp.part_motions: the finger-stroke checks on a stub world (the whole holds are
planned end to end in tests/test_planner.py)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspdb import tolerances as tol
from planner.regrasp.graph import MotionFailed
from planner.regrasp.part_motions import Fingers, HandGrasps, PartMotions


class _World:
    """Fingers collide once they close past ``wall`` (finger values below it)."""

    def __init__(self, wall: float):
        self.wall, self.calls = wall, []

    def is_valid(self, q, f, margin):
        self.calls.append((float(f), float(margin)))
        return f - margin >= self.wall


_GRIPPER = SimpleNamespace(finger_of=lambda f: f, joint_value=lambda x: x, point_speed=1.0)


def _fingers(wall):
    return Fingers(_World(wall), _GRIPPER)


def _motions(world, f_pre, finger):
    ctx = SimpleNamespace(world=world, gripper=_GRIPPER)
    grasps = HandGrasps(np.ones(len(f_pre)), np.zeros((len(f_pre), 4, 4)), finger, f_pre)
    return PartMotions(ctx, SimpleNamespace(name="P"), None, grasps, Fingers(world, _GRIPPER))


def test_a_free_stroke_is_free_and_certified_by_its_margin():
    f = _fingers(wall=0.0)
    assert f.stroke_collision(np.zeros(7), 0.04, 0.011) is None
    # certified piece by piece at the sweep margin, not stepped at 1 mm
    assert all(mg == tol.FINGER_SWEEP_MARGIN for _, mg in f.world.calls)


@pytest.mark.parametrize("wall", [0.0305, 0.02, 0.0117])
def test_the_first_collision_is_found_to_the_checkers_resolution(wall):
    fingers = _fingers(wall)
    f = fingers.stroke_collision(np.zeros(7), 0.04, 0.011)
    assert f is not None and f < wall and wall - f <= tol.FINGER_CHECK_STEP + 1e-12
    with pytest.raises(MotionFailed, match="fingers collide"):
        fingers.check_free(np.zeros(7), 0.04, 0.011, ("c", 0), "grasp")


def test_closing_stops_short_of_the_contacts():
    f = _fingers(wall=0.01)
    # closing on a part whose contacts are at 0.01 collides nowhere: the pads stop
    # GRASP_CLOSED_EPS short of them
    assert f.near_contact(0.01) == pytest.approx(0.01 + tol.GRASP_CLOSED_EPS)
    assert f.closing_free(np.zeros(7), 0.04, 0.01)
    assert not _fingers(wall=0.02).closing_free(np.zeros(7), 0.04, 0.01)


def test_the_last_release_configuration():
    q = np.arange(7.0)
    r = SimpleNamespace(steps=[{"type": "move", "path": [[0.0] * 7]}], q=q)
    assert PartMotions._last_release_q(r) is None
    r.steps += [{"type": "release"}, {"type": "move", "path": [[1.0] * 7, [2.0] * 7]}]
    assert PartMotions._last_release_q(r).tolist() == [1.0] * 7
    r.steps = [{"type": "release"}]
    assert PartMotions._last_release_q(r).tolist() == q.tolist()


class _SlotWorld:
    """At the last release (q = 0) the fingers hit a wall once opened past ``slot``; at
    the grasp (q = 1) the hand collides when it is no wider than the part (``contact``)."""

    def __init__(self, slot: float, contact: float):
        self.slot, self.contact = slot, contact

    def is_valid(self, q, f, margin):
        if not np.any(q):
            return f + margin <= self.slot
        return f - margin > self.contact


def test_a_release_that_cannot_open_rules_out_the_first_holds_that_need_it():
    """The base was let go with the hand at 8 mm and cannot open past 13.9 mm there: every
    first grasp of the next part that wants it wider and holds it wider than 8 mm fails,
    and is taken out with the one that was tried."""
    m = _motions(
        _SlotWorld(slot=0.0139, contact=0.015),
        f_pre=np.array([0.02, 0.02, 0.012, 0.03, 0.02]),  # the opening each grasp wants
        finger=np.array([0.015, 0.015, 0.009, 0.015, 0.006]),  # closed on the part
    )
    init = SimpleNamespace(key="init", valid=dict.fromkeys(range(5)))
    path = [np.zeros(7).tolist(), np.ones(7).tolist()]
    r = SimpleNamespace(
        steps=[
            dict(type="release", part="base", finger=0.008),
            dict(type="move", label="retreat", finger=0.008, path=path),
        ],
        finger=0.008,
    )
    m._first_hold_steps = len(r.steps)
    with pytest.raises(MotionFailed, match="opened to 0.0080") as exc:
        m._approach_opening(r, 0, np.ones(7), init)
    # 2 wants less than the wall allows (it might widen); 4 holds narrower than 8 mm
    assert exc.value.node == ("init", 0) and exc.value.also == (("init", 1), ("init", 3))
    # a later hold follows this part's own releases, which differ between paths
    m._first_hold_steps = 0
    with pytest.raises(MotionFailed) as exc:
        m._approach_opening(r, 0, np.ones(7), init)
    assert exc.value.also == ()


def test_hand_grasps_joint_values_are_kept_per_gripper_and_widths():
    """HandGrasps.of computes a part's joint values once per gripper and widths: the same
    read-only arrays for the same part, fresh ones for another gripper or other widths."""
    from graspdb.grippers.gripper import LinkageGripper, load_gripper

    g = load_gripper("robotiq_2f85")
    w = np.linspace(0.004, 0.06, 9)
    part = SimpleNamespace(
        grasps=SimpleNamespace(
            quality=np.ones(9), hand_in_part=np.zeros((9, 4, 4)), width=w, clearance=0.004
        )
    )
    a, b = HandGrasps.of(part, g), HandGrasps.of(part, g)
    assert a.finger is b.finger and a.f_pre is b.f_pre and not a.finger.flags.writeable
    assert a.finger.tolist() == g.joint_value(w / 2).tolist()
    other = LinkageGripper.from_dict(g.to_dict())  # an equal record, another object
    c = HandGrasps.of(part, other)
    assert c.finger is not a.finger and c.finger.tolist() == a.finger.tolist()
    part.grasps.width = w[::-1].copy()
    assert HandGrasps.of(part, g).finger.tolist() == g.joint_value(w[::-1] / 2).tolist()


class _NearWorld:
    """Holding P: the pairs in collision at a margin are those whose clearance [m],
    given per owner pair, is below it."""

    parts, held, contact_tol = ("P", "A", "C"), "P", 2e-4

    def __init__(self, clearances: dict[tuple[str, str], float]):
        self.clearances, self.margins = clearances, []

    def collisions(self, q, f, margin):
        self.margins.append(margin)
        return [p for p, c in self.clearances.items() if c < margin - self.contact_tol]


@pytest.mark.parametrize(
    ("clearances", "fails"),
    [
        ({("panda_leftfinger", "A"): 0.0003}, "A"),  # a finger flush with the mate
        ({("panda_hand", "C"): 0.0009, ("panda_leftfinger", "A"): 0.004}, "C"),
        ({("P", "A"): 0.0003, ("panda_leftfinger", "table"): 0.0}, None),  # the part's own fit
        ({("panda_rightfinger", "A"): 0.0011}, None),
    ],
)
def test_the_hand_must_clear_the_other_parts_where_a_part_is_assembled(clearances, fails):
    """The held part's clearance to its mate and the hand's to the table are other rules';
    a hand (any of its links) within INSERT_HAND_CLEARANCE of another part is refused,
    naming that part, so the search takes the next grasp."""
    w = _NearWorld(clearances)
    m = _motions(w, np.array([0.04]), np.array([0.02]))
    if fails is None:
        m._hand_clear(np.zeros(7), 0.02, "insert P", ("g", 0))
    else:
        with pytest.raises(MotionFailed, match=f"within 1 mm of part {fails}"):
            m._hand_clear(np.zeros(7), 0.02, "insert P", ("g", 0))
    assert w.margins == [pytest.approx(tol.INSERT_HAND_CLEARANCE + w.contact_tol)]
