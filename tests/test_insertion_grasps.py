"""Which grasps of the inserted part survive its insertion into a placed base."""

from types import SimpleNamespace

import numpy as np
import trimesh

from graspdb.grippers.gripper import panda_hand
from graspdb.pairs.insertion_grasps import GraspCheck, placed_pieces
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.transforms import translation


def _top_down_grasps(hand, n=3):
    """n grasps of a 20 mm part from straight above (approach -z), rolled about z."""
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # hand z (approach) pointing down
    out = []
    for k in range(n):
        c, s = np.cos(k * np.pi / n), np.sin(k * np.pi / n)
        roll = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
        H = roll @ flip
        H[:3, 3] = H[:3, :3] @ -np.array([0.0, 0.0, hand.pad_center_z])  # pads at the origin
        out.append(H)
    return SimpleNamespace(
        hand_in_part=np.array(out), width=np.full(n, 0.02), clearance=np.full(n, 0.01)
    )


def _box_piece(extents, T):
    m = trimesh.creation.box(extents)
    return placed_pieces([(np.asarray(m.vertices), np.asarray(m.faces))], T)


def test_grasps_from_above_survive_a_vertical_insertion_into_a_low_base():
    hand = panda_hand()
    g = _top_down_grasps(hand)
    check = GraspCheck(g, hand, AssemblyParams())
    assembled = translation(0.0, 0.0, 0.2)  # the part 200 mm up, the base far below it
    base = _box_piece((0.1, 0.1, 0.02), translation(0.0, 0.0, 0.01))
    at = check.at_assembled(assembled, base)
    assert at.ok.all()
    idx = check.along(at, np.array([0.0, 0.0, 1.0]), 0.05)
    assert idx.tolist() == [0, 1, 2]


def test_a_base_in_the_way_of_the_hand_or_of_the_retraction_rejects_the_grasps():
    hand = panda_hand()
    g = _top_down_grasps(hand)
    check = GraspCheck(g, hand, AssemblyParams())
    assembled = translation(0.0, 0.0, 0.2)
    # a slab 40-60 mm above the part: the hand is inside it at the assembled pose
    slab = _box_piece((0.3, 0.3, 0.02), translation(0.0, 0.0, 0.25))
    at = check.at_assembled(assembled, slab)
    assert not at.ok.any() and len(check.along(at, np.array([0.0, 0.0, 1.0]), 0.05)) == 0
    # a slab 150 mm above: clear at the assembled pose, but a 200 mm retraction up
    # drives the hand through it
    high = _box_piece((0.3, 0.3, 0.02), translation(0.0, 0.0, 0.2 + 0.15 + hand.pad_center_z))
    at = check.at_assembled(assembled, high)
    assert at.ok.all()
    assert len(check.along(at, np.array([0.0, 0.0, 1.0]), 0.2)) == 0
    assert len(check.along(at, np.array([0.0, 0.0, 1.0]), 0.01)) == 3
