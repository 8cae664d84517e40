"""The 2F-85's hand collision (graspdb.grippers.linkage_sweep through
graspdb.grippers.hand.HandCollision),
cross-checked with python-fcl on the checker's own kinematics and link hulls."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from graspdb.grippers.gripper import load_gripper
from graspdb.grippers.hand import HandCollision, hand_min_z
from graspdb.grippers.linkage_sweep import LinkageCollision
from graspdb.tolerances import FINGER_SWEEP_TOL
from tests.conftest import PIECES, box_piece
from tests.test_robot import _load_check_plan


@pytest.fixture(scope="module")
def g():
    return load_gripper("robotiq_2f85")


class FclHand:
    """The 2F-85 for python-fcl: the checker's URDF parse, forward kinematics and link
    hulls (trimesh), nothing of graspdb's record."""

    def __init__(self):
        cp = _load_check_plan()
        self.cp = cp
        self.gripper = cp.load_gripper("gen3_robotiq_2f85")
        robot = self.gripper.robot
        self.links = [n for n in robot.links if n.startswith("robotiq_85_") and robot.collisions[n]]
        self.geoms = {}
        for link in self.links:
            ((origin, _, data),) = robot.collisions[link]
            v, f = cp.mesh_hull(*data)
            v = v @ origin[:3, :3].T + origin[:3, 3]
            flat = np.hstack([np.full((len(f), 1), 3), f]).astype(np.int64).ravel()
            self.geoms[link] = fcl.Convex(v, len(f), flat)

    def distance(self, T: np.ndarray, q: float, pieces, fingers_only: bool = False) -> float:
        """Least distance [m] (negative: penetration) between the hand at frame T (in the
        pieces' frame) with the knuckle at q and the convex pieces (only the links the
        knuckle moves with fingers_only)."""
        frames = self.gripper.frames(np.array([q]))
        ee_inv = np.linalg.inv(frames["end_effector_link"][0])
        best = np.inf
        for link in self.links:
            if fingers_only and link not in self.gripper.links:
                continue
            L = T @ ee_inv @ frames[link][0]
            a = fcl.CollisionObject(self.geoms[link], fcl.Transform(L[:3, :3], L[:3, 3]))
            for v, f in pieces:
                flat = np.hstack([np.full((len(f), 1), 3), f]).astype(np.int64).ravel()
                b = fcl.CollisionObject(fcl.Convex(np.asarray(v, float), len(f), flat))
                req = fcl.DistanceRequest(enable_signed_distance=True)
                best = min(best, fcl.distance(a, b, req, fcl.DistanceResult()))
        return best


@pytest.fixture(scope="module")
def ref():
    return FclHand()


def _poses(g, n: int, seed: int, spread: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Hand frames around the block, the pads' centre near it, and finger values."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    f = rng.uniform(0.005, 0.04, size=n)
    lo, hi = [-spread, -spread, 0.02 - spread], [spread, spread, 0.02 + spread]
    centre = rng.uniform(lo, hi, size=(n, 3))
    T[:, :3, 3] = centre - np.einsum("nij,nj->ni", T[:, :3, :3], g.pad_center(f))
    return T, f


def test_hand_collision_hands_a_linkage_to_its_own_checker(g):
    hc = HandCollision(g, PIECES["block"], sweep=0.003)
    assert isinstance(hc, LinkageCollision) and hc.sweep == 0.003


def test_at_one_opening_agrees_with_fcl(g, ref):
    pieces = PIECES["block"]
    T, f = _poses(g, 120, seed=1)
    ours = HandCollision(g, pieces).collides(T, f)
    d = np.array([ref.distance(T[k], g.joint_value(f[k]), pieces) for k in range(len(T))])
    clear = np.abs(d) > 1e-5  # away from grazing contact, the two must agree
    assert 0.2 * len(T) < (d < 0).sum() < 0.8 * len(T)
    np.testing.assert_array_equal(ours[clear], (d < 0)[clear])
    # the palm alone and the fingers alone split the same answer
    palm = HandCollision(g, pieces).collides(T, f, fingers=False)
    fingers = HandCollision(g, pieces).collides(T, f, palm=False)
    np.testing.assert_array_equal(palm | fingers, ours)


def test_a_stroke_is_swept_conservatively_and_tightly(g, ref):
    """Colliding somewhere along the stroke (dense samples) is reported; a reported
    collision is within the sweep's tolerance of a real one."""
    pieces = PIECES["block"]
    T, f = _poses(g, 60, seed=2, spread=0.09)
    sweep = 0.008
    hc = HandCollision(g, pieces, sweep=sweep)
    swept = hc.collides(T, f, palm=False)
    step = FINGER_SWEEP_TOL / g.point_speed
    for k in range(len(T)):
        q_c = g.joint_value(f[k])
        q_o = g.joint_value(min(f[k] + sweep, g.max_finger))
        qs = np.linspace(q_o, q_c, 25)
        d = min(ref.distance(T[k], q, pieces, fingers_only=True) for q in qs)
        if d < 0:
            assert swept[k], k  # sound: no collision along the stroke is missed
        if swept[k]:  # tight: within the grid's rounding and the chords' growth
            wide = np.linspace(max(g.lower, q_o - step), min(g.upper, q_c + step), 41)
            d_wide = min(ref.distance(T[k], q, pieces, fingers_only=True) for q in wide)
            assert d_wide < 2 * FINGER_SWEEP_TOL + 1e-6, (k, d_wide)
    static = HandCollision(g, pieces).collides(T, f, palm=False)
    assert not (static & ~swept).any()
    # a wall beside a fingertip, 2 mm from the hand (by fcl): clear where the hand is, hit
    # when it opens, and not hit by a stroke that stops 0.3 mm short of reaching it
    f0 = 0.015
    tip = g.pieces(f0)[g.palm_count() + 6]  # the left fingertip, on the +closing side
    lo, hi = tip.min(axis=0), tip.max(axis=0)
    H = np.eye(4)[None]

    def wall_at(x):
        return box_piece([x, lo[1], hi[2] - 0.02], [x + 0.01, hi[1], hi[2]])

    a, b = float(hi[0]) - 0.05, float(hi[0]) + 0.02
    for _ in range(40):  # slide it along x to 2 mm from the hand (bisection)
        x = (a + b) / 2
        a, b = (x, b) if ref.distance(H[0], g.joint_value(f0), [wall_at(x)]) < 0.002 else (a, x)
    wall = wall_at(b)
    assert ref.distance(H[0], g.joint_value(f0), [wall]) == pytest.approx(0.002, abs=1e-6)
    assert not HandCollision(g, [wall]).collides(H, f0)[0]
    assert HandCollision(g, [wall], sweep=0.004).collides(H, f0)[0]
    fs = f0 + np.linspace(0.0, 0.004, 81)
    d = np.array([ref.distance(H[0], g.joint_value(v), [wall], fingers_only=True) for v in fs])
    short = float(fs[np.argmax(d < 3e-4)] - f0)  # the stroke's last clear 0.3 mm
    assert 0.0 < short < 0.004
    assert not HandCollision(g, [wall], sweep=short - 1e-4).collides(H, f0)[0]


def test_margin_and_empty_inputs(g):
    pieces = PIECES["block"]
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down onto the top face
    top = float(np.vstack([v for v, _ in pieces])[:, 2].max())
    f = 0.015  # the fingertips over the block
    low = -float(np.vstack(g.pieces(f))[:, 2].max())  # the hand's lowest point, flipped
    T[2, 3] = top - low + 0.004  # 4 mm above the block
    assert not HandCollision(g, pieces).collides(T[None], f)[0]
    assert HandCollision(g, pieces, margin=0.005).collides(T[None], f)[0]
    assert not HandCollision(g, pieces, margin=0.003).collides(T[None], f)[0]
    assert HandCollision(g, pieces).collides(np.zeros((0, 4, 4)), 0.02).shape == (0,)
    assert not HandCollision(g, []).collides(T[None], 0.02).any()


def test_hand_min_z_goes_through_the_record(g):
    T, f = _poses(g, 30, seed=4)
    z = hand_min_z(g, T, f)
    for k in range(len(T)):
        V = np.vstack(g.pieces(f[k]))
        assert z[k] == pytest.approx((V @ T[k, :3, :3].T + T[k, :3, 3])[:, 2].min(), abs=1e-12)


@pytest.mark.parametrize("name", ["robotiq_2f85", "panda_hand"])
@pytest.mark.parametrize("sweep", [0.0, 0.0095])
def test_hints_change_the_order_not_the_answer_and_witnesses_collide(name, sweep):
    """``first`` only reorders a pose's pairs: the answers are those without it, whatever
    the hint (the witnesses of another stroke, random pairs); each ``witness`` is a pair
    that collides (its obstacle alone, its palm or finger part alone, hits the hand)."""
    g = load_gripper(name)
    pieces = PIECES["l_block"]
    T, f = _poses(g, 240, seed=7, spread=0.06)
    f = np.array([0.008, 0.015, 0.022, 0.03])[np.arange(len(f)) % 4]  # few strokes to sweep
    plain = HandCollision(g, pieces, sweep=sweep).collides(T, f)
    assert 0.1 * len(T) < plain.sum() < 0.9 * len(T)
    longer = HandCollision(g, pieces, sweep=sweep + 0.005)
    longer.collides(T, f)
    n_pairs = (len(g.pieces(0.02))) * len(pieces)
    rng = np.random.default_rng(0)
    for hint in (longer.witness, rng.integers(-1, n_pairs, len(T))):
        hc = HandCollision(g, pieces, sweep=sweep)
        np.testing.assert_array_equal(hc.collides(T, f, first=hint), plain)
        w = hc.witness
        assert np.array_equal(w >= 0, plain) and w.max() < n_pairs
    for k in np.flatnonzero(plain)[:40]:
        piece, j = divmod(int(w[k]), len(pieces))
        palm = piece < g.palm_count()
        alone = HandCollision(g, [pieces[j]], sweep=sweep)
        assert alone.collides(T[k][None], f[k], palm=palm, fingers=not palm)[0]
