"""Conservative sphere models of the robot's collision geometry (arm links and gripper).

Every collision object of the robot's URDF (a link mesh, which the world checks as its
convex hull, or a box) gets a few spheres whose union CONTAINS the solid the world checks,
so a sphere model clear of something means the geometry is clear of it by at least as
much (planner/world/batch_check.py: the first pass of the batched check).

The cover (`cover`) is a deterministic greedy construction with a proof of containment:

1. the hull's solid is sampled by a cubic grid of spacing h, keeping every grid point
   within h sqrt(3)/2 = delta of the hull (by its facet planes: a superset);
2. every point x of the solid lies within delta of a kept grid point (the nearest corner
   of x's grid cell is within delta of x, so within delta of the hull, so kept);
3. the kept points are split among k centres, seeded by farthest-point sampling and
   moved by a few k-means steps, each cluster re-centred at its box's middle; a
   sphere's radius is its farthest point's distance plus delta, so it contains every
   hull point within delta of one of its points.

k grows from 1 until no sphere reaches farther than SPHERE_BULGE past the hull's facet
planes (or k = SPHERE_MAX).
tests/test_spheres.py checks the stored spheres against the geometry with coal.

Inner spheres (`inner`): spheres CONTAINED in the hull (each cover centre inside it, its
radius the distance to the nearest facet plane), so an inner sphere deep in an obstacle
proves the link collides (batch_check.py: a state in collision without coal).

The spheres are data: ``planner/robot/robot_data/spheres/NAME.json`` (`write_spheres`
makes it: ``python -m planner.world.spheres NAME``), keyed by collision object name, each
with a digest of the hull it covers; an object whose digest differs (another mesh) is
covered again when loaded, so stale data is never used.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import coal
import numpy as np

from graspdb.errors import PlanningError
from graspdb.tolerances import SPHERE_BULGE, SPHERE_GRID, SPHERE_INNER_MIN, SPHERE_MAX
from planner.robot.arm import Robot
from planner.world.geometry import link_convex

SPHERE_DIR = Path(__file__).resolve().parents[1] / "robot" / "robot_data" / "spheres"
_CHUNK = 65536  # grid points tested against the facets at once
_LLOYD = 8  # k-means steps per cover size


def hull_points(geom: coal.CollisionGeometry) -> np.ndarray:
    """(k, 3) vertices [m] of the convex solid the world checks for a robot geometry, in
    the geometry's own frame: a mesh's hull (as the world and the checker take it), a
    box's corners."""
    if isinstance(geom, coal.Box):
        h = np.asarray(geom.halfSide, dtype=np.float64)
        s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return s * h
    if isinstance(geom, coal.BVHModelBase):
        geom = link_convex(geom)
    if isinstance(geom, coal.ConvexBase):
        return np.asarray(geom.points(), dtype=np.float64)
    raise PlanningError(f"sphere model: no cover for a {type(geom).__name__} geometry")


def object_spheres(geom: coal.CollisionGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The cover of one robot geometry (centres (k, 3), radii (k,) [m], its frame): its
    hull's (`cover`), or for a shape without one (a URDF cylinder, sphere) the sphere
    coal puts around its bounding box."""
    try:
        return cover(hull_points(geom))
    except PlanningError:
        geom.computeLocalAABB()
        c = np.asarray(geom.aabb_center, dtype=np.float64).reshape(1, 3)
        return c, np.array([float(geom.aabb_radius)])


def _digest_of(geom: coal.CollisionGeometry) -> str:
    try:
        return digest(hull_points(geom))
    except PlanningError:
        return type(geom).__name__  # a bounding sphere: recomputed each load (cheap)


def digest(points: np.ndarray) -> str:
    """Short digest of the hull vertices a cover was made for."""
    return hashlib.sha256(np.ascontiguousarray(points, dtype=np.float64).tobytes()).hexdigest()[:16]


def cover(
    points: np.ndarray,
    grid: float = SPHERE_GRID,
    bulge_max: float = SPHERE_BULGE,
    k_max: int = SPHERE_MAX,
) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (k, 3) [m], radii (k,) [m]) whose union contains the convex hull
    of `points` (n, 3) [m] (see the module doc for the proof)."""
    # scipy only here: covering is offline (the data file); `graspdb plan` never imports it
    from scipy.spatial import ConvexHull

    V = np.asarray(points, dtype=np.float64)
    delta = grid * math.sqrt(3.0) / 2.0
    eq = ConvexHull(V).equations  # (f, 4): unit normal . x + offset <= 0 inside
    lo, hi = V.min(axis=0) - delta, V.max(axis=0) + delta
    axes = [lo[i] + grid * np.arange(math.ceil((hi[i] - lo[i]) / grid) + 1) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    keep = [
        G[i : i + _CHUNK][(G[i : i + _CHUNK] @ eq[:, :3].T + eq[:, 3]).max(axis=1) <= delta]
        for i in range(0, len(G), _CHUNK)
    ]
    P = np.vstack(keep)
    # farthest-point sampling from the point farthest from the centroid (deterministic)
    first = int(np.argmax(((P - P.mean(axis=0)) ** 2).sum(axis=1)))
    idx = [first]
    near = ((P - P[first]) ** 2).sum(axis=1)
    while True:
        C = P[idx]
        for _ in range(_LLOYD):  # k-means steps: compact clusters, smaller spheres
            lab = np.argmin(((P[:, None, :] - C[None, :, :]) ** 2).sum(axis=2), axis=1)
            C = np.array(
                [P[lab == c].mean(axis=0) if (lab == c).any() else C[c] for c in range(len(C))]
            )
        lab = np.argmin(((P[:, None, :] - C[None, :, :]) ** 2).sum(axis=2), axis=1)
        centres = np.empty((len(idx), 3))
        radii = np.empty(len(idx))
        for c in range(len(idx)):
            Pc = P[lab == c] if (lab == c).any() else C[c : c + 1]
            centres[c] = (Pc.min(axis=0) + Pc.max(axis=0)) / 2.0
            radii[c] = np.sqrt(((Pc - centres[c]) ** 2).sum(axis=1).max()) + delta
        # how far a sphere can reach past the facet planes: its centre's depth + radius
        bulge = radii + (centres @ eq[:, :3].T + eq[:, 3]).max(axis=1)
        if bulge.max() <= bulge_max or len(idx) >= k_max:
            return centres, radii
        nxt = int(np.argmax(near))
        idx.append(nxt)
        near = np.minimum(near, ((P - P[nxt]) ** 2).sum(axis=1))


def inner(points: np.ndarray, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spheres inside the convex hull of `points` (n, 3) [m]: at each of `centres`
    (k, 3) that lies inside it, the largest radius [m] that stays within every facet
    plane; (m, 3), (m,) with m <= k, those of radius at least SPHERE_INNER_MIN."""
    # scipy only here: offline, as `cover` (the data file)
    from scipy.spatial import ConvexHull

    eq = ConvexHull(np.asarray(points, dtype=np.float64)).equations
    C = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = -(C @ eq[:, :3].T + eq[:, 3]).max(axis=1)  # distance to the nearest facet plane
    keep = r >= SPHERE_INNER_MIN
    return C[keep], r[keep]


def sphere_path(robot: Robot) -> Path:
    return SPHERE_DIR / f"{robot.spec.name}.json"


def _params() -> dict:
    return dict(grid=SPHERE_GRID, bulge=SPHERE_BULGE, k_max=SPHERE_MAX)


def build_spheres(robot: Robot) -> dict[str, dict]:
    """Collision object name -> {digest, centres, radii, inner_centres, inner_radii} for
    every robot geometry (the covers as `robot_spheres` has them: stored ones reused)."""
    out = {}
    covers = robot_spheres(robot)
    for g in robot.full_collision_model.geometryObjects:
        c, r = covers[g.name]
        try:
            ic, ir = inner(hull_points(g.geometry), c)
        except PlanningError:  # no hull (a bounding sphere): no inner spheres
            ic, ir = np.zeros((0, 3)), np.zeros(0)
        out[g.name] = dict(
            digest=_digest_of(g.geometry),
            centres=c.tolist(),
            radii=r.tolist(),
            inner_centres=ic.tolist(),
            inner_radii=ir.tolist(),
        )
    return out


def write_spheres(robot: Robot, path: Path | None = None) -> Path:
    """Cover every robot geometry and store the spheres as the robot's data file."""
    path = sphere_path(robot) if path is None else Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = dict(robot=robot.spec.name, params=_params(), objects=build_spheres(robot))
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def robot_spheres(robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Collision object name -> (centres (k, 3) [m] in the geometry's frame, radii (k,) [m]).

    Read from the robot's sphere file; an object missing there, made with other
    parameters or for another hull (digest) is covered now instead (the same answer as a
    fresh file, only slower)."""
    cached = getattr(robot, "_spheres", None)
    if cached is not None:
        return cached
    path = sphere_path(robot)
    stored: dict = {}
    if path.is_file():
        doc = json.loads(path.read_text())
        if doc.get("params") == _params():
            stored = doc.get("objects", {})
    out, ins = {}, {}
    for g in robot.full_collision_model.geometryObjects:
        s = stored.get(g.name)
        ic, ir = np.zeros((0, 3)), np.zeros(0)  # no inner spheres unless stored for this hull
        if s is not None and s.get("digest") == _digest_of(g.geometry):
            c, r = np.array(s["centres"], dtype=np.float64), np.array(s["radii"], np.float64)
            ic = np.array(s.get("inner_centres", []), dtype=np.float64).reshape(-1, 3)
            ir = np.array(s.get("inner_radii", []), dtype=np.float64).reshape(-1)
        else:
            c, r = object_spheres(g.geometry)
        out[g.name] = (c.reshape(-1, 3), r.reshape(-1))
        ins[g.name] = (ic, ir)
    robot._spheres = out  # the robot model lives for the process (robots.robot_for)
    robot._inner_spheres = ins
    return out


def robot_inner_spheres(robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Collision object name -> the inner spheres (centres (k, 3) [m] in the geometry's
    frame, radii (k,) [m]) stored for its hull; none (k = 0) where the file has none."""
    robot_spheres(robot)
    return robot._inner_spheres


if __name__ == "__main__":  # python -m planner.world.spheres NAME ...: (re)write the data
    from planner.robot.robots import robot_spec

    for name in sys.argv[1:]:
        write_spheres(Robot(robot_spec(name)))
