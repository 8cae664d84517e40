"""Grasps at depths along the pads (graspdb.offers.grasps, step 4b): fingertip pinches of parts
lying low on the table, for both grippers, inside the pads with a margin, and a plan
that picks a pin lying on the table, valid by check-plan."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from graspdb.geometry.decompose import decompose
from graspdb.grippers.gripper import ParallelGripper, load_gripper
from graspdb.grippers.hand import hand_min_z
from graspdb.offers.grasps import depth_fractions, plan_grasps
from graspdb.offers.placements import grasps_clearing_table, stable_placements
from graspdb.tolerances import (
    GRASP_DEPTH_LEVELS,
    GRASP_DEPTH_WEIGHT,
    PAD_EDGE_MARGIN,
    TABLE_CLEARANCE,
)
from graspdb.transforms import rpy_matrix

pytestmark = pytest.mark.slow  # grasp builds of both grippers

GRIPPERS = ("panda_hand", "robotiq_2f85")
SHAPES = {
    "pin5": lambda: trimesh.creation.cylinder(radius=0.0025, height=0.04, sections=48),
    "plate6": lambda: trimesh.creation.box((0.05, 0.04, 0.006)),
    "peg17": lambda: trimesh.creation.cylinder(radius=0.0085, height=0.06, sections=48),
}


def _lying(mesh: trimesh.Trimesh, roll: float) -> np.ndarray:
    """(4, 4) a cylinder along its z lying on the table, turned ``roll`` about its axis."""
    T = np.eye(4)
    T[:3, :3] = rpy_matrix([0.0, math.pi / 2, 0.0]) @ rpy_matrix([0.0, 0.0, roll])
    T[2, 3] = -float((mesh.vertices @ T[:3, :3].T)[:, 2].min())
    return T


def _clear(gripper, gs, pose: np.ndarray) -> np.ndarray:
    """Grasps whose hand, open and closed, stays TABLE_CLEARANCE above the table with the
    part at ``pose`` (the planner's and the placements' rule)."""
    H = pose @ gs.hand_in_part
    z = np.minimum(
        hand_min_z(gripper, H, gs.open_finger(gripper)), hand_min_z(gripper, H, gs.width / 2)
    )
    return np.flatnonzero(z >= TABLE_CLEARANCE)


@pytest.fixture(scope="module")
def built():
    """(gripper, shape) -> (mesh, placements, grasps with depths, grasps at the centres)."""
    out = {}
    for gname, shapes in (("panda_hand", SHAPES), ("robotiq_2f85", ("peg17",))):
        g = load_gripper(gname)
        for name in shapes:
            m = SHAPES[name]()
            pieces = decompose(m).pieces
            pl = stable_placements(m, m.center_mass)
            deep = plan_grasps(m, m.center_mass, pieces, g, placements=pl.part_in_table)
            centre = plan_grasps(m, m.center_mass, pieces, g)
            out[gname, name] = (m, pl, deep, centre)
    return out


def _pad_coords(g, h: np.ndarray, finger: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per pad: (contacts h (n, 3) hand frame in the pad face's in-plane coordinates about
    its centre (n, 2) [m], along the hand's approach first; the face's half extents (2,))."""
    if isinstance(g, ParallelGripper):
        c = np.array([0.0, 0.0, g.pad_center_z])
        return [(np.stack([h[:, 2] - c[2], h[:, 0]], axis=1), g.pad_half_extents[::-1])]
    q = np.atleast_1d(g.joint_value(finger))
    out = []
    for p in g.pads:
        T = g.links[p.link].poses(q)  # (n, 4, 4) the pad's link in the hand frame
        loc = np.einsum("nji,nj->ni", T[:, :3, :3], h - T[:, :3, 3]) - p.center
        u, w = (a for a in range(3) if a != p.axis)
        along_z = np.abs(T[0, 2, w]) > np.abs(T[0, 2, u])  # the face axis along hand z
        first, second = (w, u) if along_z else (u, w)
        half = p.half[[1, 0]] if along_z else p.half
        out.append((np.stack([loc[:, first], loc[:, second]], axis=1), half))
    return out


@pytest.mark.parametrize("gname", GRIPPERS)
def test_contacts_at_sampled_depths_inside_the_pads_with_margin(built, gname):
    g = load_gripper(gname)
    _, _, gs, _ = built[gname, "peg17"]
    T = gs.hand_in_part
    R, t = T[:, :3, :3], T[:, :3, 3]
    h0 = np.einsum("nji,nj->ni", R, gs.p0 - t)
    h1 = np.einsum("nji,nj->ni", R, gs.p1 - t)
    f = gs.width / 2
    # the contact midpoint: the pads' centre moved `depth` towards the fingertips
    want = g.pad_center(f)
    want[:, 2] += gs.depth
    np.testing.assert_allclose((h0 + h1) / 2, want, atol=1e-9)
    reach = g.pad_reach(f) - PAD_EDGE_MARGIN
    frac = gs.depth / reach
    levels = depth_fractions(GRASP_DEPTH_LEVELS)
    assert np.all(np.min(np.abs(frac[:, None] - levels[None, :]), axis=1) < 1e-9)
    assert len(np.unique(np.round(frac, 6))) == GRASP_DEPTH_LEVELS  # every level is used
    # both contacts on a pad face, PAD_EDGE_MARGIN inside its ends along the approach
    for h in (h0, h1):
        best = np.full(len(h), np.inf)
        for loc, half in _pad_coords(g, h, f):
            out = np.maximum(np.abs(loc) - (half - [PAD_EDGE_MARGIN, 0.0]), 0.0).max(axis=1)
            best = np.minimum(best, out)
        assert best.max() <= 1e-9
    # the tip of the pads reached: the shallowest contacts are PAD_EDGE_MARGIN from the end
    tip = gs.depth == gs.depth.max()
    np.testing.assert_allclose(gs.depth[tip], reach[tip], atol=1e-12)
    # quality: a fingertip grasp keeps (1 - GRASP_DEPTH_WEIGHT) of it, best first
    assert np.all(gs.quality <= 1.0 - GRASP_DEPTH_WEIGHT * frac + 1e-12)
    assert np.all(np.diff(gs.quality) <= 0)


def test_a_5_mm_pin_lying_on_the_table_is_pinched_by_the_fingertips(built):
    g = load_gripper("panda_hand")
    m, _, gs, centre = built["panda_hand", "pin5"]
    pose = _lying(m, 0.0)  # rpy (0, pi/2, 0): how a pin along z is put down
    ok = _clear(g, gs, pose)
    assert len(ok) >= 1 and np.all(gs.depth[ok] > 0)
    assert len(_clear(g, centre, pose)) == 0  # at the pads' centres: the hand in the table


@pytest.mark.parametrize("gname", GRIPPERS)
def test_a_17_mm_peg_on_its_side_has_grasps_at_any_roll(built, gname):
    g = load_gripper(gname)
    m, _, gs, centre = built[gname, "peg17"]
    rolls = np.random.default_rng(7).uniform(0, 2 * math.pi, 6)
    for roll in rolls:
        ok = _clear(g, gs, _lying(m, roll))
        assert len(ok) >= 3, (gname, roll)
        assert np.any(gs.depth[ok] > 0)
    if gname == "robotiq_2f85":  # its pads' centres are 16 mm from the tip's end
        assert all(len(_clear(g, centre, _lying(m, r))) == 0 for r in rolls)


def test_a_6_mm_plate_lying_flat_is_grasped_by_its_edge(built):
    g = load_gripper("panda_hand")
    m, pl, gs, centre = built["panda_hand", "plate6"]
    flat = np.flatnonzero(np.abs(pl.normal[:, 2]) > 0.999)
    assert len(flat) == 2
    lists = grasps_clearing_table(pl, gs, g)
    for k in flat:
        assert len(lists[k]) >= 5
        assert np.all(gs.depth[lists[k]] > 0)
        # the contacts on the plate's side faces (its edge), the hand from above
        H = pl.part_in_table[k] @ gs.hand_in_part[lists[k]]
        assert np.all(H[:, 2, 2] < -0.99)
    before = grasps_clearing_table(pl, centre, g)
    assert all(len(before[k]) == 0 for k in flat)


def test_depth_levels_are_tried_only_where_a_table_asks(built):
    """The centre level is tried everywhere, the shallower ones only for tables (the
    placements, the plane under the approach) the deeper ones miss: the grasps at the
    pads' centres are those of a centre-only build, and the pinches fewer than them."""
    for (gname, name), (_, _, gs, centre) in built.items():
        at_centre = np.flatnonzero(gs.depth == 0)
        key = {np.round(T, 9).tobytes() for T in centre.hand_in_part}
        assert all(np.round(gs.hand_in_part[k], 9).tobytes() in key for k in at_centre)
        assert len(at_centre) >= 0.9 * len(centre), (gname, name)
        assert len(gs) - len(at_centre) < len(centre), (gname, name)


PIN_TASK = """format = "graspdb-task/1"
[robot]
model = "panda"
[table]
height = 0.0
center = [0.5, 0.0]
size = [1.0, 1.2]
[parts.A]
mesh = "base.stl"
initial = { xyz = [0.45, -0.2, 0.02], rpy = [0.0, 0.0, 0.0] }
[parts.B]
mesh = "pin.stl"
initial = { xyz = [0.45, 0.2, 0.003], rpy = [0.0, 1.5707963267948966, 0.4] }
[assembly]
relative = { xyz = [0.0, 0.0, 0.0235], rpy = [0.0, 1.5707963267948966, 0.0] }
at = [0.5, 0.0]
"""


def test_a_pin_lying_on_the_table_is_picked_and_the_plan_is_valid(tmp_db, tmp_path, check_plan):
    """A 6 mm pin lying on the table, put down lying on a block: its only grasps are
    fingertip pinches (the pads' centres put the hand in the table); found, and valid."""
    import planner
    from graspdb.parts.task import load_task
    from planner import Options
    from planner.robot.build import build_for_task

    trimesh.creation.cylinder(radius=0.003, height=0.04, sections=48).export(tmp_path / "pin.stl")
    trimesh.creation.box((0.06, 0.05, 0.04)).export(tmp_path / "base.stl")
    (tmp_path / "pin.toml").write_text(PIN_TASK)
    build_for_task(tmp_db, load_task(tmp_path / "pin.toml"))
    plan = planner.plan(tmp_db, load_task(tmp_path / "pin.toml"), Options(seed=1)).document
    assert plan["status"] == "found", plan["search"]
    rep = check_plan(plan)
    assert rep["exit"] == 0 and rep["valid"], rep.get("violations")
    g = load_gripper("panda_hand")
    grasps = [s for s in plan["steps"] if s["type"] == "grasp" and s["part"] == "B"]
    assert grasps
    for s in grasps:  # the contacts towards the fingertips: above the pads' centres
        E = np.asarray(s["ee_in_part"])
        h = [E[:3, :3].T @ (np.asarray(p) - E[:3, 3]) for p in s["contacts"]]
        assert (h[0][2] + h[1][2]) / 2 > g.pad_center_z + 1e-3
