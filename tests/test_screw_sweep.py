"""The helix sweep (graspdb/geometry/screw_sweep.py) on generated threads: a bolt turned into its
nut along the helix clears it; pushed straight, turned the other way or into a bore
deeper than its screw depth allows, it does not, and the reason names the thread."""

from __future__ import annotations

import numpy as np
import pytest

from assets.threads import (
    SINK,
    STUD_PITCH,
    Thread,
    bolt,
    bolt_pieces,
    bore_block,
    bore_block_pieces,
    nut,
    nut_pieces,
    stud_plate_pieces,
)
from graspdb.geometry.exact_contact import cached_contact
from graspdb.geometry.screw_sweep import Mate, helix_radius, helix_samples, helix_sweep, start_pose
from graspdb.geometry.sweep import penetration_depth
from graspdb.parts.screw import Hand, Screw
from graspdb.tolerances import SCREW_SWEEP_STEP, SWEEP_CONTACT_TOL

pytestmark = pytest.mark.slow  # helix sweeps of threaded meshes

GAP = 5e-4  # [m] the bolt's head above the nut when seated


def _joint(pitch: float, turns: float, hand: str):
    """A bolt seated in its nut: (thread, screw, bolt pose in the nut's frame, nut height)."""
    th = Thread(pitch=pitch, hand=hand)
    h = pitch * turns
    A = np.eye(4)
    A[2, 3] = GAP
    return th, Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), pitch, turns, Hand(hand), 5e-4), A, h


@pytest.mark.parametrize(
    "pitch, turns, hand", [(0.004, 2.0, "right"), (0.003, 1.5, "left"), (0.0025, 3.0, "left")]
)
def test_bolt_turns_into_its_nut(pitch, turns, hand):
    th, sc, A, h = _joint(pitch, turns, hand)
    bp = bolt_pieces(th, shank=h)
    mate = Mate(nut_pieces(th, height=h, shift=GAP), np.eye(4), 3e-5, name="nut")
    r = helix_sweep(sc, bp, A, [mate], name="bolt")
    assert r.ok, r.reason
    assert r.bound <= sc.depth and r.step <= SCREW_SWEEP_STEP
    assert (
        r.samples
        >= sc.turns * 2 * np.pi * helix_radius(np.vstack([v for v, _ in bp]), sc) / SCREW_SWEEP_STEP
    )
    # the meshes agree: no overlap at the seated pose
    bm, nm = bolt(th, shank=h), nut(th, height=h, shift=GAP)
    assert cached_contact(nm.vertices, nm.faces, bm.vertices, bm.faces, A).depth == 0.0
    # at the thread's start the bolt is clear of the nut: any removal from there
    top = start_pose(sc, A)
    assert penetration_depth(mate.pieces, bp, top) == 0.0

    # pushed straight (no turn) half a pitch out, its crests cut into the nut's: the
    # pieces deeper than even the screw depth, the meshes beyond what is contact
    push = A.copy()
    push[2, 3] += pitch / 2
    assert penetration_depth(mate.pieces, bp, push) > sc.depth
    c = cached_contact(nm.vertices, nm.faces, bm.vertices, bm.faces, push)
    assert c.depth > SWEEP_CONTACT_TOL, c


@pytest.mark.parametrize("hand", ["right", "left"])
def test_the_wrong_hand_is_refused(hand):
    th, sc, A, h = _joint(0.004, 2.0, hand)
    wrong = Screw(
        sc.axis,
        sc.point,
        sc.pitch,
        sc.turns,
        Hand("left" if hand == "right" else "right"),
        sc.depth,
    )
    mate = Mate(nut_pieces(th, height=h, shift=GAP), np.eye(4), 3e-5, name="nut")
    r = helix_sweep(wrong, bolt_pieces(th, shank=h), A, [mate], name="bolt")
    assert not r.ok and r.bound > 1e-3
    assert "the thread of bolt overlaps nut" in r.reason and "screw depth 0.50 mm" in r.reason


def test_depth_smaller_than_the_overlap_is_refused():
    """A bolt cutting its own thread into a plain bore, 1 mm deep: a screw depth of
    1.5 mm covers it, 0.5 mm does not (measured on the meshes: 1 mm)."""
    th = Thread()
    h = 0.008
    A = np.eye(4)
    A[2, 3] = GAP
    bm, blk = bolt(th, shank=h), bore_block(th, overlap=1e-3, height=h)
    bp = bolt_pieces(th, shank=h)
    pieces = bore_block_pieces(th, overlap=1e-3, height=h)
    for depth, ok in ((1.5e-3, True), (5e-4, False)):
        sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), th.pitch, 2.0, Hand.RIGHT, depth)
        r = helix_sweep(
            sc, bp, A, [Mate(pieces, np.eye(4), 0.0, (blk.vertices, blk.faces), "block")],
            mesh=(bm.vertices, bm.faces), name="bolt",
        )  # fmt: skip
        assert r.ok is ok, r
        if not ok:
            assert r.mesh_depth == pytest.approx(1e-3, abs=5e-5)
            assert "thread of bolt overlaps block" in r.reason and "on the meshes 1.0" in r.reason


def test_samples_bound_the_motion():
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.004, 2.5, Hand.RIGHT, 0.0)
    S = helix_samples(sc, 0.02, 5e-4)
    P = sc.at(S)[:, :3, :3] @ np.array([0.02, 0.0, 0.0]) + sc.at(S)[:, :3, 3]
    assert np.linalg.norm(np.diff(P, axis=0), axis=1).max() <= 5e-4
    assert S[0] == 0.0 and S[-1] == 2.5


@pytest.mark.parametrize("n", [2, 4])
def test_nuts_turn_onto_a_plates_studs(n):
    """A plate with n studs, a nut on each (2 turns): each nut's helix clears the plate
    and the other nuts; the other hand, or pushed straight, it does not."""
    th, h, t = Thread(), 0.008, 0.01
    plate = Mate(stud_plate_pieces(n, th, stud=h, thickness=t), np.eye(4), 0.0, name="plate")
    shift = -SINK - GAP  # the stud's thread in the frame of the nut seated GAP above the plate
    nuts = []
    for k in range(n):
        T = np.eye(4)
        T[:3, 3] = [(k - (n - 1) / 2) * STUD_PITCH, 0.0, t + GAP]
        nuts.append(Mate(nut_pieces(th, height=h, shift=shift), T, 3e-5, name=f"nut{k}"))
    right = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), th.pitch, h / th.pitch, Hand.RIGHT, 5e-4)
    left = Screw(right.axis, right.point, right.pitch, right.turns, Hand.LEFT, right.depth)
    for k in (0, n - 1):
        mates = [plate] + [m for j, m in enumerate(nuts) if j != k]
        r = helix_sweep(right, nuts[k].pieces, nuts[k].pose, mates, excess=3e-5, name=f"nut{k}")
        assert r.ok, r.reason
        bad = helix_sweep(left, nuts[k].pieces, nuts[k].pose, mates, excess=3e-5, name=f"nut{k}")
        assert not bad.ok and f"the thread of nut{k} overlaps plate" in bad.reason
    push = nuts[0].pose.copy()
    push[2, 3] += th.pitch / 2
    assert penetration_depth(plate.pieces, nuts[0].pieces, push) > right.depth
