"""Coal convex shapes of convex pieces, and the axis-aligned boxes around them: what every
hand checker (``graspdb.grippers.hand``, ``graspdb.grippers.linkage_sweep``), the sweeps and
the planner's world build their coal geometry from. Units: m."""

from __future__ import annotations

from collections.abc import Sequence

import coal
import numpy as np

from graspdb.errors import BuildError
from graspdb.transforms import Piece


def coal_convex(vertices: np.ndarray, faces: np.ndarray | None = None) -> coal.ConvexBase:
    """coal convex shape of ``vertices (k, 3)`` [m].

    faces : (l, 3) int triangles of the hull, when known (a stored convex piece); None:
    coal computes the hull itself (qhull inside coal: no scipy on the online path).
    A degenerate (flat) point set with faces given keeps those faces.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    pts = coal.StdVec_Vec3s()
    pts.extend(list(v))
    if faces is None:
        try:
            return coal.Convex.convexHull(pts, False, None)
        except Exception as e:  # qhull raises on degenerate input
            raise BuildError(f"cannot build a convex hull of {len(v)} points: {e}") from e
    tris = coal.StdVec_Triangle()
    tris.extend([coal.Triangle(int(a), int(b), int(c)) for a, b, c in np.asarray(faces)])
    return coal.Convex(pts, tris)


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners of each box [lo, hi] (b, 3) -> (b, 8, 3)."""
    bits = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    return lo[:, None, :] + bits[None] * (hi - lo)[:, None, :]


def obstacle_geoms(obstacles: Sequence[Piece], sweep: float):
    """What every hand checker needs of its obstacles: (coal convex geometries, lo (o, 3),
    hi (o, 3)) of the pieces' axis-aligned boxes. BuildError for a negative ``sweep``
    [m] or a piece with fewer than 4 vertices."""
    if not sweep >= 0.0:
        raise BuildError(f"the finger sweep must be >= 0 (got {sweep})")
    obs = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in obstacles]
    if any(len(v) < 4 for v, _ in obs):
        raise BuildError("an obstacle convex piece has fewer than 4 vertices")
    lo = np.array([v.min(axis=0) for v, _ in obs]).reshape(-1, 3)
    hi = np.array([v.max(axis=0) for v, _ in obs]).reshape(-1, 3)
    return [coal_convex(v, f) for v, f in obs], lo, hi
