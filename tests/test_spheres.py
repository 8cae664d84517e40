"""planner.world.spheres: the robots' sphere models contain the geometry coal checks."""

from __future__ import annotations

import json

import coal
import numpy as np
import pytest

from planner.robot.arm import Robot
from planner.robot.robots import robot_names, robot_spec
from planner.world.geometry import link_convex
from planner.world.spheres import (
    cover,
    digest,
    hull_points,
    object_spheres,
    robot_inner_spheres,
    robot_spheres,
    sphere_path,
)


@pytest.fixture(scope="module", params=robot_names())
def robot(request):
    return Robot(robot_spec(request.param))


def _inside(P: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(n,) bool: points P (n, 3) inside the union of spheres (c (k, 3), r (k,))."""
    return (np.linalg.norm(P[:, None, :] - c[None], axis=2) <= r[None]).any(axis=1)


def _solid_samples(V: np.ndarray, rng, n: int) -> np.ndarray:
    """Points of the convex hull of V: random convex combinations (interior) and points
    on segments between hull vertices pushed to the surface's neighbourhood."""
    W = rng.dirichlet(np.full(len(V), 0.05), size=n)  # sparse weights: near the surface
    E = rng.integers(0, len(V), size=(n, 2))
    t = rng.random((n, 1))
    return np.vstack([W @ V, V[E[:, 0]] * t + V[E[:, 1]] * (1 - t)])


def _geometry(g) -> coal.CollisionGeometry:
    return link_convex(g.geometry) if isinstance(g.geometry, coal.BVHModelBase) else g.geometry


def test_stored_spheres_are_for_these_meshes(robot):
    """The shipped data file covers every collision object of the robot (arm and gripper
    links) for the hull the world checks (its digest): the loader uses it, not a cover."""
    doc = json.loads(sphere_path(robot).read_text())
    objs = doc["objects"]
    names = [g.name for g in robot.full_collision_model.geometryObjects]
    assert sorted(objs) == sorted(names)
    for g in robot.full_collision_model.geometryObjects:
        assert objs[g.name]["digest"] == digest(hull_points(g.geometry)), g.name
    owners = {
        robot.full_model.frames[g.parentFrame].name
        for g in robot.full_collision_model.geometryObjects
    }
    assert set(robot.hand_links) & owners  # the gripper's links are among them


def test_spheres_contain_each_link_and_gripper_hull(robot):
    """Every hull vertex and solid sample of each collision object lies in its spheres,
    and coal puts every sampled point outside the spheres outside the geometry."""
    rng = np.random.default_rng(3)
    spheres = robot_spheres(robot)
    req = coal.DistanceRequest()
    probe = coal.Sphere(1e-7)
    outside_checked = 0
    for g in robot.full_collision_model.geometryObjects:
        c, r = spheres[g.name]
        V = hull_points(g.geometry)
        assert _inside(V, c, r).all(), g.name
        assert _inside(_solid_samples(V, rng, 2000), c, r).all(), g.name
        # points around the object that are outside every sphere: coal says apart
        lo, hi = (c - r[:, None]).min(axis=0), (c + r[:, None]).max(axis=0)
        P = rng.uniform(lo, hi, size=(3000, 3))
        P = P[~_inside(P, c, r)][:300]
        geom = _geometry(g)
        I = coal.Transform3s()
        for p in P:
            d = coal.distance(
                geom, I, probe, coal.Transform3s(np.eye(3), p), req, coal.DistanceResult()
            )
            assert d > 0.0, (g.name, p)
        outside_checked += len(P)
    assert outside_checked > 1000  # the coal test did test something


def test_inner_spheres_lie_inside_each_hull(robot):
    """Every stored inner sphere is inside its object's geometry: coal puts points on its
    surface (slightly inside it) in the geometry, and most links have some."""
    rng = np.random.default_rng(4)
    inner = robot_inner_spheres(robot)
    probe = coal.Sphere(1e-7)
    req = coal.CollisionRequest()
    checked, with_inner = 0, 0
    for g in robot.full_collision_model.geometryObjects:
        c, r = inner[g.name]
        with_inner += len(r) > 0
        geom = _geometry(g)
        I = coal.Transform3s()
        for ci, ri in zip(c, r, strict=True):
            u = rng.normal(size=(40, 3))
            P = ci + (ri * (1 - 1e-6)) * u / np.linalg.norm(u, axis=1, keepdims=True)
            for p in P:
                res = coal.CollisionResult()
                coal.collide(geom, I, probe, coal.Transform3s(np.eye(3), p), req, res)
                assert res.isCollision(), (g.name, ci, ri, p)
            checked += len(P)
    assert checked > 1000 and with_inner >= 9


def test_cover_contains_random_polytopes():
    """The cover's proof on generated convex solids: vertices and solid samples inside,
    deterministic (the same spheres twice)."""
    rng = np.random.default_rng(8)
    for _ in range(3):
        V = rng.normal(size=(30, 3)) * rng.uniform(0.005, 0.03, size=3)
        c, r = cover(V, grid=0.003, bulge_max=0.004, k_max=4)
        c2, r2 = cover(V, grid=0.003, bulge_max=0.004, k_max=4)
        assert np.array_equal(c, c2) and np.array_equal(r, r2)
        assert _inside(V, c, r).all()
        assert _inside(_solid_samples(V, rng, 3000), c, r).all()


def test_a_shape_without_a_hull_gets_its_bounding_sphere():
    """A URDF primitive the cover does not take (a cylinder): coal's bounding sphere,
    which contains it."""
    cyl = coal.Cylinder(0.03, 0.2)
    c, r = object_spheres(cyl)
    rng = np.random.default_rng(2)
    a = rng.uniform(0, 2 * np.pi, 500)
    P = np.stack([0.03 * np.cos(a), 0.03 * np.sin(a), rng.uniform(-0.1, 0.1, 500)], axis=1)
    assert len(r) == 1 and _inside(P, c, r).all()
