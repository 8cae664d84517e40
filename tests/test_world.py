"""planner.world.collision: coal verdicts vs the independent python-fcl checker, pair rules,
parts."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from graspdb.errors import PlanningError
from graspdb.tolerances import CONTACT_TOL
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world.collision import World

CHECK_PLAN_PY = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check_plan.py"
TABLE = dict(height=0.0, center=np.array([0.5, 0.0]), size=np.array([1.0, 1.2]))


def _load_check_plan():
    spec = importlib.util.spec_from_file_location("check_plan_for_tests", CHECK_PLAN_PY)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _T(xyz, rpy=(0.0, 0.0, 0.0)):
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # = Rz Ry Rx (URDF rpy)
    T[:3, 3] = xyz
    return T


def _box_stl(path: Path, size) -> Path:
    import trimesh

    m = trimesh.creation.box(size)
    m.apply_translation([0, 0, size[2] / 2])  # resting on z = 0 in the part frame
    m.export(path)
    return path


# hand pose in part A's frame: from above, approach axis (hand z) pointing down
GRASP_A = _T([0.0, 0.0, 0.025 + 0.1034], (np.pi, 0.0, 0.0))
OBSTACLES = [
    (np.array([0.1, 0.1, 0.4]), _T([0.45, 0.25, 0.2])),
    (np.array([0.3, 0.05, 0.3]), _T([0.3, -0.35, 0.3], (0.2, 0.1, 0.5))),
]
POSE_A = _T([0.5, -0.05, 0.0], (0, 0, 0.4))
POSE_B = _T([0.35, 0.1, 0.0])


@pytest.fixture(scope="module")
def cp():
    return _load_check_plan()


@pytest.fixture(scope="module")
def base():
    return _T([0.05, -0.02, 0.01], (0.0, 0.0, 0.3))


def _scene(tmp, cp, base, model: str, ref_robot):
    """(our World, the checker's World) on the same task for robot ``model``, its base
    moved; ``ref_robot(spec)`` is the checker's robot."""
    mp = pytest.MonkeyPatch()
    mp.setenv("XDG_CACHE_HOME", str(tmp / "cache"))  # the checker caches convex pieces
    rs = robot_spec(model)
    parts = {}
    for name, size in (("A", [0.04, 0.06, 0.05]), ("B", [0.05, 0.05, 0.08])):
        p = _box_stl(tmp / f"{name}.stl", size)
        parts[name] = cp.Part(name, str(p), hashlib.sha256(p.read_bytes()).hexdigest())
        parts[name].convex()
    mp.undo()
    ref = cp.World(
        ref_robot(rs),
        base,
        TABLE,
        OBSTACLES,
        parts,
        {"A": POSE_A, "B": POSE_B},
        CONTACT_TOL,  # the same penetration threshold as ours at margin 0
        list(rs.arm_joints),
        list(rs.finger_joints),
    )
    w = World(Robot(rs, base), TABLE["center"], TABLE["size"], TABLE["height"], OBSTACLES)
    w.add_part("A", parts["A"].convex(), POSE_A)
    w.add_part("B", parts["B"].convex(), POSE_B)
    return w, ref


@pytest.fixture(scope="module")
def scene(tmp_path_factory, cp, base):
    """(our World, the checker's World) on the same task, robot base moved."""
    return _scene(
        tmp_path_factory.mktemp("world"),
        cp,
        base,
        "panda",
        lambda rs: cp.Robot(rs.urdf, rs.srdf, rs.package_dirs[0]),
    )


def _boundary_configs(w: World, rng, n: int, finger: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs of configurations straddling a collision boundary (bisected to 2e-3 rad)."""
    r = w.robot
    Q, F = [], []
    while len(Q) < 2 * n:
        a, b = r.random_q(rng), r.random_q(rng)
        va, vb = w.is_valid(a, finger, 0.0), w.is_valid(b, finger, 0.0)
        if va == vb:
            continue
        while np.abs(b - a).max() > 2e-3:
            m = (a + b) / 2
            if w.is_valid(m, finger, 0.0) == va:
                a = m
            else:
                b = m
        Q += [a, b]
        F += [finger, finger]
    return np.array(Q), np.array(F)


def _agreement(w: World, ref, Q, F, held, E):
    ours = np.array([w.is_valid(q, f, 0.0) for q, f in zip(Q, F, strict=True)])
    theirs = np.ones(len(Q), dtype=bool)
    for k, *_ in ref.check(Q, F, held, "panda_hand", E):
        theirs[k] = False
    return ours, theirs


@pytest.mark.parametrize("held", [None, "A"])
def test_coal_agrees_with_python_fcl_checker(scene, held):
    w, ref = scene
    rng = np.random.default_rng(11 if held else 7)
    E = None
    if held:
        w.attach("A", GRASP_A)
        E = GRASP_A
    try:
        Q = w.robot.random_q(rng, 1000)
        F = rng.uniform(0.0, 0.04, len(Q))
        Qb, Fb = _boundary_configs(w, rng, 100, 0.04)
        Q, F = np.vstack([Q, Qb]), np.concatenate([F, Fb])
        ours, theirs = _agreement(w, ref, Q, F, held, E)
    finally:
        if held:
            w.detach("A", w.robot.home)
            w.set_part_pose("A", POSE_A)
    assert 0.1 < ours.mean() < 0.95, "both verdicts must occur"
    assert (ours == theirs).mean() >= 0.999, np.nonzero(ours != theirs)[0][:10]


def test_pairs_follow_the_checker_rules(scene):
    w, _ = scene
    r = w.robot
    fingers = set(r.finger_links)

    def pairs():
        return {frozenset(p) for p in w.checked_pairs()}

    ps = pairs()
    assert not ps & r.disabled_pairs
    assert frozenset(("panda_link0", "table")) not in ps
    assert frozenset(("panda_link1", "table")) in ps
    assert frozenset(("panda_link0", "obstacle 0")) in ps
    assert frozenset(("panda_leftfinger", "A")) in ps  # not held: fingers checked
    assert frozenset(("A", "B")) not in ps
    assert not any("table" in p and ("A" in p or "B" in p) for p in ps)
    assert not any("obstacle 0" in p and "obstacle 1" in p for p in ps)
    w.attach("A", GRASP_A)
    try:
        ps = pairs()
        assert not any("A" in p and p & fingers for p in ps)
        assert frozenset(("panda_hand", "A")) in ps
        assert frozenset(("A", "B")) in ps
        assert frozenset(("A", "obstacle 1")) in ps
        assert frozenset(("A", "table")) in ps  # the table plane (held part only)
        assert frozenset(("B", "panda_rightfinger")) in ps
    finally:
        w.detach("A", r.home)
        w.set_part_pose("A", POSE_A)


@pytest.fixture
def world():
    r = Robot(robot_spec("panda"))
    return World(r, TABLE["center"], TABLE["size"], TABLE["height"], [])


def _down_q(w: World, xyz):
    from planner.world.ik import IK

    T = _T(xyz, (np.pi, 0.0, 0.0))
    q = IK(w.robot).solve(T)
    assert q is not None
    return q


def _box_pieces(size):
    import trimesh

    m = trimesh.creation.box(size)
    return [(np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64))]


def test_margin_is_a_distance_to_the_environment(world):
    # hand pointing down, finger pads (lowest point 0.1129 m below the flange) 5 mm above a plate
    q = _down_q(world, [0.5, 0.0, 0.3])
    tip = world.robot.fk(q)[2, 3] - 0.1129
    world.add_part("P", _box_pieces([0.2, 0.2, 0.02]), _T([0.5, 0.0, tip - 0.005 - 0.01]))
    assert world.is_valid(q, 0.04, 0.0)
    assert world.is_valid(q, 0.04, 0.003)
    assert not world.is_valid(q, 0.04, 0.01)
    # Python bools both ways: OMPL's callback raises std::bad_cast on numpy's
    assert type(world.is_valid(q, 0.04, 0.0)) is bool
    assert type(world.is_valid(q, 0.04, 0.01)) is bool
    assert world.collisions(q, 0.04, 0.01) and not world.collisions(q, 0.04, 0.0)


def test_finger_value_moves_the_finger_geometry(world):
    q = _down_q(world, [0.5, 0.0, 0.3])
    tcp = world.robot.fk(q, "panda_hand_tcp")
    # a 3 cm wide bar between the open fingers, along the hand's closing axis (y)
    world.add_part("bar", _box_pieces([0.01, 0.03, 0.01]), tcp)
    assert world.is_valid(q, 0.04)
    assert not world.is_valid(q, 0.005)
    assert {p for pair in world.collisions(q, 0.005) for p in pair} >= {"bar"}
    # held, the fingers may touch it; the palm may not
    world.attach("bar", np.linalg.inv(tcp) @ world.robot.fk(q))
    assert world.is_valid(q, 0.005)
    pose = world.detach("bar", q)
    np.testing.assert_allclose(pose, tcp, atol=1e-9)
    world.attach("bar", np.linalg.inv(tcp @ _T([0, 0, -0.06])) @ world.robot.fk(q))
    assert ("panda_hand", "bar") in world.collisions(q, 0.04) or (
        "bar",
        "panda_hand",
    ) in world.collisions(q, 0.04)


def test_held_part_vs_table_uses_the_plane(world):
    q = _down_q(world, [0.5, 0.0, 0.2])
    H, tcp = world.robot.fk(q), world.robot.fk(q, "panda_hand_tcp")
    h = 0.05  # half height of a 2 x 2 x 10 cm bar held between the fingers
    for low, ok in ((0.001, True), (-0.001, False), (-CONTACT_TOL / 2, True)):
        P = _T([tcp[0, 3], tcp[1, 3], low + h])  # lowest vertex at z = low
        world.add_part("held", _box_pieces([0.02, 0.02, 2 * h]), P)
        world.attach("held", np.linalg.inv(P) @ H)
        assert world.is_valid(q, 0.01) == ok, low
        world.remove_part("held")


def test_set_part_pose_remove_and_errors(world):
    q = _down_q(world, [0.5, 0.0, 0.3])
    tcp = world.robot.fk(q, "panda_hand_tcp")
    world.add_part("P", _box_pieces([0.1, 0.1, 0.05]), tcp)  # wider than the open jaw
    assert not world.is_valid(q, 0.04)
    world.set_part_pose("P", _T([0.9, 0.5, 0.025]))
    assert world.is_valid(q, 0.04)
    np.testing.assert_allclose(world.part_pose("P"), _T([0.9, 0.5, 0.025]))
    world.set_part_pose("P", tcp)
    world.remove_part("P")
    assert world.is_valid(q, 0.04)
    with pytest.raises(PlanningError, match="no part 'P'"):
        world.set_part_pose("P", tcp)
    world.add_part("P", _box_pieces([0.05, 0.05, 0.05]), tcp)
    with pytest.raises(PlanningError, match="already"):
        world.add_part("P", _box_pieces([0.05, 0.05, 0.05]), tcp)
    world.attach("P", np.eye(4))
    with pytest.raises(PlanningError, match="held"):
        world.set_part_pose("P", tcp)
    world.add_part("Q", _box_pieces([0.05, 0.05, 0.05]), _T([0.9, 0.5, 0.025]))
    with pytest.raises(PlanningError, match="already holds"):
        world.attach("Q", np.eye(4))
    with pytest.raises(PlanningError, match="pieces"):
        world.add_part("R", [], tcp)


def test_detach_defaults_to_the_last_checked_configuration(world):
    q = _down_q(world, [0.45, 0.1, 0.3])
    world.add_part("P", _box_pieces([0.02, 0.02, 0.02]), _T([0.9, 0.5, 0.01]))
    E = _T([0, 0, 0.11], (np.pi, 0, 0))
    world.attach("P", E)
    world.is_valid(q, 0.01)
    np.testing.assert_allclose(world.detach("P"), world.robot.fk(q) @ np.linalg.inv(E), atol=1e-12)


@pytest.fixture(scope="module")
def gen3_scene(tmp_path_factory, cp, base):
    """The same scene for the Kinova Gen3 with its 2F-85 (mimic joints, continuous joints)."""
    tmp = tmp_path_factory.mktemp("world_gen3")
    return _scene(tmp, cp, base, "gen3_robotiq_2f85", lambda rs: cp.load_robot(rs.name))


def test_gen3_coal_agrees_with_python_fcl_checker(gen3_scene):
    """Arm links on the table (its base excepted), the 2F-85's mimic joints following
    the knuckle, the SRDF's and the adjacent links' pairs left out: as the checker."""
    w, ref = gen3_scene
    r = w.robot
    assert r.base_links == {"world", "base_link"}
    assert frozenset(("base_link", "table")) not in {frozenset(p) for p in w.checked_pairs()}
    rng = np.random.default_rng(5)
    Q = r.random_q(rng, 300)
    F = rng.uniform(0.0, 0.8, len(Q))
    Qb, Fb = _boundary_configs(w, rng, 30, 0.0)
    Q, F = np.vstack([Q, Qb]), np.concatenate([F, Fb])
    ours = np.array([w.is_valid(q, f, 0.0) for q, f in zip(Q, F, strict=True)])
    theirs = np.ones(len(Q), dtype=bool)
    for k, *_ in ref.check(Q, F, None, "end_effector_link", None):
        theirs[k] = False
    assert 0.1 < ours.mean() < 0.95, "both verdicts must occur"
    assert (ours == theirs).mean() >= 0.995, np.nonzero(ours != theirs)[0][:10]


def test_the_held_part_meets_a_curved_bore_as_its_mesh(world):
    """A 128-sided pin held in a blind round bore with 0.05 mm clearance, on its floor:
    the socket's convex hull as its only piece fills the bore (as coacd's pieces bulge into
    it, by less), its mesh does not: with the mesh the pose is valid, pushed 0.5 mm into
    the wall or 0.5 mm into the floor it is not."""
    from tests.test_exact_contact import pin, socket

    q = _down_q(world, [0.5, 0.0, 0.3])
    H, tcp = world.robot.fk(q), world.robot.fk(q, "panda_hand_tcp")
    p, s = pin(), socket(blind=0.015)  # the bore's floor 5 mm above the socket's bottom

    def hull(m):
        return [(np.asarray(m.convex_hull.vertices), np.asarray(m.convex_hull.faces))]

    P = _T([tcp[0, 3], tcp[1, 3], tcp[2, 3] - 0.04])  # the pin's foot 40 mm below the tcp
    mesh = (np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64))
    for shift, with_mesh, ok in (
        ((0, 0, 0), False, False),
        ((0, 0, 0), True, True),
        ((5e-4, 0, 0), True, False),
        ((0, 0, 5e-4), True, False),
    ):
        S = _T(P[:3, 3] + np.array([0.0, 0.0, -0.005]) + np.array(shift))
        world.add_part("socket", hull(s), S, mesh=mesh if with_mesh else None)
        world.add_part("pin", hull(p), P)
        world.attach("pin", np.linalg.inv(P) @ H)
        assert world.is_valid(q, 0.04, 0.0) == ok, (shift, with_mesh)
        if with_mesh and ok:  # the robot still meets the socket's pieces, not its mesh
            assert any("mesh" not in ab for ab in world.checked_pairs())
        world.remove_part("pin")
        world.remove_part("socket")
