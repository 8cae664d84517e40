"""The build's exact fast paths give the old computation's answers (issue 21 item 6).

Each fast path is compared with the straightforward computation it replaces, on random
convex pieces and random poses: the near-convex query, the gravity drop with box pruning,
and the sweep's second base choice taken as the mirror of the first.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspdb.geometry import sweep
from graspdb.geometry.surface_distance import Surface, all_within
from graspdb.offers.gravity import drop_distances
from graspdb.transforms import inverse, transform_points

ROOT = Path(__file__).resolve().parents[1]


def _piece(rng, n=30, scale=0.02, center=None):
    v = rng.normal(size=(n, 3)) * scale * rng.uniform(0.3, 1.0, 3)
    v = v + (rng.uniform(-0.03, 0.03, 3) if center is None else center)
    h = ConvexHull(v)
    return np.ascontiguousarray(v[h.vertices]), h


def _pose(rng):
    q = rng.normal(size=4)
    R = trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))
    R[:3, 3] = rng.uniform(-0.02, 0.02, 3)
    return R


@pytest.mark.parametrize("seed", range(6))
def test_all_within_matches_exact_distances(seed):
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    tris = mesh.triangles
    pts = rng.normal(size=(400, 3))
    pts = pts / np.linalg.norm(pts, axis=1, keepdims=True) * rng.uniform(0.0195, 0.0205, (400, 1))
    d = Surface(tris).distance(pts)[0]
    for eps in np.quantile(d, [0.2, 0.5, 0.99, 1.0]).tolist() + [d.max() * 1.01, 1e-7]:
        assert all_within(tris, pts, eps, chunk=64) == bool(d.max() <= eps)
        # the points that are within: always true
        assert all_within(tris, pts[d <= eps], eps, chunk=64)


@pytest.mark.parametrize("seed", range(6))
def test_drop_with_boxes_matches_without(seed):
    rng = np.random.default_rng(seed)
    eqs, boxes = [], []
    for _ in range(5):
        v, h = _piece(rng)
        eqs.append(h.equations)
        boxes.append((v.min(axis=0), v.max(axis=0)))
    pts = rng.uniform(-0.06, 0.06, (3000, 3))
    a = drop_distances(pts, eqs, -0.05)
    b = drop_distances(pts, eqs, -0.05, boxes)
    assert np.array_equal(a, b)
    assert np.isfinite(a).all() and (a < a.max()).any()  # some points do meet a piece


@pytest.mark.parametrize("seed", range(5))
def test_mirrored_side_matches_a_fresh_sweep(seed):
    rng = np.random.default_rng(seed)
    A = [(_piece(rng, scale=0.015)[0], None) for _ in range(3)]
    B = [(_piece(rng, scale=0.015)[0], None) for _ in range(2)]
    T = _pose(rng)
    T_inv = inverse(T)
    D = sweep.sphere_directions(40)
    results = {}
    for order in ((0, 1), (1, 0)):  # either side first: the same bits (no history)
        sweep._LAST.clear()
        for side in order:
            args = (A, B, T) if side == 0 else (B, A, T_inv)
            results[order, side] = sweep.pair_sweep(*args, D)
    for side in (0, 1):
        for x, y in zip(results[(0, 1), side], results[(1, 0), side], strict=True):
            assert np.array_equal(x, y)
    # one of the two sides is the mirror of the other's hulls: it agrees with hulls of its own
    for args in ((A, B, T), (B, A, T_inv)):
        sweep._LAST.clear()
        polys = sweep._polytopes(*args)
        fresh = sweep._direct(*args)
        for p, f in zip(polys, fresh, strict=True):
            for shift in (-1e-4, 5e-3):
                x = sweep._ray_intervals(p.normals, p.offsets + shift, D)
                y = sweep._ray_intervals(f.normals, f.offsets + shift, D)
                assert np.allclose(x, y, rtol=1e-9, atol=1e-12)
            assert p.depth0 == pytest.approx(f.depth0, abs=1e-12)
    hit = results[(0, 1), 0][0]
    assert np.isfinite(hit).any() or np.isfinite(results[(0, 1), 0][1]).any()
    sweep._LAST.clear()


@pytest.mark.parametrize("seed", range(5))
def test_deduplicated_planes_give_the_same_polytope(seed):
    rng = np.random.default_rng(seed)
    box = trimesh.creation.box(extents=rng.uniform(0.01, 0.03, 3)).vertices  # coplanar facets
    v, _ = _piece(rng, scale=0.01)
    T = _pose(rng)
    (p,) = sweep._direct([(box, None)], [(v, None)], T)
    diff = (box[:, None] - transform_points(v, T)[None]).reshape(-1, 3)
    eq = ConvexHull(diff).equations
    D = sweep.sphere_directions(64)
    for shift in (-1e-4, 0.0, 5e-3):
        old = sweep._ray_intervals(eq[:, :3], -eq[:, 3] + shift, D)
        new = sweep._ray_intervals(p.normals, p.offsets + shift, D)
        # the planes come from the Gauss maps (graspdb.geometry.minkowski), not Qhull: the same
        # polytope up to rounding
        assert np.allclose(old[0], new[0], rtol=0, atol=1e-9)
        assert np.allclose(old[1], new[1], rtol=0, atol=1e-9)
    sweep._LAST.clear()


def _old_near_convex(piece: trimesh.Trimesh) -> bool:
    """decompose._near_convex before the fast path: exact distances of all hull samples."""
    from graspdb import tolerances as tol
    from graspdb.geometry.decompose import _hull_samples

    hull = piece.convex_hull
    if hull.volume - abs(piece.volume) <= 1e-15:
        return True
    near = tol.DECOMPOSE_NEAR_CONVEX
    n_, d_ = hull.face_normals, np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])
    if (d_[None, :] - piece.vertices @ n_.T).min(axis=1).max() > near:
        return False
    return bool(Surface(piece.triangles).distance(_hull_samples(hull))[0].max() <= near)


@pytest.mark.parametrize("seed", range(4))
def test_near_convex_matches_the_exact_distances(seed):
    from graspdb.geometry.decompose import _near_convex

    rng = np.random.default_rng(seed)
    answers = set()
    for depth in (1e-5, 4e-5, 6e-5, 2e-4, 2e-3):
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
        v = mesh.vertices.copy()
        # dent a few vertices inward: shallow dents stay near-convex, deep ones do not
        k = rng.choice(len(v), size=3, replace=False)
        v[k] *= 1 - depth / 0.02
        piece = trimesh.Trimesh(v, mesh.faces, process=False)
        new, old = _near_convex(piece), _old_near_convex(piece)
        assert new == old
        answers.add(new)
    assert answers == {True, False}  # both outcomes were exercised


def test_gravity_answers_are_remembered_by_their_inputs():
    """assembly._gravity's memo: the answer of the computation, for a pose or a part that
    differs in any input a different answer (a block on a plate stays, lifted it falls)."""
    from types import SimpleNamespace

    from graspdb.pairs import assembly

    def part(name, extents):
        m = trimesh.creation.box(extents=extents)
        m.apply_translation([0.0, 0.0, extents[2] / 2])
        return SimpleNamespace(
            name=name, vertices=m.vertices, faces=m.faces, com=m.center_mass, volume=m.volume
        )

    plate, block = part("plate", (0.06, 0.06, 0.02)), part("block", (0.03, 0.03, 0.02))
    side = assembly._Side(
        "A", plate, block, np.eye(4), None, [], None, [(plate.vertices, None)], []
    )
    on, above = np.eye(4), np.eye(4)
    on[2, 3], above[2, 3] = 0.02, 0.03
    assembly._GRAVITY.clear()
    answers = []
    for pose in (on, above, on.copy()):
        got = assembly._gravity(side, np.eye(4), pose, "block", "plate")
        assert got == assembly._gravity_of(side, np.eye(4), pose, "block", "plate")
        answers.append(got)
    assert answers[0] is None and answers[1] is not None and "fall" in answers[1]
    assert answers[2] is None and len(assembly._GRAVITY) == 2  # the copy was remembered
    assembly._GRAVITY.clear()


@pytest.mark.parametrize("seed", range(6))
def test_exit_only_intervals_match_the_full_ray_intervals(seed):
    # sweep._hits (the full interval only for planes the origin is outside of) against
    # sweep._ray_hits over all planes, bit for bit: polytopes around, at and off the
    # origin, with exact-zero offsets and planes parallel to some directions
    rng = np.random.default_rng(seed)
    v, _ = _piece(rng, n=40, center=rng.uniform(-0.01, 0.01, 3) * (seed % 3))
    h = ConvexHull(v)
    n, c = h.equations[:, :3], -h.equations[:, 3]
    D = sweep.sphere_directions(64)
    n = np.vstack([n, D[:3], -D[4:6]])  # planes parallel to some directions
    c = np.concatenate([c, [0.0, 0.01, -0.002, 0.0, 0.003]])
    c[:3] = 0.0  # the origin on a plane
    a = n @ D.T
    a_pos = np.where(a > sweep._PAR_EPS, a, 0.0)
    for shift in (-0.02, -1e-4, 0.0, 5e-3):
        cs = c + shift
        want = sweep._ray_hits(
            a, cs, a > sweep._PAR_EPS, a < -sweep._PAR_EPS, np.abs(a) <= sweep._PAR_EPS
        )
        got = sweep._hits(a, a_pos, cs)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


@pytest.mark.parametrize("given", [None, "2"])
def test_the_command_uses_one_blas_thread_unless_told(given):
    # cli sets OPENBLAS_NUM_THREADS before numpy loads, and leaves a user's value alone
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given:
        env["OPENBLAS_NUM_THREADS"] = given
    code = "import cli, os, sys; print(os.environ['OPENBLAS_NUM_THREADS'], 'numpy' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == [given or "1", "False"]
