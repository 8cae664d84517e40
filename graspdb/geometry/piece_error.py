"""How far convex pieces depart from a part's mesh, both ways (``graspdb.geometry.decompose``).

The *excess* (how far the pieces stick out of the mesh: false collisions, refused tight
fits) and the *deficit* (how far the mesh sticks out of the pieces: missed collisions),
sampled; what is stored as a part's ``pieces_excess`` and ``pieces_deficit``.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from graspdb import tolerances as tol
from graspdb.geometry.surface_distance import Surface
from graspdb.geometry.surface_distance import inside as inside_solid
from graspdb.transforms import Piece


def _halfspaces(pieces: list[Piece]) -> list[np.ndarray]:
    """Each piece's hull as (m, 4) rows [n, -d] with n . x <= d inside (unit n)."""
    out = []
    for v, _ in pieces:
        try:
            out.append(ConvexHull(v).equations)
        except QhullError:  # a flat piece covers nothing
            continue
    return out


def piece_error(mesh: trimesh.Trimesh, pieces: list[Piece], seed: int = 0) -> tuple[float, float]:
    """(excess, deficit) [m] of convex pieces against a watertight mesh, sampled.

    excess : the largest signed distance outside the mesh of PIECE_ERROR_SAMPLES points
        per piece (its surface, by area, and its vertices);
    deficit : the largest distance outside every piece of PIECE_ERROR_SAMPLES points of
        the mesh's surface and its vertices (the distance to the farthest supporting plane
        of the nearest piece: exact for a point near a face, a lower bound near an edge).
    """
    rng = np.random.default_rng(seed)
    n = tol.PIECE_ERROR_SAMPLES
    pts = []
    for v, f in pieces:
        hull = trimesh.Trimesh(v, f, process=False)
        if hull.area > 0:
            w = hull.area_faces / hull.area
            idx = rng.choice(len(f), size=n, p=w)
            uv = rng.random((n, 2))
            flip = uv.sum(axis=1) > 1
            uv[flip] = 1 - uv[flip]
            tri = hull.triangles[idx]
            pts.append(
                tri[:, 0]
                + uv[:, :1] * (tri[:, 1] - tri[:, 0])
                + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
            )
        pts.append(v)
    P = np.vstack(pts)
    excess = _largest_outside(mesh, P)
    surf, _ = trimesh.sample.sample_surface(mesh, 4 * n, seed=seed)
    Q = np.vstack([surf, mesh.vertices])
    inside = np.full(len(Q), math.inf)
    for eq in _halfspaces(pieces):
        inside = np.minimum(inside, (Q @ eq[:, :3].T + eq[:, 3]).max(axis=1))
    deficit = max(0.0, float(inside.max())) if len(Q) else 0.0
    return excess, deficit


_ON_SURFACE = 1e-12  # [m] a point this close to the surface is on it (float rounding)


def _largest_outside(mesh: trimesh.Trimesh, points: np.ndarray) -> float:
    """The largest distance [m] to the mesh's surface of the points (p, 3) outside it
    (0 if none is), with exact distances (``surface_distance.Surface``). A point whose
    closest surface point lies inside a face (not on its edges) is outside exactly when
    it is on that face's outer side (the mesh is closed and outward-wound); one whose
    closest point lies on an edge and that is below both faces' planes there is inside
    (``_below_edge``); the others are tested by winding number, farthest first, until one
    is outside."""
    d, tri = Surface(mesh.triangles).distance(points)
    tris = mesh.triangles[tri]
    c = trimesh.triangles.closest_point(tris, points)
    bary = trimesh.triangles.points_to_barycentric(tris, c)
    interior = (bary > 1e-6).all(axis=1)
    side = np.einsum("ij,ij->i", points - c, mesh.face_normals[tri])
    d = np.where(d > _ON_SURFACE, d, 0.0)  # rounding of the closest point, not a distance
    best = float(d[interior & (side > 0)].max(initial=0.0))
    rest = np.flatnonzero(~interior & (d > best))
    rest = rest[~_below_edge(mesh, points[rest], c[rest], tri[rest], bary[rest], d[rest])]
    rest = rest[np.argsort(-d[rest], kind="stable")]
    for s in range(0, len(rest), 256):
        batch = rest[s : s + 256]
        out = ~inside_solid(mesh.vertices, mesh.faces, points[batch])
        if out.any():
            return max(best, float(d[batch[out]].max()))
    return best


_BELOW = 1e-3  # a point is clearly below a face's plane by this fraction of its distance


def _below_edge(mesh, points, closest, tri, bary, d) -> np.ndarray:
    """(p,) True for the points (p, 3) whose closest surface point ``closest`` (p, 3),
    on face ``tri`` (p,) at barycentrics ``bary`` (p, 3), lies on one edge of that face
    (one coordinate about 0) and that are below both faces' planes there by _BELOW of
    their distance ``d`` (p,): inside the mesh (closed, manifold, outward-wound).

    The segment from the point to its closest surface point crosses no surface, and near
    that point the solid is the two faces' wedge: both half-spaces for a convex edge,
    either one for a reflex edge, the face's own for a point off the edge inside it.
    Below both planes is inside in every case. The others (a closest point at a vertex,
    an edge of more or fewer than two faces, a point not clearly below) are left to the
    winding number."""
    out = np.zeros(len(points), dtype=bool)
    small = bary <= 1e-6
    edge = np.flatnonzero(small.sum(axis=1) == 1)
    if not len(edge):
        return out
    faces = np.asarray(mesh.faces, dtype=np.int64)
    n_v = len(mesh.vertices)
    # every face's edge opposite each of its corners, as a key; an edge of two faces pairs them
    opp = faces[:, [[1, 2], [2, 0], [0, 1]]]  # (F, 3, 2)
    key = (opp.min(axis=2) * n_v + opp.max(axis=2)).ravel()
    order = np.argsort(key, kind="stable")
    ks = key[order]
    count = np.diff(np.r_[np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]]), len(ks)])
    first = np.repeat(np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]]), count)
    pos = np.empty(len(key), dtype=np.int64)
    pos[order] = np.arange(len(key))
    k = small[edge].argmax(axis=1)
    slot = tri[edge] * 3 + k
    at = pos[slot]
    two = np.repeat(count, count)[at] == 2
    other = order[np.where(first[at] == at, np.minimum(at + 1, len(key) - 1), first[at])] // 3
    normals = mesh.face_normals
    v = points[edge] - closest[edge]
    s1 = np.einsum("ij,ij->i", v, normals[tri[edge]])
    s2 = np.einsum("ij,ij->i", v, normals[other])
    margin = _BELOW * d[edge]
    out[edge] = two & (s1 < -margin) & (s2 < -margin)
    return out
