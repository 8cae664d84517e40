"""graspdb.offers.grasps for the Robotiq 2F-85 (a linkage gripper): every grasp meets the plan
checker's grasp rules at its finger value, and its fingers close freely (python-fcl on
the checker's own kinematics and link hulls)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspdb.grippers.gripper import load_gripper
from graspdb.offers.grasps import plan_grasps
from graspdb.offers.placements import grasps_clearing_table, stable_placements
from graspdb.tolerances import GRASP_CLOSED_EPS
from tests.conftest import PARTS, PIECES
from tests.test_linkage_sweep import FclHand


@pytest.fixture(scope="module")
def g():
    return load_gripper("robotiq_2f85")


@pytest.fixture(scope="module")
def ref():
    return FclHand()


@pytest.fixture(scope="module")
def blocks(g):
    out = {}
    for name in ("block", "l_block"):
        m = trimesh.load(PARTS / f"{name}.stl", force="mesh")
        out[name] = (m, plan_grasps(m, m.center_mass, PIECES[name], g, n_samples=600))
    return out


@pytest.mark.parametrize("name", ["block", "l_block"])
def test_grasps_meet_the_checkers_rules(name, blocks, g, ref):
    """Contacts inside the pads (1 mm), |p1 - p0| the pads' gap at the grasp's finger
    value (2 mm), the segment along the closing axis (3 deg), midway between the pads."""
    _, gs = blocks[name]
    assert len(gs) > 200
    cg = ref.gripper
    q = g.joint_value(gs.width / 2)
    assert (q > 0).all() and (q < 0.8).all()  # the plan's finger value: the knuckle angle
    T = cg.frames(q)
    to_hand = np.linalg.inv(T["end_effector_link"])
    boxes = cg.pad_boxes(T)
    E = np.linalg.inv(gs.hand_in_part)  # the part frame in the hand frame
    c0 = np.einsum("nij,nj->ni", E[:, :3, :3], gs.p0) + E[:, :3, 3]
    c1 = np.einsum("nij,nj->ni", E[:, :3, :3], gs.p1) + E[:, :3, 3]
    worst_in = 0.0
    for k in range(len(gs)):
        out = []
        for _link, W, size, _face, _normal in boxes:
            B = to_hand[k] @ W[k]
            out.append(
                [
                    float(
                        np.linalg.norm(
                            np.maximum(np.abs(B[:3, :3].T @ (c - B[:3, 3])) - size / 2, 0)
                        )
                    )
                    for c in (c0[k], c1[k])
                ]
            )
        worst_in = max(worst_in, min(out[0][0] + out[1][1], out[0][1] + out[1][0]))
        closing = to_hand[k, :3, :3] @ boxes[0][4][k]
        seg = c1[k] - c0[k]
        ang = np.degrees(np.arccos(min(1.0, abs(seg @ closing) / np.linalg.norm(seg))))
        assert ang < 1e-4, k
        faces = [to_hand[k, :3, :3] @ b[3][k] + to_hand[k, :3, 3] for b in boxes]
        gap = (faces[1] - faces[0]) @ closing
        assert abs(np.linalg.norm(seg) - abs(gap)) < 1e-5, k
        mid_off = ((c0[k] + c1[k]) / 2 - (faces[0] + faces[1]) / 2) @ closing
        assert abs(mid_off) < 1e-6, k
    assert worst_in == 0.0  # inside the pads with no tolerance used
    # the closing axis of the 2F-85 is the flange's x
    seg = c1 - c0
    np.testing.assert_allclose(np.abs(seg[:, 0]), gs.width, atol=1e-9)


def test_fingers_close_freely_along_their_arcs(blocks, g, ref):
    """From the pre-grasp opening down to GRASP_CLOSED_EPS short of the contacts the
    finger links (checker's kinematics, fcl) stay off the part; and 1 mm further in
    the pads are in it."""
    _, gs = blocks["block"]
    pieces = PIECES["block"]
    rng = np.random.default_rng(0)
    for k in rng.choice(len(gs), 25, replace=False):
        w = gs.width[k]
        for f in np.linspace(w / 2 + GRASP_CLOSED_EPS, w / 2 + gs.clearance[k], 6):
            d = ref.distance(gs.hand_in_part[k], g.joint_value(f), pieces, fingers_only=True)
            assert d > 0, (k, f, d)
        squeezed = ref.distance(gs.hand_in_part[k], g.joint_value(w / 2 - 0.001), pieces)
        assert squeezed < 0, k


def test_grasps_on_the_table_clear_it_open_and_closed(blocks, g):
    m, gs = blocks["l_block"]
    pl = stable_placements(m, m.center_mass)
    on = grasps_clearing_table(pl, gs, g)
    assert len(on) == len(pl) and sum(len(x) for x in on) > 0
    for T, idx in zip(pl.part_in_table, on, strict=True):
        H = T @ gs.hand_in_part[idx]
        for f in (
            gs.width[idx] / 2,
            np.minimum(gs.width[idx] / 2 + gs.clearance[idx], g.max_finger),
        ):
            for k in range(0, len(idx), max(1, len(idx) // 20)):
                V = np.vstack(g.pieces(f[k]))
                assert (V @ H[k, :3, :3].T + H[k, :3, 3])[:, 2].min() >= 0.002 - 1e-12


def test_same_inputs_same_grasps(g):
    m = trimesh.load(PARTS / "block.stl", force="mesh")
    a = plan_grasps(m, m.center_mass, PIECES["block"], g, n_samples=300, seed=3)
    b = plan_grasps(m, m.center_mass, PIECES["block"], g, n_samples=300, seed=3)
    np.testing.assert_array_equal(a.hand_in_part, b.hand_in_part)
    assert a.gripper_digest == g.digest()
