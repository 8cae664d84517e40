"""The part build's exact fast paths give the straightforward computation's answers
(issue 21 item 6): each is compared with the computation it replaces, on random inputs
and on the shapes that made the old one slow (a CAD disc tessellated into slivers)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from assets.parts.make_parts import make_parts
from graspdb.geometry.convex import box_corners
from graspdb.geometry.piece_error import _below_edge, _largest_outside
from graspdb.geometry.surface_distance import Surface, all_within, inside, medial_samples
from graspdb.grippers.hand import _moved_box
from graspdb.offers import mesh_rays, placements

pytestmark = pytest.mark.slow  # real part builds


def _fan(rng, n=120, radius=0.008):
    """A CAD disc: n slivers from one rim vertex to the others (10 mm by 0.2 mm)."""
    a = np.sort(rng.uniform(0, 2 * np.pi, n + 2))
    rim = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    return np.stack([np.repeat(rim[:1], n, axis=0), rim[1:-1], rim[2:]], axis=1)


@pytest.mark.parametrize("seed", range(8))
def test_all_within_matches_exact_distances_on_slivers_and_soups(seed):
    rng = np.random.default_rng(seed)
    fan = _fan(rng)
    soup = rng.uniform(-0.01, 0.01, (40, 3, 3))
    soup[::3, 1] = soup[::3, 0] + rng.normal(size=(len(soup[::3]), 3)) * 1e-4  # slivers
    for tris in (fan, soup, np.vstack([fan, soup])):
        # points on the triangles, and near them, and far
        k = rng.integers(0, len(tris), 600)
        uv = rng.random((600, 2))
        uv[uv.sum(axis=1) > 1] = 1 - uv[uv.sum(axis=1) > 1]
        t = tris[k]
        pts = t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])
        pts += rng.normal(size=pts.shape) * rng.choice([0.0, 1e-5, 1e-3], (600, 1))
        d = Surface(tris).distance(pts)[0]
        for eps in np.quantile(d, [0.0, 0.5, 0.9, 1.0]).tolist() + [5e-5, 1e-7]:
            assert all_within(tris, pts, eps, chunk=97) == bool(d.max() <= eps)
            assert all_within(tris, pts[d <= eps], eps)


def test_medial_samples_lie_on_their_triangles():
    rng = np.random.default_rng(0)
    tris = np.vstack([_fan(rng), rng.uniform(-0.01, 0.01, (30, 3, 3))])
    pts, owner = medial_samples(tris, 5e-4)
    # each sample is on its own triangle: its distance to that triangle is 0
    for i in rng.choice(len(pts), 200, replace=False):
        assert Surface(tris[owner[i]][None]).distance(pts[i][None])[0][0] < 1e-10
    assert set(owner.tolist()) == set(range(len(tris)))


def _all_pairs_hits(triangles, origins, dirs, t_hi):
    """Moeller-Trumbore on every (ray, face) pair: what _ray_hits computed before."""
    v0 = triangles[:, 0]
    e1, e2 = triangles[:, 1] - v0, triangles[:, 2] - v0
    det_eps = 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    d = dirs[:, None, :]
    p = np.cross(d, e2[None])
    det = np.einsum("fi,cfi->cf", e1, p)
    ok = np.abs(det) > det_eps[None]
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    sv = origins[:, None, :] - v0[None]
    u = np.einsum("cfi,cfi->cf", sv, p) * inv
    q = np.cross(sv, e1[None])
    v = np.einsum("ci,cfi->cf", dirs, q) * inv
    t = np.einsum("fi,cfi->cf", e2, q) * inv
    eps = mesh_rays._BARY_EPS
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1.0 + eps)
    hit &= (t > mesh_rays._SELF_HIT) & (t <= t_hi + 1e-9)
    r, f = np.nonzero(hit)
    return r, f, t[r, f]


@pytest.mark.parametrize("seed", range(6))
def test_ray_hits_match_every_pair_tested(seed):
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.annulus(0.004, 0.009, 0.01, sections=int(rng.integers(16, 90)))
    tris = np.vstack([mesh.triangles, _fan(rng) + [0, 0, 0.005]])
    if seed % 2:
        tris = np.vstack([tris, rng.uniform(-0.01, 0.01, (50, 3, 3))])
    pts, face = mesh_rays.sample_surface(mesh, 300, rng)
    dirs = -mesh.face_normals[face]
    # and lines through vertices and along edges' directions: the slack's cases
    corner = mesh.vertices[rng.integers(0, len(mesh.vertices), 40)]
    aim = rng.normal(size=(40, 3))
    aim /= np.linalg.norm(aim, axis=1, keepdims=True)
    pts, dirs = np.vstack([pts, corner - 0.01 * aim]), np.vstack([dirs, aim])
    got = mesh_rays._ray_hits(tris, pts, dirs, 0.03)
    want = _all_pairs_hits(tris, pts, dirs, 0.03)
    assert len(want[0]) > 100
    for g, w in zip(got, want, strict=True):
        assert np.array_equal(g, w)


def _notched(rng):
    """A block with a bore and a notch: convex and reflex edges, float-noisy vertices."""
    block = trimesh.creation.box((0.03, 0.02, 0.015))
    bore = trimesh.creation.cylinder(0.004, 0.03, sections=int(rng.integers(12, 60)))
    notch = trimesh.creation.box((0.01, 0.03, 0.01))
    notch.apply_translation([0.015, 0.0, 0.0075])
    return block.difference(bore).difference(notch)


@pytest.mark.parametrize("seed", range(4))
def test_below_edge_points_are_inside_by_winding_number(seed):
    rng = np.random.default_rng(seed)
    mesh = _notched(rng)
    e = mesh.vertices[mesh.edges_unique]
    t = rng.random((4000, 1))
    pts = e[rng.integers(0, len(e), 4000)]
    pts = pts[:, 0] + t * (pts[:, 1] - pts[:, 0]) + rng.normal(size=(4000, 3)) * 1e-3
    d, tri = Surface(mesh.triangles).distance(pts)
    tris = mesh.triangles[tri]
    c = trimesh.triangles.closest_point(tris, pts)
    bary = trimesh.triangles.points_to_barycentric(tris, c)
    below = _below_edge(mesh, pts, c, tri, bary, d)
    assert below.sum() > 50
    assert inside(mesh.vertices, mesh.faces, pts[below]).all()


@pytest.mark.parametrize("seed", range(4))
def test_largest_outside_matches_the_winding_number_of_every_point(seed):
    rng = np.random.default_rng(seed)
    mesh = _notched(rng)
    hull = mesh.convex_hull
    pts = np.vstack(
        [
            trimesh.sample.sample_surface(hull, 800, seed=seed)[0],
            trimesh.sample.sample_surface(mesh, 800, seed=seed)[0]
            + rng.normal(size=(800, 3)) * 1e-4,
        ]
    )
    d = Surface(mesh.triangles).distance(pts)[0]
    out = ~inside(mesh.vertices, mesh.faces, pts)
    want = float(np.where(d > 1e-12, d, 0.0)[out].max(initial=0.0))
    assert _largest_outside(mesh, pts) == pytest.approx(want, rel=0, abs=1e-15)


def test_narrow_facets_pruned_give_the_same_placements(monkeypatch):
    from bench.cad_pair import plug, socket

    shapes = [plug(segments=60), socket(segments=60), *make_parts().values()]
    for mesh in shapes:
        com = mesh.center_mass
        got = placements._stable_placements(mesh, mesh.vertices, com, 0.003)
        with monkeypatch.context() as m:
            m.setattr(placements, "_wide_enough", lambda HV, n, mm: np.ones(len(n), bool))
            want = placements._stable_placements(mesh, mesh.vertices, com, 0.003)
        for field in ("part_in_table", "margin", "normal", "probability", "area"):
            assert np.array_equal(getattr(got, field), getattr(want, field))
    assert not placements._wide_enough(
        plug(segments=60).convex_hull.vertices, [np.array([1.0, 0.0, 0.0])], 0.003
    ).any()


@pytest.mark.parametrize("seed", range(4))
def test_moved_box_is_the_bounds_of_the_moved_corners(seed):
    rng = np.random.default_rng(seed)
    n, b = 200, 7
    lo = rng.uniform(-0.05, 0.05, (n, b, 3))
    hi = lo + rng.uniform(0.0, 0.03, (n, b, 3))
    q = rng.normal(size=(n, 4))
    R = np.array(
        [trimesh.transformations.quaternion_matrix(x / np.linalg.norm(x))[:3, :3] for x in q]
    )
    got_lo, got_hi = _moved_box(lo, hi, R)
    corners = box_corners(lo.reshape(-1, 3), hi.reshape(-1, 3)).reshape(n, b * 8, 3)
    # the corners moved with the products summed in order: the same numbers, bit for bit
    moved = np.einsum("nci,nik->nck", corners, R).reshape(n, b, 8, 3)
    assert np.array_equal(got_lo, moved.min(axis=2))
    assert np.array_equal(got_hi, moved.max(axis=2))
    # as the checker did (a matrix product: its own rounding, 1e-17 m here, far below
    # the 1e-9 m slack of the boxes' comparisons)
    moved = (corners @ R).reshape(n, b, 8, 3)
    assert np.abs(got_lo - moved.min(axis=2)).max() < 1e-15


def _scores_by_chunks(a, b, mid, normals, offsets):
    from graspdb.geometry.decompose import _line_scores_exact

    got = [
        _line_scores_exact(a, b, mid, normals[s : s + 512].T, offsets[s : s + 512])
        for s in range(0, len(normals), 512)
    ]
    return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])


@pytest.mark.parametrize("seed", range(3))
def test_line_scores_match_every_product(seed, monkeypatch):
    from bench.cad_pair import socket
    from graspdb.geometry import decompose

    rng = np.random.default_rng(seed)
    mesh = socket(segments=int(rng.integers(60, 120)))
    e, f = decompose.reflex_edges(mesh)
    p0, p1 = mesh.vertices[e[:, 0]], mesh.vertices[e[:, 1]]
    a, b, mid = p0, p1, (p0 + p1) / 2
    normals, offsets, _ = decompose._candidates(mesh, e, f, bool(seed % 2))
    # and planes whose offsets put end points at eps from them (the exact fallback's case)
    # or just inside or outside it
    k = rng.integers(0, len(normals), 600)
    eps = decompose.tol.DECOMPOSE_PLANE_TOL
    shift = rng.choice([eps, -eps, 0.999 * eps, 1.001 * eps, 0.5 * eps], 600)
    shifted = (normals[k], offsets[k] + shift)
    exact = []
    slow = decompose._line_scores_exact
    monkeypatch.setattr(decompose, "_line_scores_exact", lambda *x: exact.append(1) or slow(*x))
    for n_, d_, fallback in ((normals, offsets, False), (*shifted, True)):
        exact.clear()
        got = decompose._line_scores(a, b, mid, n_, d_)
        assert bool(exact) == fallback  # the fast path, then the exact one, are tested
        want = _scores_by_chunks(a, b, mid, n_, d_)
        assert (want[0] > 0).sum() > 100
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g, w)


def _rotations(rng, n, spread=None):
    """n random rotation matrices (n, 3, 3), from unit quaternions (spread: about this
    angle [rad] from the identity)."""
    q = rng.normal(size=(n, 4))
    if spread is not None:
        q[:, 0], q[:, 1:] = 1.0, q[:, 1:] * spread / 2
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


def _all_box_pairs(hc, poses, finger, use):
    """Both box tests on every (pose, hand piece, obstacle piece): what _candidates did."""
    pid = np.flatnonzero(use)
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    sy = finger[:, None] * hc._sides[None, pid]
    g = hc.margin + 1e-9
    olo, ohi = _moved_box(hc._obs_lo[None] - t[:, None, :], hc._obs_hi[None] - t[:, None, :], R)
    hlo = np.repeat(hc._hand_lo[None, pid], len(poses), axis=0)
    hhi = np.repeat(hc._hand_hi[None, pid], len(poses), axis=0)
    hlo[:, :, 1] += sy
    hhi[:, :, 1] += sy
    near = np.all(
        (hlo[:, :, None, :] <= ohi[:, None] + g) & (olo[:, None] <= hhi[:, :, None, :] + g), axis=3
    )
    zero = np.zeros((len(poses), len(pid), 3))
    RT = R.transpose(0, 2, 1)
    plo, phi = _moved_box(hc._hand_lo[pid][None] + zero, hc._hand_hi[pid][None] + zero, RT)
    shift = sy[:, :, None] * R[:, None, :, 1]
    plo, phi = plo + t[:, None, :] + shift, phi + t[:, None, :] + shift
    return near, (plo, phi)


@pytest.mark.parametrize("seed", range(3))
def test_hand_candidates_match_both_box_tests_on_every_pair(seed):
    from graspdb.grippers.gripper import load_gripper
    from graspdb.grippers.hand import HandCollision

    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(30):  # tilted blocks and slabs around the origin
        box = trimesh.creation.box(rng.uniform(0.002, 0.03, 3))
        T = np.eye(4)
        T[:3, :3] = _rotations(rng, 1)[0]
        T[:3, 3] = rng.uniform(-0.04, 0.04, 3)
        obstacles.append((box.apply_transform(T).vertices, box.faces))
    n = 2000
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = _rotations(rng, n)
    poses[:, :3, 3] = rng.uniform(-0.06, 0.06, (n, 3)) - 0.07 * poses[:, :3, 2]
    finger = rng.uniform(0.0, 0.04, n)
    for margin, sweep in ((0.0, 0.0), (0.002, 0.01)):
        hc = HandCollision(load_gripper("panda_hand"), obstacles, margin=margin, sweep=sweep)
        for use in (np.ones(len(hc._sides), bool), hc._sides != 0):
            got = hc._candidates(poses, finger, use)
            near, (plo, phi) = _all_box_pairs(hc, poses, finger, use)
            g = margin + 1e-9
            near &= np.all(
                (plo[:, :, None, :] <= hc._obs_hi[None, None] + g)
                & (hc._obs_lo[None, None] <= phi[:, :, None, :] + g),
                axis=3,
            )
            want = np.argwhere(near)
            want[:, 1] = np.flatnonzero(use)[want[:, 1]]
            assert len(want) > 100
            assert np.array_equal(got, want)


def _dominated_all_tests(found, pad, q_cand, levels, T, pad_t, q):
    """_dominated with every test on every pair the tree gives: what it computed before."""
    import math

    from scipy.spatial import cKDTree

    from graspdb.offers import grasps

    idx = np.concatenate([f[0] for f in found])
    F = np.concatenate([f[1] for f in found])
    lv = levels[np.concatenate([f[3] for f in found])]
    fq = q_cand[idx] * (1.0 - grasps.GRASP_DEPTH_WEIGHT * lv)
    fc = F[:, :3, 3] + np.einsum("nij,nj->ni", F[:, :3, :3], pad[idx])
    cc = T[:, :3, 3] + np.einsum("nij,nj->ni", T[:, :3, :3], pad_t)
    hits = cKDTree(grasps._embed(fc, F[:, :3, :3]), balanced_tree=False).sparse_distance_matrix(
        cKDTree(grasps._embed(cc, T[:, :3, :3]), balanced_tree=False),
        math.sqrt(2.0) * (1 + 1e-9),
        output_type="ndarray",
    )
    i, j = hits["i"].astype(np.int64), hits["j"].astype(np.int64)
    near = np.einsum("ki,ki->k", fc[i] - cc[j], fc[i] - cc[j]) < grasps.GRASP_DEDUP_POS**2
    tr = np.einsum("kab,kab->k", F[i, :3, :3], T[j, :3, :3])
    near &= ((tr - 1.0) / 2.0 > math.cos(grasps.GRASP_DEDUP_ANG)) & (fq[i] >= q[j])
    out = np.zeros(len(T), dtype=bool)
    out[j[near]] = True
    return out


@pytest.mark.parametrize("seed", range(4))
def test_dominated_matches_every_test_on_every_pair(seed):
    from graspdb.offers.grasps import _dominated

    rng = np.random.default_rng(seed)
    bases = _rotations(rng, 6)

    def hands(n):
        # few orientations, jittered: many pairs near the angle and position bounds
        T = np.tile(np.eye(4), (n, 1, 1))
        base = bases[rng.integers(0, 6, n)]
        T[:, :3, :3] = base @ _rotations(rng, n, spread=0.05)
        T[:, :3, 3] = rng.uniform(-0.003, 0.003, (n, 3))
        return T

    N, levels = 400, np.array([0.0, 0.01, 0.02])
    pad, q_cand = rng.uniform(-0.002, 0.002, (N, 3)), rng.random(N)
    found = [(rng.integers(0, N, 150), hands(150), None, np.full(150, lv)) for lv in (1, 2)]
    T, pad_t, q = hands(500), rng.uniform(-0.002, 0.002, (500, 3)), rng.random(500)
    got = _dominated(found, pad, q_cand, levels, T, pad_t, q)
    want = _dominated_all_tests(found, pad, q_cand, levels, T, pad_t, q)
    assert 20 < want.sum() < 480
    assert np.array_equal(got, want)


def _every_pair_collides(hc, poses, finger, use) -> tuple[np.ndarray, int]:
    """((n,) whether any candidate (pose, hand piece, obstacle piece) collides, every pair
    tested by coal in candidate order: what ``collides`` computed before it tried the
    pairs that hit most often first; and how many GJK calls that took)."""
    import coal

    out = np.zeros(len(poses), dtype=bool)
    calls = 0  # the GJK calls of stopping at each pose's first hit, in candidate order
    tf_obs, tf_side = coal.Transform3s(), coal.Transform3s()
    for k, i, j in hc._candidates(poses, finger, use).tolist():
        T = poses[k]
        Rt = T[:3, :3].T
        tf_obs.setTransform(Rt, -Rt @ T[:3, 3])
        tf_side.setTranslation(np.array([0.0, hc._sides[i] * finger[k], 0.0]))
        res = coal.CollisionResult()
        calls += not out[k]
        out[k] |= bool(hc._fns[i][j](tf_side, tf_obs, hc._req, res))
    return out, calls


@pytest.mark.parametrize("seed", range(2))
def test_hand_collision_tries_the_most_hitting_pairs_first_with_the_same_answers(seed):
    from graspdb.grippers.gripper import load_gripper
    from graspdb.grippers.hand import HandCollision

    rng = np.random.default_rng(seed)
    obstacles = []
    for _ in range(12):  # tilted blocks around the origin, the hand among them
        box = trimesh.creation.box(rng.uniform(0.005, 0.03, 3))
        T = np.eye(4)
        T[:3, :3] = _rotations(rng, 1)[0]
        T[:3, 3] = rng.uniform(-0.03, 0.03, 3)
        obstacles.append((box.apply_transform(T).vertices, box.faces))
    n = 1500
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = _rotations(rng, n)
    poses[:, :3, 3] = rng.uniform(-0.05, 0.05, (n, 3)) - 0.07 * poses[:, :3, 2]
    finger = rng.uniform(0.0, 0.04, n)
    hc = HandCollision(load_gripper("panda_hand"), obstacles, sweep=0.005)
    use = np.ones(len(hc._sides), bool)
    want, in_order = _every_pair_collides(hc, poses, finger, use)
    assert 100 < want.sum() < n - 100
    for _ in range(2):  # the second time with the hit counts of the first
        calls = hc.gjk_calls
        assert np.array_equal(hc.collides(poses, finger), want)
    assert hc.gjk_calls - calls < in_order  # fewer GJK calls than in candidate order
