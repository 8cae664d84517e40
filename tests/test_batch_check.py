"""planner.world.batch_check and batch_fk: the batched check says what coal says, one
configuration at a time; plans with it are the same plans and pass check-plan."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from planner.robot.arm import Robot
from planner.robot.robots import robot_names, robot_spec
from planner.world import batch_check as bc
from planner.world.batch_fk import TreeFK
from planner.world.collision import World
from planner.world.ik import IK
from planner.world.motion import JointPlanner, check_path
from tests.test_motion import _plan_document

TABLE = dict(height=0.0, center=[0.5, 0.0], size=[1.0, 1.2])


def _T(xyz, yaw=0.0, R=None):
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    if R is not None:
        T[:3, :3] = T[:3, :3] @ R
    T[:3, 3] = xyz
    return T


def _box_piece(size):
    m = trimesh.creation.box(size)
    m.apply_translation([0, 0, size[2] / 2])  # resting on z = 0 in the part frame
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module", params=robot_names())
def robot(request):
    return Robot(robot_spec(request.param), _T([0.03, -0.02, 0.01], 0.2))


def _world(robot: Robot, held: bool) -> World:
    """Table, two boxes (one turned), part A (held or on the table) and part B with its
    mesh on the table: every kind of pair the world checks."""
    obstacles = [
        (np.array([0.1, 0.1, 0.4]), _T([0.45, 0.25, 0.2])),
        (np.array([0.3, 0.05, 0.3]), _T([0.3, -0.35, 0.3], 0.5)),
    ]
    w = World(robot, TABLE["center"], TABLE["size"], TABLE["height"], obstacles)
    a, b = _box_piece([0.04, 0.06, 0.05]), _box_piece([0.05, 0.05, 0.08])
    w.add_part("A", [a], _T([0.5, -0.05, 0.0], 0.4))
    w.add_part("B", [b], _T([0.35, 0.1, 0.0]), mesh=b)
    if held:  # from above, the part's top 5 mm past the palm (the links rigid with the hand)
        depth = 0.05 + w._wrist[:, 2].max() + 0.005
        w.attach("A", _T([0.0, 0.0, depth], R=np.diag([1.0, -1.0, -1.0])))
    return w


def _near_boundary(w: World, rng, n: int, finger: float, margin: float) -> np.ndarray:
    """(2 n, 7) configurations straddling a collision boundary, 1e-3 rad apart."""
    r, out = w.robot, []
    while len(out) < 2 * n:
        a, b = r.random_q(rng), r.random_q(rng)
        va = w.exact_valid(a, finger, margin)
        if va == w.exact_valid(b, finger, margin):
            continue
        while np.abs(b - a).max() > 1e-3:
            m = (a + b) / 2
            a, b = (m, b) if w.exact_valid(m, finger, margin) == va else (a, m)
        out += [a, b]
    return np.array(out)


@pytest.mark.parametrize("shared", [False, True])
def test_tree_fk_matches_pinocchio(robot, shared):
    """Every joint frame of the full model, also with the finger columns shared (one
    finger value for the batch, its joints placed from the hand)."""
    m = robot.full_model
    d = m.createData()
    X = np.array([pin.randomConfiguration(m) for _ in range(20)])
    fk = TreeFK(m)
    if shared:
        X[:, robot.finger_idx_q] = X[0, robot.finger_idx_q]
        fk.shared(robot.finger_idx_q)
        assert fk._fixed  # the shortcut is taken
    H = fk(X)
    for b, x in enumerate(X):
        pin.forwardKinematics(m, d, x)
        for j in range(m.njoints):
            assert np.allclose(H[b, j, :, :3], d.oMi[j].rotation, atol=1e-12)
            assert np.allclose(H[b, j, :, 3], d.oMi[j].translation, atol=1e-12)


@pytest.mark.parametrize("held", [False, True])
def test_batch_never_frees_what_coal_refuses(robot, held):
    """A few thousand configurations near collision boundaries and at random, both
    margins: a configuration the sphere pass clears is one coal calls free, and the
    batch's first invalid index is the one-at-a-time answer."""
    w = _world(robot, held)
    rng = np.random.default_rng(5 if held else 6)
    finger = robot.finger_open
    for margin in (0.0, 0.01):
        Q = np.vstack([_near_boundary(w, rng, 400, finger, margin), robot.random_q(rng, 700)])
        ref = np.array([w.exact_valid(q, finger, margin) for q in Q])
        w.first_invalid(Q[:10], finger, margin)  # makes the checker
        clear = w._batch.clear(Q, finger, margin)
        assert not (clear & ~ref).any(), np.flatnonzero(clear & ~ref)
        assert ref.sum() > 300 and (~ref).sum() > 300  # both sides are tested
        assert clear.sum() > 0.3 * ref.sum()  # and the first pass does clear configurations
        for k in range(0, len(Q), 50):
            seq = next((i for i, v in enumerate(ref[k : k + 50]) if not v), None)
            assert w.first_invalid(Q[k : k + 50], finger, margin) == seq


def test_batched_plans_are_the_same_plans_and_pass_check_plan(tmp_path, check_plan):
    """RRTConnect with the batched motion checks returns the path it returns with OMPL's
    one-at-a-time checks (the checks are exact, the search the same), and check-plan
    accepts it."""
    robot = Robot(robot_spec("panda"))
    wall = (np.array([0.3, 0.04, 0.5]), _T([0.5, 0.0, 0.25]))
    worlds = []
    for batched in (True, False):
        w = World(robot, TABLE["center"], TABLE["size"], TABLE["height"], [wall])
        w.batched = batched
        worlds.append(w)
    down = np.diag([1.0, -1.0, -1.0])
    ik = IK(robot)
    qa = ik.solve(_T([0.5, -0.25, 0.15], R=down), world=worlds[0], finger=0.04, margin=0.01)
    qb = ik.solve(_T([0.5, 0.25, 0.15], R=down), world=worlds[0], finger=0.04, margin=0.01)
    paths = [[JointPlanner(w).plan(qa, qb, 0.04, seed=s) for s in range(3)] for w in worlds]
    for p, q in zip(*paths, strict=True):
        assert np.array_equal(p, q)
        assert check_path(worlds[1], p, 0.04)
    assert worlds[0]._batch is not None and worlds[0]._batch.stats["cleared"] > 0
    path = np.vstack([paths[0][0], paths[0][1][::-1][1:]])
    rep = check_plan(_plan_document(tmp_path, robot, path), require_timed=False)
    assert rep["exit"] == 0, rep


def test_moved_and_reattached_parts_are_checked_where_they_are(robot):
    """The first pass follows the world: a part moved, attached, detached and moved back
    (states rebuilt, then taken from the checker's cache) is checked where it is now."""
    w = _world(robot, False)
    rng = np.random.default_rng(9)
    finger = robot.finger_open
    Q = np.vstack([_near_boundary(w, rng, 100, finger, 0.0), robot.random_q(rng, 300)])
    grasp = _T([0.0, 0.0, 0.05 + w._wrist[:, 2].max() + 0.005], R=np.diag([1.0, -1.0, -1.0]))
    poses = [_T([0.35, 0.1, 0.0]), _T([0.45, -0.2, 0.0], 0.7), _T([0.35, 0.1, 0.0])]
    seen = 0
    for pose in poses:
        w.set_part_pose("B", pose)
        for held in (False, True, False):
            if held:
                w.attach("A", grasp)
            elif w.held:
                w.detach("A", robot.home)
                w.set_part_pose("A", _T([0.5, -0.05, 0.0], 0.4))
            ref = np.array([w.exact_valid(q, finger, 0.0) for q in Q])
            bad = w.first_invalid(Q, finger, 0.0)
            assert bad == next((i for i, v in enumerate(ref) if not v), None)
            clear = w._batch.clear(Q, finger, 0.0)
            assert not (clear & ~ref).any()
            seen += int(clear.sum())
    assert seen > 0 and len(w._batch._states) >= 2  # cleared some; states were cached


def _reference_clear(w: World, st, lim: dict, x: np.ndarray) -> bool:
    """The sphere pass for one full configuration x (nq,), written plainly: pinocchio's
    joint frames, every level-1 entry, and its level-2 entries where it fails."""
    m, d = w.model, w.model.createData()
    pin.forwardKinematics(m, d, x)
    H = [d.oMi[j].homogeneous for j in range(m.njoints)]
    OC = np.array([H[j][:3, :3] @ c + H[j][:3, 3] for j, c in zip(st.o_joint, st.o_c, strict=True)])
    SC = np.array([H[j][:3, :3] @ c + H[j][:3, 3] for j, c in zip(st.s_joint, st.s_c, strict=True)])

    def gap(k, p, b, pts):
        if k == bc._SPH:
            return np.linalg.norm(p - pts[b])
        if k == bc._BOX:
            u = np.abs(st.box_R[b].T @ (p - st.box_t[b])) - st.box_h[b]
            return np.linalg.norm(np.maximum(u, 0.0))
        return st.pl_n[b] @ p - st.pl_d[b]

    for k, (l1, l2) in st.fam.items():
        lim1, lim2 = lim[k]
        start, count = st.span[k]
        for e, (a, b, _) in enumerate(l1):
            if gap(k, OC[a], b, OC) > lim1[e]:
                continue
            for e2 in range(start[e], start[e] + count[e]):
                if not gap(k, SC[l2[e2, 0]], l2[e2, 1], SC) > lim2[e2]:
                    return False
    return True


@pytest.mark.parametrize("held", [False, True])
def test_compiled_pass_matches_numpy_and_a_plain_reference(robot, held):
    """sphere_pass.c (built by setup.py) gives the numpy pass's answer on every
    configuration, both margins, and a plain per-configuration reference's on a sample;
    its scan stops at the first configuration of the order it cannot prove."""
    assert bc._sphere_pass is not None, "build it: python setup.py build_ext --inplace"
    w = _world(robot, held)
    rng = np.random.default_rng(11 if held else 12)
    finger = robot.finger_open
    ch = bc.checker_of(w)
    for margin in (0.0, 0.01):
        Q = np.vstack([_near_boundary(w, rng, 200, finger, margin), robot.random_q(rng, 600)])
        c = ch.clear(Q, finger, margin)
        assert np.array_equal(c, ch.clear_numpy(Q, finger, margin))
        assert 0.2 < c.mean() < 0.95  # both answers occur
        st = ch._current()
        lim = st.limits(margin, w.contact_tol)
        for b in rng.choice(len(Q), 60, replace=False):
            x = np.zeros(w.model.nq)
            x[robot.arm_idx_q] = Q[b]
            x[robot.finger_idx_q] = robot.finger_mult * finger + robot.finger_offset
            assert _reference_clear(w, st, lim, x) == c[b]
        packed = ch._compiled(margin)
        code = np.empty(len(Q), dtype=np.uint8)
        bc._sphere_pass.clear(*packed, Q, finger, code)
        assert np.array_equal(code == 1, c)
        order = rng.permutation(len(Q)).astype(np.int64)
        for start in (0, 5, 100):
            p, hit = bc._sphere_pass.scan(*packed, Q, finger, order, start)
            first = next((i for i in range(start, len(Q)) if not c[order[i]]), len(Q))
            assert p == first and hit == (p < len(Q) and code[order[p]] == 2)


@pytest.mark.parametrize("held", [False, True])
def test_inner_spheres_prove_only_real_collisions(robot, held):
    """A configuration the pass calls colliding (an inner sphere deep in a box) is one
    coal refuses, at both margins; and the proof does occur on random configurations."""
    w = _world(robot, held)
    rng = np.random.default_rng(15 if held else 16)
    finger = robot.finger_open
    ch = bc.checker_of(w)
    hits = 0
    for margin in (0.0, 0.01):
        Q = np.vstack([_near_boundary(w, rng, 200, finger, margin), robot.random_q(rng, 1500)])
        code = np.empty(len(Q), dtype=np.uint8)
        bc._sphere_pass.clear(*ch._compiled(margin), Q, finger, code)
        for q in Q[code == 2]:
            assert not w.exact_valid(q, finger, margin)
        hits += int((code == 2).sum())
    assert hits > 20


@pytest.mark.parametrize("held", [False, True])
def test_single_and_ordered_checks_are_coal_answers(robot, held):
    """`valid` (one state) is `World.exact_valid`; `all_valid` in any order, and
    `first_invalid` with one margin a configuration, are the one-at-a-time answers."""
    w = _world(robot, held)
    rng = np.random.default_rng(13 if held else 14)
    finger = robot.finger_open
    ch = bc.checker_of(w)
    Q = np.vstack([_near_boundary(w, rng, 150, finger, 0.01), robot.random_q(rng, 300)])
    M = rng.choice([0.0, 0.01], len(Q))
    ref = np.array([w.exact_valid(q, finger, m) for q, m in zip(Q, M, strict=True)])
    assert all(
        ch.valid(np.ascontiguousarray(q), finger, m) == v for q, m, v in zip(Q, M, ref, strict=True)
    )
    assert np.array_equal(w._last_q, Q[-1])
    assert ref.any() and not ref.all() and ch.stats["cleared"] > 0  # every path is taken
    ref1 = np.array([w.exact_valid(q, finger, 0.01) for q in Q])  # one margin
    for k in range(0, len(Q), 30):
        sl = slice(k, k + 30)
        for m, r in ((M[sl], ref[sl]), (np.full(len(Q[sl]), 0.01), ref1[sl])):
            assert ch.all_valid(Q[sl], finger, m, rng.permutation(len(m))) == bool(r.all())
            first = next((i for i, v in enumerate(r) if not v), None)
            assert w.first_invalid(Q[sl], finger, m) == first


@pytest.mark.parametrize("held", [False, True])
def test_is_valid_is_coal_answer_before_and_after_a_batch(robot, held):
    """`World.is_valid` of a batched world: coal alone in a world state no batch has met
    (the sphere pass's state is not built for one check), the sphere pass first once a
    batch has built it; the answers and ``last_q`` are coal's every time."""
    w = _world(robot, held)
    rng = np.random.default_rng(17 if held else 18)
    finger = robot.finger_open
    Q = np.vstack([_near_boundary(w, rng, 60, finger, 0.01), robot.random_q(rng, 200)])
    ref = [w.exact_valid(q, finger, 0.01) for q in Q]
    assert any(ref) and not all(ref)
    before = [w.is_valid(q, finger, 0.01) for q in Q]
    ch = bc.checker_of(w)
    assert before == ref and ch.stats["cleared"] == 0 and ch.stats["exact"] == len(Q)
    w.first_invalid(Q[:1], finger, 0.01)  # a batch: the pass's state of this world is made
    after = []
    for q in Q:
        after.append(w.is_valid(q, finger, 0.01))
        assert np.array_equal(w._last_q, q)
    assert after == ref and ch.stats["cleared"] > len(Q) // 4


def _unproven_numpy(ch, q, finger, margin) -> list[int]:
    """The level-1 entries (families in order, numbered on) with a failing level-2 entry
    at q: sphere_pass.c `unproven` in plain numpy, from the state's arrays."""
    w, st = ch.world, ch._current()
    lim, r = st.limits(margin, w.contact_tol), w.robot
    X = np.zeros((1, w.model.nq))
    X[:, r.arm_idx_q] = q
    X[:, r.finger_idx_q] = r.finger_mult * finger + r.finger_offset
    S = ch.fk(X)[0]  # (J, 3, 4)
    sc = np.einsum("sij,sj->si", S[st.s_joint, :, :3], st.s_c) + S[st.s_joint, :, 3]
    out, off = [], 0
    for k in bc._FAMILIES:
        l1, l2 = st.fam[k]
        b = l2[:, 1]
        if k == bc._SPH:
            ok = np.linalg.norm(sc[l2[:, 0]] - sc[b], axis=1) > lim[k][1]
        elif k == bc._BOX:
            p = np.einsum("eji,ej->ei", st.box_R[b], sc[l2[:, 0]] - st.box_t[b])
            ok = np.linalg.norm(np.maximum(np.abs(p) - st.box_h[b], 0.0), axis=1) > lim[k][1]
        else:
            ok = (sc[l2[:, 0]] * st.pl_n[b]).sum(axis=1) - st.pl_d[b] > lim[k][1]
        out += (off + np.unique(l2[~ok, 2])).tolist()  # level 1 failed wherever level 2 did
        off += len(l1)
    return out


@pytest.mark.parametrize("held", [False, True])
def test_unproven_pairs_and_coal_on_them_only(robot, held):
    """A configuration the pass does not prove: `unproven` lists the pairs numpy finds
    not clear, and coal on those pairs only (`World.pairs_valid`, or the broadphase
    check when a plane pair is among them) says what the whole check says."""
    w = _world(robot, held)
    rng = np.random.default_rng(19 if held else 20)
    finger = robot.finger_open
    ch = bc.checker_of(w)
    paired = 0
    for margin in (0.0, 0.01):
        Q = np.vstack([_near_boundary(w, rng, 150, finger, margin), robot.random_q(rng, 150)])
        c = ch._compiled(margin)
        code = np.empty(len(Q), dtype=np.uint8)
        bc._sphere_pass.clear(*c, Q, finger, code)
        st = ch._current()
        for q in Q[code == 0]:
            n = bc._sphere_pass.unproven(*c, q, finger, ch._entries)
            assert n > 0 and sorted(ch._entries[:n].tolist()) == _unproven_numpy(
                ch, q, finger, margin
            )
            assert ch._exact(c, q, finger, margin) == w.exact_valid(q, finger, margin)
            paired += int(ch._entries[n - 1] < st.n1_plane)
        for q in Q[code != 0]:
            n = bc._sphere_pass.unproven(*c, q, finger, ch._entries)
            assert n == (0 if code[list(map(tuple, Q)).index(tuple(q))] == 1 else -1)
    assert paired > 50
