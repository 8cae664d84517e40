"""Assembly candidates: interpenetration, insertion directions, triples and their grasps.

The demo pairs: the block in the L-block's inner corner (assets/tasks/paper.toml) and the
peg standing in the socket's through-hole (assets/tasks/regrasp.toml). Independent
cross-checks use python-fcl (its own GJK/EPA on its own convex objects).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from types import SimpleNamespace

import fcl
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from graspdb import tolerances as tol
from graspdb.errors import BuildError, PoseError
from graspdb.geometry.sweep import (
    check_relative,
    insertion_directions,
    penetration_depth,
    sphere_directions,
)
from graspdb.grippers.gripper import panda_hand
from graspdb.grippers.hand import open_finger
from graspdb.offers.grasps import plan_grasps
from graspdb.offers.placements import grasps_clearing_table, stable_placements
from graspdb.pairs.assembly import assembly_rows
from graspdb.pairs.pairparams import AssemblyParams, assembly_key
from graspdb.parts.part import convex_pieces, load_part
from graspdb.transforms import inverse

PARTS = Path(__file__).resolve().parents[1] / "assets" / "parts"
AXIS_TOL = math.radians(3.0)


def _pose(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T


REL_L = _pose([0.008, 0.0, 0.0205])  # paper.toml: block in the L's corner
REL_PEG = _pose([0.0, 0.0, 0.0])  # regrasp.toml: the peg in the socket, its foot on the table


@functools.cache
def gripper():
    return panda_hand()


@functools.cache
def part(name: str) -> SimpleNamespace:
    """Everything the builder would have for one demo part (seed 0)."""
    p = load_part(PARTS / f"{name}.stl")
    pieces = convex_pieces(p, seed=0)
    grasps = plan_grasps(p.mesh, p.com, pieces, gripper(), n_samples=1000, seed=0)
    placements = stable_placements(p.mesh, p.com)
    clear = grasps_clearing_table(placements, grasps, gripper())
    return SimpleNamespace(part=p, pieces=pieces, grasps=grasps, placements=placements, clear=clear)


def rows_for(a: str, b: str, rel: np.ndarray, params=None, placements_a=None, clear_a=None):
    A, B = part(a), part(b)
    return assembly_rows(
        A.part, B.part, rel, gripper(),
        A.placements if placements_a is None else placements_a,
        B.placements, A.grasps, B.grasps,
        A.clear if clear_a is None else clear_a,
        B.clear, A.pieces, B.pieces, params,
    )  # fmt: skip


@functools.cache
def l_rows():
    return rows_for("l_block", "block", REL_L)


@functools.cache
def peg_rows():
    return rows_for("socket", "peg", REL_PEG)


# ---------------------------------------------------------------------- fcl helpers


def _fcl_convex(V: np.ndarray) -> fcl.CollisionObject:
    V = np.ascontiguousarray(V, dtype=np.float64)
    f = ConvexHull(V).simplices
    faces = np.hstack([np.full((len(f), 1), 3), f]).ravel().astype(np.int64)
    return fcl.CollisionObject(fcl.Convex(V, len(f), faces), fcl.Transform())


def _tf(V: np.ndarray, T: np.ndarray) -> np.ndarray:
    return V @ T[:3, :3].T + T[:3, 3]


def fcl_signed_distance(vs_a, vs_b) -> float:
    """Smallest signed distance [m] between two lists of convex vertex sets (python-fcl)."""
    req = fcl.DistanceRequest(enable_signed_distance=True)
    best = math.inf
    objs_b = [_fcl_convex(v) for v in vs_b]
    for va in vs_a:
        oa = _fcl_convex(va)
        for ob in objs_b:
            best = min(best, fcl.distance(oa, ob, req, fcl.DistanceResult()))
    return best


def fcl_hand_hits(hand_pose: np.ndarray, finger: float, obstacles) -> bool:
    """Does the hand at ``hand_pose`` with the fingers at +-finger collide (python-fcl)?"""
    for v in gripper().pieces(finger):
        oh = _fcl_convex(_tf(v, hand_pose))
        for ob in obstacles:
            if fcl.collide(oh, ob, fcl.CollisionRequest(), fcl.CollisionResult()):
                return True
    return False


def hand_lowest(hand_pose: np.ndarray, finger: float) -> float:
    return min(float(_tf(v, hand_pose)[:, 2].min()) for v in gripper().pieces(finger))


def _base_of(c):
    return ("l_block", "block") if c.base == "A" else ("block", "l_block")


# ---------------------------------------------------------------------- penetration


def test_demo_relative_poses_do_not_interpenetrate():
    L, blk, sock, peg = part("l_block"), part("block"), part("socket"), part("peg")
    assert penetration_depth(L.pieces, blk.pieces, REL_L) == 0.0  # 0.5 mm clear of both legs
    assert penetration_depth(sock.pieces, peg.pieces, REL_PEG) == 0.0


def test_interpenetration_is_refused_with_its_depth():
    L, blk = part("l_block"), part("block")
    into = REL_L.copy()
    into[0, 3] -= 0.005  # 5 mm towards the vertical leg: 4.5 mm into it
    assert penetration_depth(L.pieces, blk.pieces, into) == pytest.approx(0.0045, abs=1e-6)
    with pytest.raises(BuildError, match=r"interpenetrate by 4\.50 mm \(max 0\.05 mm\)"):
        check_relative(L.pieces, blk.pieces, into, names=("l_block", "block"))
    with pytest.raises(BuildError, match=r"l_block and block interpenetrate by 4\.50 mm"):
        rows_for("l_block", "block", into)
    # within the tolerance: accepted, and the depth is reported
    near = REL_L.copy()
    near[2, 3] -= 0.00053  # 0.03 mm into the horizontal leg
    depth = check_relative(L.pieces, blk.pieces, near)
    assert depth == pytest.approx(0.00003, abs=2e-6)  # exact pieces: the mesh's depth
    # the same overlap measured independently
    vs_l = [v for v, _ in L.pieces]
    vs_b = [_tf(v, near) for v, _ in blk.pieces]
    assert -fcl_signed_distance(vs_l, vs_b) == pytest.approx(depth, abs=1e-6)
    near[2, 3] -= 0.0001  # 0.13 mm: refused
    with pytest.raises(BuildError, match=r"interpenetrate by 0\.13 mm"):
        check_relative(L.pieces, blk.pieces, near)


def test_bad_relative_pose_is_a_pose_error():
    L, blk = part("l_block"), part("block")
    bad = REL_L.copy()
    bad[0, 0] = 2.0
    with pytest.raises(PoseError):
        penetration_depth(L.pieces, blk.pieces, bad)


# ---------------------------------------------------------------------- directions


def test_sphere_directions_are_even_and_deterministic():
    D = sphere_directions(64)
    assert D.shape == (70, 3)
    np.testing.assert_allclose(np.linalg.norm(D, axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(D[:6], np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]])
    # every direction of a dense probe set is within ~20 degrees of a candidate
    probe = sphere_directions(2000)[6:]
    assert np.arccos(np.clip(probe @ D.T, -1, 1)).min(axis=1).max() < math.radians(20)
    np.testing.assert_array_equal(D, sphere_directions(64))


def _sweep_check(base_pieces, other_pieces, other_in_base, d, distance, stop_deep=False):
    """Sampled sweep at SWEEP_STEP with python-fcl: (deepest penetration, distance at end)."""
    vs_base = [v for v, _ in base_pieces]
    deepest = 0.0
    for s in np.arange(0.0, distance + 1e-12, tol.SWEEP_STEP):
        T = other_in_base.copy()
        T[:3, 3] += s * d
        sd = fcl_signed_distance([_tf(v, T) for v, _ in other_pieces], vs_base)
        deepest = max(deepest, -sd)
        if stop_deep and deepest > tol.SWEEP_CONTACT_TOL + 1e-6:
            break
    return deepest, sd


def test_l_block_directions_agree_with_a_sampled_sweep():
    L, blk = part("l_block"), part("block")
    dirs = insertion_directions(L.pieces, blk.pieces, REL_L)
    D = np.array([d for d, _, _ in dirs])
    # the block leaves the corner away from both legs: +x and +z components (a little
    # negative is fine sliding along y past the leg's 0.5 mm gap), never -x or -z
    assert (D[:, 0] >= -0.02).all() and (D[:, 2] >= -0.02).all()
    for axis in ([1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]):
        assert np.isclose(D @ axis, 1.0).any(), axis
    for axis in ([-1, 0, 0], [0, 0, -1]):
        assert not np.isclose(D @ axis, 1.0).any(), axis
    retract = np.array([r for _, r, _ in dirs])
    assert (np.diff(retract) >= 0).all()  # shortest first
    assert (retract >= tol.RETRACT_DISTANCE).all()
    # straight up it must rise past the vertical leg's top (z = 0.08) plus the gap
    up = int(np.flatnonzero(np.isclose(D[:, 2], 1.0))[0])
    assert retract[up] == pytest.approx(0.08 + tol.PLANNING_MARGIN - 0.0205 + tol.RETRACT_MIN_CLEAR)
    # valid directions: contact at most, and clear of the base at the retracted pose
    for d, r, _ in dirs[::3]:
        deep, end = _sweep_check(L.pieces, blk.pieces, REL_L, d, r)
        assert deep <= tol.SWEEP_CONTACT_TOL + 1e-6
        assert end >= tol.PLANNING_MARGIN - 1e-6
    # invalid ones really run into the L
    valid = {tuple(np.round(d, 12)) for d, _, _ in dirs}
    bad = [d for d in sphere_directions(64) if tuple(np.round(d, 12)) not in valid]
    assert len(bad) > 30
    for d in bad[::4]:
        deep, _ = _sweep_check(L.pieces, blk.pieces, REL_L, d, 0.1, stop_deep=True)
        assert deep > tol.SWEEP_CONTACT_TOL


def test_peg_leaves_the_socket_along_the_hole_axis_only():
    sock, peg = part("socket"), part("peg")
    dirs = insertion_directions(sock.pieces, peg.pieces, REL_PEG)
    D = np.array([d for d, _, _ in dirs])
    assert len(D) >= 2
    assert np.arccos(np.abs(D[:, 2])).max() < AXIS_TOL
    d, r, _ = dirs[0]  # up: the peg's foot leaves the hole's top (40 mm) + gap + extra
    assert d[2] > 0 and r == pytest.approx(0.04 + tol.PLANNING_MARGIN + tol.RETRACT_MIN_CLEAR)
    # and the other way the reverse: the socket slides off the peg along the peg's axis
    dirs_b = insertion_directions(peg.pieces, sock.pieces, inverse(REL_PEG))
    Db = np.array([d for d, _, _ in dirs_b])
    assert len(Db) >= 2 and np.arccos(np.abs(Db[:, 2])).max() < AXIS_TOL
    # a slightly tilted one rubs the hole's wall within a few mm
    tilt = np.array([math.sin(0.1), 0.0, math.cos(0.1)])
    deep, _ = _sweep_check(sock.pieces, peg.pieces, REL_PEG, tilt, 0.05, stop_deep=True)
    assert deep > tol.SWEEP_CONTACT_TOL
    res = insertion_directions(sock.pieces, peg.pieces, REL_PEG, extra_directions=[tilt])
    assert not [d for d, _, _ in res if d @ tilt > 0.999]


# ---------------------------------------------------------------------- triples


def _base_frame_direction(c) -> np.ndarray:
    return c.base_pose[:3, :3].T @ c.direction


def test_l_block_placements_needing_a_lift_from_below_have_no_top_down_triple():
    L = part("l_block")
    # the L upside down (resting on its vertical leg's top face; not stable, but a valid
    # pose to ask about): the block hangs under the horizontal leg and could only be
    # inserted from below, through the table
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])
    flip[2, 3] = 0.08
    P = np.concatenate([L.placements.part_in_table, flip[None]])
    pl = SimpleNamespace(part_in_table=P, margin=np.r_[L.placements.margin, 0.0])
    clear = grasps_clearing_table(pl, L.grasps, gripper())
    rows = rows_for("l_block", "block", REL_L, placements_a=pl, clear_a=clear)
    cands = [c for c in rows.candidates if c.base == "A"]
    flipped = [c for c in cands if c.placement_idx == len(P) - 1]
    assert not [c for c in flipped if c.status == "ok" and c.direction[2] > 0.5]
    # hanging under the horizontal leg, the block would fall: gravity refuses it first
    assert [c.reason for c in flipped] == [
        "gravity: block would fall: moved 3 mm down it meets neither the table nor l_block "
        "(it would drop 19.5 mm)"
    ]
    # slanted placement: the block would be under the table
    slanted = int(np.flatnonzero(np.isclose(L.placements.normal[:, 0], math.sqrt(0.5)))[0])
    sl = [c for c in cands if c.placement_idx == slanted]
    assert len(sl) == 1 and sl[0].status == "rejected" and "mm below the table" in sl[0].reason
    # every accepted triple leaves away from both legs, in the L's frame
    for c in cands:
        if c.status == "ok":
            d = _base_frame_direction(c)
            assert d[0] >= -0.02 and d[2] >= -0.02, (c.placement_idx, d)


def test_l_block_rows_upright_is_top_down_and_counts():
    rows = l_rows()
    ok = [c for c in rows.candidates if c.status == "ok"]
    assert ok, [c.reason for c in rows.candidates]
    assert rows.penetration == 0.0
    upright = int(np.flatnonzero(part("l_block").placements.normal[:, 2] < -0.99)[0])
    first = [c for c in rows.candidates if c.base == "A" and c.placement_idx == upright][0]
    assert first.status == "ok"
    np.testing.assert_allclose(first.direction, [0.0, 0.0, 1.0], atol=1e-12)
    # accepted first by score, then the rejected ones, each with a reason
    st = [c.status for c in rows.candidates]
    assert st == sorted(st, key=lambda s: s != "ok")
    assert all(a.score >= b.score for a, b in zip(ok, ok[1:], strict=False))
    assert all(c.reason for c in rows.candidates if c.status != "ok")
    assert all(not c.reason for c in ok)


def test_peg_socket_triples_only_where_the_hole_is_open():
    rows = peg_rows()
    sock = part("socket")
    ok = [c for c in rows.candidates if c.status == "ok"]
    assert ok
    for c in ok:
        d = _base_frame_direction(c)
        assert np.arccos(abs(d[2])) < AXIS_TOL  # along the hole's (= the peg's) axis
        assert c.retract_distance >= tol.RETRACT_DISTANCE
        # never into the table: the other part's lowest point at both ends of the path
        other = part("peg" if c.base == "A" else "socket").part.vertices
        for T in (c.assembled_pose, c.retracted_pose):
            assert _tf(other, T)[:, 2].min() >= -tol.ASSEMBLY_TABLE_TOL
        np.testing.assert_allclose(
            c.retracted_pose[:3, 3] - c.assembled_pose[:3, 3], c.retract_distance * c.direction
        )
        np.testing.assert_allclose(c.retracted_pose[:3, :3], c.assembled_pose[:3, :3])
    # the socket upside down: the hole's open end is on the table, the peg would be under it
    down = int(np.flatnonzero(sock.placements.normal[:, 2] > 0.99)[0])
    c = [c for c in rows.candidates if c.base == "A" and c.placement_idx == down]
    assert len(c) == 1 and c[0].status == "rejected"
    assert "peg would be 60.0 mm below the table" in c[0].reason
    # upright socket: straight down into the hole, and it is the best candidate of all
    up = int(np.flatnonzero(sock.placements.normal[:, 2] < -0.99)[0])
    best = rows.candidates[0]
    assert (best.base, best.placement_idx) == ("A", up)
    np.testing.assert_allclose(best.direction, [0.0, 0.0, 1.0], atol=1e-12)
    # peg as base: the socket fits around the peg only when the peg stands on its head
    for c in rows.candidates:
        if c.base == "B" and c.status == "ok":
            assert c.direction[2] > 0.99
    assert any(c.base == "B" and c.status == "ok" for c in rows.candidates)
    # the socket on its side: the peg would lie in the hole sticking 60 mm out of it, its
    # centre of mass past the socket's edge: it would tip out (gravity), 4 placements
    side = [c for c in rows.candidates if c.base == "A" and "peg would tip" in c.reason]
    assert len(side) == 4 and not [c for c in ok if c.base == "A" and c.placement_idx != up]


def _check_grasps_independently(c, other_name, base_pieces, n_check=6):
    """python-fcl + plain vertices: the sampled grasps of a triple really are valid."""
    g = part(other_name).grasps
    obstacles = [_fcl_convex(_tf(v, c.base_pose)) for v, _ in base_pieces]
    pick = c.other_grasps[np.linspace(0, len(c.other_grasps) - 1, n_check).round().astype(int)]
    for i in np.unique(pick):
        w = float(g.width[i])
        f_open = float(open_finger(np.array([w]), gripper(), g.clearance[i])[0])
        f_closed = w / 2.0 + tol.GRASP_CLOSED_EPS
        assert f_open <= gripper().max_finger + 1e-12
        for s in np.linspace(0.0, c.retract_distance, 6):  # both ends and along the path
            H = c.assembled_pose @ g.hand_in_part[i]
            H[:3, 3] += s * c.direction
            states = [f_closed] + ([f_open] if s in (0.0, c.retract_distance) else [])
            for f in states:
                assert not fcl_hand_hits(H, f, obstacles), (c.base, c.placement_idx, i, s, f)
                assert hand_lowest(H, f) >= tol.TABLE_CLEARANCE - 1e-9


@pytest.mark.parametrize("pair", ["l_block", "socket"])
def test_accepted_triples_have_really_collision_free_grasps(pair):
    rows = l_rows() if pair == "l_block" else peg_rows()
    names = ("l_block", "block") if pair == "l_block" else ("socket", "peg")
    ok = [c for c in rows.candidates if c.status == "ok"]
    for c in ok:
        assert len(c.other_grasps) >= 1 and len(c.base_grasps) >= 1
        base, other = names if c.base == "A" else names[::-1]
        assert np.array_equal(c.base_grasps, part(base).clear[c.placement_idx])
        assert (np.diff(c.other_grasps) > 0).all()
    for c in ok[:4]:
        base, other = names if c.base == "A" else names[::-1]
        _check_grasps_independently(c, other, part(base).pieces)


def test_rejected_grasps_do_collide_in_an_independent_check():
    """The other direction: grasps of the peg left out of the upright-socket triple fail."""
    rows = peg_rows()
    c = rows.candidates[0]
    g = part("peg").grasps
    obstacles = [_fcl_convex(_tf(v, c.base_pose)) for v, _ in part("socket").pieces]
    out = np.setdiff1d(np.arange(len(g)), c.other_grasps)
    assert len(out) > 0
    for i in out[np.linspace(0, len(out) - 1, 8).round().astype(int)]:
        w = float(g.width[i])
        f_open = float(open_finger(np.array([w]), gripper(), g.clearance[i])[0])
        bad = False
        for s in np.linspace(0.0, c.retract_distance, 12):
            H = c.assembled_pose @ g.hand_in_part[i]
            H[:3, 3] += s * c.direction
            fs = [w / 2.0 + tol.GRASP_CLOSED_EPS]
            if s in (0.0, c.retract_distance):
                fs.append(f_open)
            for f in fs:
                bad |= hand_lowest(H, f) < tol.TABLE_CLEARANCE or fcl_hand_hits(H, f, obstacles)
        assert bad, i


def test_rows_are_deterministic_and_keyed():
    a, b = peg_rows(), rows_for("socket", "peg", REL_PEG)
    assert a.key == b.key and len(a.candidates) == len(b.candidates)
    for x, y in zip(a.candidates, b.candidates, strict=True):
        for f in ("base", "placement_idx", "status", "reason", "retract_distance", "score"):
            assert getattr(x, f) == getattr(y, f)
        for f in ("direction", "base_pose", "assembled_pose", "retracted_pose"):
            np.testing.assert_array_equal(getattr(x, f), getattr(y, f))
        np.testing.assert_array_equal(x.other_grasps, y.other_grasps)
        np.testing.assert_array_equal(x.base_grasps, y.base_grasps)
    sock, peg = part("socket").part, part("peg").part
    p = AssemblyParams()
    k = assembly_key(sock.geometry_sha256, peg.geometry_sha256, REL_PEG, p, gripper().digest())
    assert k == a.key
    assert k == assembly_key(
        sock.geometry_sha256, peg.geometry_sha256, REL_PEG + 1e-12, p, gripper().digest()
    )
    assert k != assembly_key(
        sock.geometry_sha256, peg.geometry_sha256, _pose([0, 0, 0.011]), p, gripper().digest()
    )
    assert k != assembly_key(
        sock.geometry_sha256, peg.geometry_sha256, REL_PEG, AssemblyParams(max_directions=2),
        gripper().digest(),
    )  # fmt: skip


def test_inconsistent_inputs_are_build_errors():
    L = part("l_block")
    with pytest.raises(BuildError, match="table-clearing grasp lists"):
        rows_for("l_block", "block", REL_L, clear_a=L.clear[:-1])
    with pytest.raises(BuildError):
        AssemblyParams(max_directions=0)
