"""Gripper parsing and geometry (graspdb.grippers.gripper)."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from graspdb.errors import BuildError
from graspdb.grippers.gripper import (
    LEFT,
    PALM,
    RIGHT,
    Gripper,
    box_corners,
    load_gripper,
    panda_hand,
    robot_share_dir,
    rpy_matrix,
)

URDF = "example-robot-data/robots/panda_description/urdf/panda.urdf"


@pytest.fixture(scope="module")
def hand() -> Gripper:
    return panda_hand()


def _urdf_boxes(link: str) -> list[np.ndarray]:
    """Corners (8, 3) of each collision box of a finger link, in that link's frame."""
    root = ET.parse(robot_share_dir() / URDF).getroot()
    out = []
    for c in root.find(f"link[@name='{link}']").findall("collision"):
        o = c.find("origin")
        xyz = np.array([float(v) for v in o.get("xyz").split()])
        R = rpy_matrix([float(v) for v in o.get("rpy").split()])
        size = [float(v) for v in c.find("geometry/box").get("size").split()]
        out.append(box_corners(size) @ R.T + xyz)
    return out


def test_panda_jaw_and_pads(hand):
    assert hand.name == "panda_hand"
    assert hand.jaw_min == 0.0
    assert hand.jaw_max == pytest.approx(0.08, abs=1e-12)
    assert hand.pad_center_z == pytest.approx(0.10365, abs=1e-9)
    assert hand.finger_origin_z == pytest.approx(0.0584, abs=1e-12)
    np.testing.assert_allclose(hand.pad_size, [0.0175, 0.0152, 0.0185], atol=1e-12)
    np.testing.assert_allclose(hand.pad_half_extents, [0.00875, 0.00925], atol=1e-12)
    np.testing.assert_allclose(hand.finger_axis, [0, 1, 0])
    assert hand.max_finger == pytest.approx(0.04)


def test_palm_is_hand_stl_hull(hand):
    import trimesh

    m = trimesh.load(
        robot_share_dir() / "example-robot-data/robots/panda_description/meshes/collision/hand.stl"
    )
    hull = m.convex_hull
    assert len(hand.palm_vertices) == len(hull.vertices)
    np.testing.assert_allclose(hand.palm_vertices.min(0), m.bounds[0], atol=1e-9)
    np.testing.assert_allclose(hand.palm_vertices.max(0), m.bounds[1], atol=1e-9)


def test_pieces_match_both_urdf_fingers(hand):
    """The left boxes come from the URDF; the right ones, mirrored by us, must equal the
    URDF's own right finger boxes (an independent check of the mirroring)."""
    f = 0.013
    pcs = hand.pieces(f)
    sides = hand.piece_sides()
    assert len(pcs) == len(sides) == 9 and sides[0] == PALM
    base = np.array([0.0, 0.0, 0.0584])
    for side, link in ((LEFT, "panda_leftfinger"), (RIGHT, "panda_rightfinger")):
        ours = [p for p, s in zip(pcs, sides, strict=True) if s == side]
        ref = [v + base + [0.0, side * f, 0.0] for v in _urdf_boxes(link)]
        assert len(ours) == len(ref) == 4
        for a, b in zip(ours, ref, strict=True):
            # same corner set (order may differ after mirroring)
            d = np.linalg.norm(a[:, None] - b[None], axis=2)
            assert d.min(axis=1).max() < 1e-12 and d.min(axis=0).max() < 1e-12


def test_pad_inner_faces_at_finger(hand):
    for f in (0.0, 0.01, 0.03):
        pcs = hand.pieces(f)
        pad_l, pad_r = pcs[4], pcs[8]  # the fingertip box is the last of each finger
        assert pad_l[:, 1].min() == pytest.approx(f, abs=1e-4)
        assert pad_r[:, 1].max() == pytest.approx(-f, abs=1e-4)
        # the pad face spans the pad centre height
        assert pad_l[:, 2].min() < hand.pad_center_z < pad_l[:, 2].max()


def test_dict_roundtrip_and_digest(hand):
    d = json.loads(json.dumps(hand.to_dict()))
    g2 = Gripper.from_dict(d)
    assert g2 == hand and g2.digest() == hand.digest()
    assert len(hand.digest()) == 64
    d["jaw_max"] = 0.07
    g3 = Gripper.from_dict(d)
    assert g3.digest() != hand.digest() and g3 != hand
    # arrays are read-only: a gripper is a value
    with pytest.raises(ValueError):
        hand.palm_vertices[0, 0] = 1.0


@pytest.mark.parametrize("name", ["panda_hand", "robotiq_2f85"])
def test_an_equal_record_gives_the_same_gripper(name):
    """Build tasks and queries read their gripper from a record: an equal record (a
    copy, as Dask or the database hands it over) gets the gripper already built, with
    its caches; a changed record, even the same dict object changed, a new one."""
    d = json.loads(json.dumps(load_gripper(name).to_dict()))
    g1 = Gripper.from_dict(d)
    g2 = Gripper.from_dict(json.loads(json.dumps(d)))
    assert g2 is g1
    g1.min_z(np.tile(np.eye(4), (80, 1, 1)), g1.max_finger / 2)  # fills a cache
    assert g2._cache is g1._cache
    d["jaw_max" if name == "panda_hand" else "upper"] = 0.7  # the same dict, changed
    g3 = Gripper.from_dict(d)
    assert g3 is not g1 and g3.digest() != g1.digest()
    assert Gripper.from_dict(json.loads(json.dumps(g1.to_dict()))).digest() == g1.digest()


def test_bad_records_raise(hand):
    d = hand.to_dict()
    del d["box_sizes"]
    with pytest.raises(BuildError):
        Gripper.from_dict(d)
    d = hand.to_dict()
    d["jaw_min"], d["jaw_max"] = 0.05, 0.01
    with pytest.raises(BuildError):
        Gripper.from_dict(d)


@pytest.mark.parametrize("name", ["panda_hand", "robotiq_2f85"])
def test_contact_reach_bounds_every_hand_point_from_the_contact_midpoint(name):
    """What the disassembly builder's prefilter relies on: at any opening, no point of
    the hand is farther than contact_reach from the pads' midpoint."""
    g = load_gripper(name)
    for f in np.linspace(g.jaw_min / 2, g.max_finger, 25):
        c = g.pad_center(f)
        far = max(float(np.linalg.norm(v - c, axis=1).max()) for v in g.pieces(f))
        assert far <= g.contact_reach
    assert far > 0.25 * g.contact_reach  # a bound, not a blanket
