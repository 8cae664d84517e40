"""Stable placements and grasps usable on the table (graspdb.offers.placements).

The resting rule mirrors the plan checker's ``resting`` (../shared/tools/check_plan.py):
lowest vertex on the table, centre of mass inside the support polygon of the vertices
touching the table.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspdb.grippers.gripper import Gripper, panda_hand, robot_share_dir, rpy_matrix
from graspdb.offers.grasps import GraspSet, plan_grasps
from graspdb.offers.placements import PlacementSet, grasps_clearing_table, stable_placements
from graspdb.tolerances import PLACEMENT_MIN_MARGIN, TABLE_CLEARANCE
from tests.conftest import PIECES
from tests.conftest import box_piece as _box

PARTS_DIR = Path(__file__).resolve().parents[1] / "assets" / "parts"
PANDA = "example-robot-data/robots/panda_description"
NAMES = ("l_block", "block", "peg", "socket")
EXPECTED = {"block": 6, "peg": 6, "l_block": 5, "socket": 6}


@pytest.fixture(scope="module")
def hand() -> Gripper:
    return panda_hand()


@pytest.fixture(scope="module")
def meshes() -> dict[str, trimesh.Trimesh]:
    return {n: trimesh.load(PARTS_DIR / f"{n}.stl", force="mesh") for n in NAMES}


@pytest.fixture(scope="module")
def placements(meshes) -> dict[str, PlacementSet]:
    return {n: stable_placements(m, m.center_mass) for n, m in meshes.items()}


@pytest.fixture(scope="module")
def grasps(hand, meshes) -> dict[str, GraspSet]:
    return {
        n: plan_grasps(m, m.center_mass, PIECES[n], hand, n_samples=600) for n, m in meshes.items()
    }


def _checker_margin(vertices: np.ndarray, com: np.ndarray, tol: float = 1e-3) -> float:
    """The checker's rule, independently: support polygon of the vertices within tol of
    the table (z = 0), signed distance of the COM's xy inside it."""
    pts = vertices[vertices[:, 2] <= tol, :2]
    h = ConvexHull(pts)
    poly = pts[h.vertices]  # scipy: counter-clockwise in 2-d
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * (com[1] - poly[:, 1]) - e[:, 1] * (com[0] - poly[:, 0])
    return float((cross / np.linalg.norm(e, axis=1)).min())


@pytest.mark.parametrize("name", NAMES)
def test_counts_and_resting(name, placements, meshes):
    ps, mesh = placements[name], meshes[name]
    assert len(ps) == EXPECTED[name]
    com = mesh.center_mass
    seen = set()
    for k, T in enumerate(ps.part_in_table):
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        assert T[0, 3] == 0.0 and T[1, 3] == 0.0  # translation (0, 0, tz)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
        v = mesh.vertices @ R.T + T[:3, 3]
        assert abs(v[:, 2].min()) <= 1e-9  # rests exactly on z = 0
        c = R @ com + T[:3, 3]
        m = _checker_margin(v, c)
        assert m >= PLACEMENT_MIN_MARGIN - 1e-9
        assert ps.margin[k] == pytest.approx(m, abs=1e-9)
        np.testing.assert_allclose(R @ ps.normal[k], [0, 0, -1], atol=1e-12)
        seen.add(tuple(np.round(ps.normal[k], 6)))
    assert len(seen) == len(ps)  # distinct facets
    assert np.all(np.diff(ps.probability) <= 1e-15)
    assert 0.9 < ps.probability.sum() <= 1.0 + 1e-9 and np.all(ps.area > 0)


def test_l_block_unstable_facets_refused(placements, meshes):
    """The L-block's hull has 7 facets: the short end face (x = +40 mm, 20 mm tall, COM at
    27 mm height) and the top of the vertical leg tip the part over; the paper's 5 stay."""
    m = meshes["l_block"]
    hull = m.convex_hull
    assert len(hull.facets) + len(set(range(len(hull.faces))) - set(np.hstack(hull.facets))) == 7
    normals = {tuple(np.round(n, 6)) for n in placements["l_block"].normal}
    assert (1.0, 0.0, 0.0) not in normals and (0.0, 0.0, 1.0) not in normals
    assert (0.0, 0.0, -1.0) in normals and (-1.0, 0.0, 0.0) in normals
    diag = tuple(np.round([np.sqrt(0.5), 0.0, np.sqrt(0.5)], 6))
    assert diag in normals
    # a stricter margin refuses more: only the two 27.1 mm cap placements remain at 25 mm
    strict = stable_placements(m, m.center_mass, min_margin=0.025)
    assert len(strict) == 2 and np.all(strict.margin >= 0.025)


def test_deterministic(meshes, placements):
    m = meshes["l_block"]
    a, b = placements["l_block"], stable_placements(m, m.center_mass)
    for k in ("part_in_table", "margin", "normal", "probability", "area"):
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes()


def test_tilted_mesh_rests_exactly(meshes):
    """A part whose file frame is rotated: the resting height is still exact."""
    m = meshes["block"].copy()
    rot = trimesh.transformations.rotation_matrix(0.7, [1, 2, 3])
    m.apply_transform(rot)
    ps = stable_placements(m, m.center_mass)
    assert len(ps) == 6
    for T in ps.part_in_table:
        assert abs((m.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()) <= 1e-9


@pytest.fixture(scope="module")
def hand_vertices():
    """Hand geometry vertices rebuilt from the URDF (hand.stl + both fingers' boxes),
    independently of graspdb.grippers.gripper: a function finger -> (k, 3) in the hand frame."""
    share = robot_share_dir()
    root = ET.parse(share / PANDA / "urdf" / "panda.urdf").getroot()
    V = [np.asarray(trimesh.load(share / PANDA / "meshes" / "collision" / "hand.stl").vertices)]
    A = [np.zeros_like(V[0])]
    for jname in ("panda_finger_joint1", "panda_finger_joint2"):
        j = root.find(f"joint[@name='{jname}']")
        jz = np.array([float(v) for v in j.find("origin").get("xyz").split()])
        axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
        for c in root.find(f"link[@name='{j.find('child').get('link')}']").findall("collision"):
            o = c.find("origin")
            R = rpy_matrix([float(v) for v in o.get("rpy").split()])
            size = np.array([float(v) for v in c.find("geometry/box").get("size").split()])
            s = np.array([[a, b, d] for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)])
            xyz = np.array([float(v) for v in o.get("xyz").split()])
            V.append((s * size / 2) @ R.T + xyz + jz)
            A.append(np.tile(axis, (8, 1)))
    V, A = np.vstack(V), np.vstack(A)
    return lambda finger: V + A * finger


@pytest.mark.parametrize("name", ["l_block", "peg"])
def test_grasps_clearing_table(name, placements, grasps, hand, hand_vertices):
    ps, gs = placements[name], grasps[name]
    keep = grasps_clearing_table(ps, gs, hand)
    assert len(keep) == len(ps)
    for T, idx in zip(ps.part_in_table, keep, strict=True):
        assert idx.dtype == np.int64 and np.all(np.diff(idx) > 0)
        assert 0 < len(idx) < len(gs)  # the table removes some, leaves some
        ok = np.zeros(len(gs), dtype=bool)
        ok[idx] = True
        for k in range(len(gs)):
            H = T @ gs.hand_in_part[k]
            zs = [
                (hand_vertices(f) @ H[:3, :3].T + H[:3, 3])[:, 2].min()
                for f in (gs.width[k] / 2 + gs.clearance[k], gs.width[k] / 2)
            ]
            assert (min(zs) >= TABLE_CLEARANCE) == ok[k], (k, zs)


def test_grasps_clearing_table_empty(placements, hand):
    ps = placements["block"]
    empty = plan_grasps(
        trimesh.creation.box([0.2, 0.2, 0.2]),
        np.zeros(3),
        [_box([-0.1] * 3, [0.1] * 3)],
        hand,
        n_samples=50,
    )
    assert len(empty) == 0
    out = grasps_clearing_table(ps, empty, hand)
    assert len(out) == len(ps) and all(len(o) == 0 for o in out)
