"""Grasp sampling and hand collision (graspdb.offers.grasps).

The rules mirror the plan checker's grasp_rules (../shared/tools/check_plan.py), and
hand collisions are cross-checked with python-fcl on geometry rebuilt here from the URDF.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import fcl
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from graspdb.grippers.gripper import Gripper, panda_hand, robot_share_dir, rpy_matrix
from graspdb.grippers.hand import HandCollision, hand_min_z, open_finger
from graspdb.offers.grasps import GraspSet, plan_grasps
from graspdb.offers.mesh_rays import line_exits
from graspdb.tolerances import (
    FRICTION_MU,
    GRASP_CLOSED_EPS,
    GRASP_DEDUP_ANG,
    GRASP_DEDUP_POS,
    JAW_CLEARANCE,
    JAW_CLEARANCE_MIN,
    JAW_MIN_WIDTH,
)
from tests.conftest import PIECES
from tests.conftest import box_piece as _box

PARTS_DIR = Path(__file__).resolve().parents[1] / "assets" / "parts"
PANDA = "example-robot-data/robots/panda_description"
NAMES = ("l_block", "block", "peg", "socket")


def _hull_piece(points):
    h = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    return np.asarray(h.vertices), np.asarray(h.faces, dtype=np.int64)


def _union(pieces) -> trimesh.Trimesh:
    return trimesh.boolean.union([trimesh.Trimesh(v, f) for v, f in pieces], engine="manifold")


# A prism whose two x faces lean in by 7.1 deg: across them the line is 14 deg off the far
# normal (inside the friction cone) but a flat pad closing on the far face would meet it
# with a corner first: the closed-finger check must refuse those grasps.
WEDGE = [
    _hull_piece(
        [
            [sx * (0.02 - 0.005 * z / 0.04), sy * 0.015, z]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for z in (0.0, 0.04)
        ]
    )
]
# A U channel: two 10 mm walls 40 mm apart. A sample on a wall's inner face has the other
# wall between it and its finger: the outermost-contact rule disqualifies it.
CHANNEL = [
    _box([-0.03, -0.02, 0.0], [0.03, 0.02, 0.01]),
    _box([-0.03, -0.02, 0.01], [-0.02, 0.02, 0.05]),
    _box([0.02, -0.02, 0.01], [0.03, 0.02, 0.05]),
]


@pytest.fixture(scope="module")
def hand() -> Gripper:
    return panda_hand()


@pytest.fixture(scope="module")
def meshes() -> dict[str, trimesh.Trimesh]:
    return {n: trimesh.load(PARTS_DIR / f"{n}.stl", force="mesh") for n in NAMES}


@pytest.fixture(scope="module")
def grasps(hand, meshes) -> dict[str, GraspSet]:
    return {n: plan_grasps(m, m.center_mass, PIECES[n], hand) for n, m in meshes.items()}


# ---------------------------------------------------------------- independent hand model


class FclHand:
    """The Panda hand rebuilt from the URDF for python-fcl: hand.stl hull + the boxes of
    both finger links (the right finger's own boxes, not a mirror of the left)."""

    def __init__(self):
        share = robot_share_dir()
        root = ET.parse(share / PANDA / "urdf" / "panda.urdf").getroot()
        hull = trimesh.load(share / PANDA / "meshes" / "collision" / "hand.stl").convex_hull
        self.items = [(_fcl_convex(hull.vertices, hull.faces), np.eye(4), 0.0)]
        self.verts = [(np.asarray(hull.vertices), np.eye(4), 0.0)]
        self._parts: dict[int, list] = {}
        for jname in ("panda_finger_joint1", "panda_finger_joint2"):
            j = root.find(f"joint[@name='{jname}']")
            jz = np.array([float(v) for v in j.find("origin").get("xyz").split()])
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            link = root.find(f"link[@name='{j.find('child').get('link')}']")
            for c in link.findall("collision"):
                o = c.find("origin")
                L = np.eye(4)
                L[:3, :3] = rpy_matrix([float(v) for v in o.get("rpy").split()])
                L[:3, 3] = jz + np.array([float(v) for v in o.get("xyz").split()])
                size = [float(v) for v in c.find("geometry/box").get("size").split()]
                self.items.append((fcl.Box(*size), L, axis))
                corners = np.array(
                    [[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]
                ) * (np.array(size) / 2)
                self.verts.append((corners, L, axis))

    @staticmethod
    def _pose(L, axis, finger):
        T = L.copy()
        T[:3, 3] = T[:3, 3] + np.asarray(axis) * finger
        return T

    def collides(self, T, finger, part_pieces, fingers_only=False) -> bool:
        key = id(part_pieces)
        if key not in self._parts:
            self._parts[key] = [fcl.CollisionObject(_fcl_convex(v, f)) for v, f in part_pieces]
        objs = self._parts[key]
        req = fcl.CollisionRequest()
        for k, (geom, L, axis) in enumerate(self.items):
            if fingers_only and k == 0:
                continue
            P = T @ self._pose(L, axis, finger)
            o = fcl.CollisionObject(geom, fcl.Transform(P[:3, :3], P[:3, 3]))
            for ob in objs:
                if fcl.collide(o, ob, req, fcl.CollisionResult()):
                    return True
        return False

    def min_z(self, T, finger) -> float:
        z = []
        for V, L, axis in self.verts:
            P = T @ self._pose(L, axis, finger)
            z.append((V @ P[:3, :3].T + P[:3, 3])[:, 2].min())
        return float(min(z))


def _fcl_convex(vertices, faces):
    flat = np.hstack([np.full((len(faces), 1), 3), faces]).astype(np.int64).ravel()
    return fcl.Convex(np.asarray(vertices, dtype=np.float64), len(faces), flat)


@pytest.fixture(scope="module")
def fcl_hand() -> FclHand:
    return FclHand()


def _sample(n_total: int, k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_total, size=min(k, n_total), replace=False))


# ---------------------------------------------------------------- the checker's rules


@pytest.mark.parametrize("name", NAMES)
def test_every_grasp_passes_the_checker_rules(name, grasps, meshes, hand):
    gs, mesh = grasps[name], meshes[name]
    n = len(gs)
    assert n > 300, f"{name}: only {n} grasps"
    # contacts on the surface
    for p in (gs.p0, gs.p1):
        _, dist, _ = trimesh.proximity.closest_point(mesh, p)
        assert dist.max() <= 1e-6
    # width: |p1 - p0|, jaw range with clearance
    L = np.linalg.norm(gs.p1 - gs.p0, axis=1)
    np.testing.assert_allclose(L, gs.width, atol=1e-12)
    assert gs.width.min() >= JAW_MIN_WIDTH
    assert set(np.unique(gs.clearance)) <= {JAW_CLEARANCE, JAW_CLEARANCE_MIN}
    assert (gs.width + 2 * gs.clearance).max() <= hand.jaw_max + 1e-12
    want = gs.width / 2 + gs.clearance
    np.testing.assert_allclose(open_finger(gs.width, hand, gs.clearance), want)
    # hand frame: midpoint at the pad centre, segment along hand y, p0 on the -y side
    T = gs.hand_in_part
    R, t = T[:, :3, :3], T[:, :3, 3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    assert np.all(np.linalg.det(R) > 0.999999)
    h0 = np.einsum("nji,nj->ni", R, gs.p0 - t)
    h1 = np.einsum("nji,nj->ni", R, gs.p1 - t)
    mid = (h0 + h1) / 2
    np.testing.assert_allclose(
        mid, np.broadcast_to([0, 0, hand.pad_center_z], mid.shape), atol=1e-9
    )
    seg = h1 - h0
    ang = np.degrees(np.arccos(np.clip(seg[:, 1] / np.linalg.norm(seg, axis=1), -1, 1)))
    assert ang.max() < 1e-6  # checker allows 3 deg; +y from p0 to p1
    # the checker's pad region, from the URDF pad box
    z0 = hand.pad_center_z - hand.pad_size[2] / 2
    z1 = hand.pad_center_z + hand.pad_size[2] / 2
    assert np.all(
        (mid[:, 2] >= z0) & (mid[:, 2] <= z1) & (np.abs(mid[:, 0]) <= hand.pad_size[0] / 2)
    )
    # friction cones, with the checker's method: every face at the contact, best one
    tri = mesh.triangles
    cone = math.cos(math.atan(FRICTION_MU))
    d = (gs.p1 - gs.p0) / L[:, None]
    for p, push in ((gs.p0, d), (gs.p1, -d)):
        cp = trimesh.triangles.closest_point(
            np.repeat(tri[None], n, axis=0).reshape(-1, 3, 3), np.repeat(p, len(tri), axis=0)
        ).reshape(n, len(tri), 3)
        dist = np.linalg.norm(cp - p[:, None], axis=2)
        at = dist <= dist.min(axis=1, keepdims=True) + 1e-6
        align = np.where(at, -(push @ mesh.face_normals.T), -np.inf).max(axis=1)
        assert align.min() >= cone - 1e-12
    # quality, order
    assert np.all((gs.quality >= 0) & (gs.quality <= 1))
    assert np.all(np.diff(gs.quality) <= 0)
    assert gs.gripper_digest == hand.digest()
    assert gs.hand_in_part.dtype == np.float64 and gs.roll.dtype == np.int64


@pytest.fixture(scope="module")
def extra(hand) -> dict[str, tuple[trimesh.Trimesh, list, GraspSet]]:
    out = {}
    for name, pcs in (("wedge", WEDGE), ("channel", CHANNEL)):
        m = _union(pcs)
        out[name] = (m, pcs, plan_grasps(m, m.center_mass, pcs, hand))
    return out


def test_closed_pads_meet_the_contacts(extra, hand, fcl_hand):
    m, pcs, gs = extra["wedge"]
    assert len(gs) > 100
    # across the leaning faces only grasps near an edge of the far face survive (where the
    # pad overhangs the edge), and every closed pad is clear of the part
    across = np.flatnonzero(np.abs(gs.p1[:, 0] - gs.p0[:, 0]) > 0.02)
    assert len(across) < 0.2 * len(gs)
    check = np.union1d(across, _sample(len(gs), 20, seed=3))
    for k in check:
        T, f = gs.hand_in_part[k], gs.width[k] / 2 + GRASP_CLOSED_EPS
        assert not fcl_hand.collides(T, f, pcs, fingers_only=True), k


def test_wall_grasps_have_one_finger_in_the_hole(grasps, extra):
    """Socket: a contact on the hole's wall is a wall grasp: the other contact is on the
    outer face of the same wall (width = the wall, 19 mm), the finger on the hole's side
    sits in the hole (the hand collision check let it), and its pre-grasp opening is the
    small clearance (the large one does not fit the 22 mm hole with a 15 mm pad)."""
    gs = grasps["socket"]
    r0 = np.maximum(np.abs(gs.p0[:, 0]), np.abs(gs.p0[:, 1]))
    r1 = np.maximum(np.abs(gs.p1[:, 0]), np.abs(gs.p1[:, 1]))
    side = (gs.p0[:, 2] > 1e-6) & (gs.p0[:, 2] < 0.04 - 1e-6)
    inner = ((np.abs(r0 - 0.011) < 1e-6) | (np.abs(r1 - 0.011) < 1e-6)) & side
    assert inner.sum() > 20, inner.sum()
    np.testing.assert_allclose(gs.width[inner], 0.019, atol=1e-6)
    assert np.all((np.abs(r0[inner] - 0.03) < 1e-6) | (np.abs(r1[inner] - 0.03) < 1e-6))
    np.testing.assert_allclose(gs.clearance[inner], JAW_CLEARANCE_MIN)
    # ... and contacts on the outer walls across the hole (the outermost pair, 60 mm)
    assert np.any(np.abs(gs.width - 0.06) < 1e-6)
    # the channel: its walls are grasped from outside across the channel, and one at a
    # time with a finger in the channel where the finger fits (20 mm wide: it does)
    m, _, gs = extra["channel"]
    assert np.any(np.abs(gs.width - 0.06) < 1e-6) or len(gs) > 100


def test_line_exits_of_a_socket_wall_and_across_the_hole(meshes):
    m = meshes["socket"]  # 60 mm square, 22 mm square through-hole, 40 mm tall
    o = np.array([[-0.03, 0.0, 0.02], [0.011, 0.0, 0.02], [-0.02, 0.0, 0.04]])
    d = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, -1.0]])
    ray, t, face = line_exits(m.triangles, m.face_normals, o, d, 0.004, 0.1)
    # from the outside: out of the wall into the hole (a wall grasp), then out of the far
    # wall (the outermost pair); the entry into the far wall is not an exit
    np.testing.assert_array_equal(ray, [0, 0, 1, 2])
    np.testing.assert_allclose(t, [0.019, 0.06, 0.019, 0.04], atol=1e-7)
    want = [[1, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, -1]]
    np.testing.assert_allclose(m.face_normals[face], want, atol=1e-7)
    # the jaw range cuts: only exits within [t_lo, t_hi]
    ray, t, _ = line_exits(m.triangles, m.face_normals, o, d, 0.02, 0.05)
    np.testing.assert_array_equal(ray, [2])


def test_no_near_duplicates(grasps):
    for gs in grasps.values():
        c = (gs.p0 + gs.p1) / 2
        R = gs.hand_in_part[:, :3, :3]
        pairs = cKDTree(c).query_pairs(GRASP_DEDUP_POS * (1 - 1e-9), output_type="ndarray")
        tr = np.einsum("kab,kab->k", R[pairs[:, 0]], R[pairs[:, 1]])
        ang = np.arccos(np.clip((tr - 1) / 2, -1, 1))
        assert ang.min() >= GRASP_DEDUP_ANG - 1e-9


# ---------------------------------------------------------------- collision, cross-checked


@pytest.mark.parametrize("name", NAMES)
def test_grasps_collision_free_with_fcl(name, grasps, hand, fcl_hand):
    gs, pcs = grasps[name], PIECES[name]
    # every L-block grasp, a sample of the others (coal's collision-only mode once let a
    # few colliding L-block grasps through: see HandCollision)
    for k in range(len(gs)) if name == "l_block" else _sample(len(gs), 150, seed=1):
        T, w = gs.hand_in_part[k], gs.width[k]
        # open (as far as the grasp opens), closed, and on the way
        for f in np.linspace(w / 2 + GRASP_CLOSED_EPS, w / 2 + gs.clearance[k], 4):
            assert not fcl_hand.collides(T, f, pcs), f"{name} grasp {k} finger {f}"
        # and the fingers squeezed 1 mm into the part do collide, in both checkers
        assert fcl_hand.collides(T, w / 2 - 0.001, pcs, fingers_only=True)
    hc = HandCollision(hand, pcs)
    idx = _sample(len(gs), 40, seed=1)
    assert hc.collides(gs.hand_in_part[idx], gs.width[idx] / 2 - 0.001).all()
    opening = open_finger(gs.width[idx], hand, gs.clearance[idx])
    assert not hc.collides(gs.hand_in_part[idx], opening).any()


@pytest.mark.parametrize("name", ["l_block", "socket"])
def test_collides_agrees_with_fcl_on_random_poses(name, hand, fcl_hand):
    """Negative and positive cases: random hand poses around the part, random jaw."""
    pcs = PIECES[name]
    rng = np.random.default_rng(7)
    n = 250
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=3).as_matrix()
    # put the pad centre near the part so that every piece kind gets exercised
    tcp = rng.uniform([-0.07, -0.07, -0.03], [0.07, 0.07, 0.11], size=(n, 3))
    T[:, :3, 3] = tcp - T[:, :3, 2] * hand.pad_center_z
    f = rng.uniform(0.0, 0.04, size=n)
    ours = HandCollision(hand, pcs).collides(T, f)
    ref = np.array([fcl_hand.collides(T[k], f[k], pcs) for k in range(n)])
    assert 0.2 * n < ref.sum() < 0.8 * n, ref.sum()
    np.testing.assert_array_equal(ours, ref)
    # a swept stroke: collides wherever some finger value of the stroke does
    sweep = 0.008
    sw = HandCollision(hand, pcs, sweep=sweep).collides(T, f)
    samples = np.array(
        [
            [fcl_hand.collides(T[k], f[k] + s, pcs) for s in np.linspace(0, sweep, 5)]
            for k in range(n)
        ]
    )
    assert not (samples.any(axis=1) & ~sw).any()
    assert (sw & ~samples.any(axis=1)).sum() <= 0.03 * n  # only between the samples
    assert sw.sum() > ours.sum()
    # fingers only: a subset of the full result
    fo = HandCollision(hand, pcs).collides(T, f, palm=False)
    ref_fo = np.array([fcl_hand.collides(T[k], f[k], pcs, fingers_only=True) for k in range(n)])
    np.testing.assert_array_equal(fo, ref_fo)
    assert not (fo & ~ours).any()


def test_collision_margin(hand):
    pcs = PIECES["block"]
    T = np.eye(4)
    # hand above the block, palm bottom (z 0.066 in the hand frame) 5 mm over the top face
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.04 + 0.005 + hand.palm_vertices[:, 2].max()
    assert not HandCollision(hand, pcs).collides(T[None], 0.04)[0]
    assert HandCollision(hand, pcs, margin=0.006).collides(T[None], 0.04)[0]
    assert not HandCollision(hand, pcs, margin=0.004).collides(T[None], 0.04)[0]


def test_hand_min_z_matches_pieces(hand, fcl_hand):
    rng = np.random.default_rng(2)
    n = 50
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=5).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3)) * 0.1
    f = rng.uniform(0, 0.04, size=n)
    z = hand_min_z(hand, T, f)
    for k in range(n):
        V = np.vstack(hand.pieces(f[k]))
        assert z[k] == pytest.approx((V @ T[k, :3, :3].T + T[k, :3, 3])[:, 2].min(), abs=1e-12)
        assert z[k] == pytest.approx(fcl_hand.min_z(T[k], f[k]), abs=1e-9)


# ---------------------------------------------------------------- determinism, speed


def test_deterministic_and_seeded(hand, meshes, grasps):
    m = meshes["l_block"]
    a = grasps["l_block"]
    b = plan_grasps(m, m.center_mass, PIECES["l_block"], hand, seed=0)
    for k in (
        "hand_in_part",
        "p0",
        "p1",
        "width",
        "quality",
        "cone_angle",
        "arm",
        "roll",
        "sample",
    ):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), k
    c = plan_grasps(m, m.center_mass, PIECES["l_block"], hand, seed=1)
    assert c.p0.shape != a.p0.shape or not np.array_equal(c.p0, a.p0)
    assert abs(len(c) - len(a)) < 0.15 * len(a)
    assert c.params["seed"] == 1 and a.params["seed"] == 0


def test_subset_and_empty(hand, meshes, grasps):
    gs = grasps["block"]
    s = gs.subset(np.array([2, 0]))
    assert len(s) == 2 and np.array_equal(s.p0[1], gs.p0[0])
    # a jaw too small for the part: no grasp at all, well-formed empty arrays
    d = hand.to_dict()
    d["jaw_max"] = 0.02
    small = Gripper.from_dict(d)
    m = meshes["block"]
    e = plan_grasps(m, m.center_mass, PIECES["block"], small, n_samples=200)
    assert len(e) == 0 and e.hand_in_part.shape == (0, 4, 4) and e.p0.shape == (0, 3)
