"""Where lines through a mesh leave its material, and the surface samples they start from.

Steps 1 and 2 of the grasp sampler (:mod:`graspdb.offers.grasps`): ``sample_surface`` draws
points uniformly by area; ``line_exits`` intersects lines along the samples' inward
normals with every triangle of the mesh (one vectorised Moeller-Trumbore pass per block
of rays, no Python loop per ray) and returns where each line leaves material, counting
hits at one point (an edge, a vertex) once and skipping lines that only graze the
surface there. Meshes are ``trimesh.Trimesh`` in the part frame, lengths in metres.
"""

from __future__ import annotations

import numpy as np
import trimesh

# Hits closer than this behind a sample (towards its own finger) are the sample's own
# face (or its neighbour across an edge) seen with rounding error, not material.
_SELF_HIT = 1e-7  # [m]
# Barycentric slack so that a line through an edge or a vertex is not lost between faces.
_BARY_EPS = 1e-9
_SPHERE_BLOCK = 1_000_000  # rays x clusters per block of the spheres' test (~ 4 x 8 B x this)
_CLUSTER = 8  # faces per cluster sphere (the first test of a line against the faces)


def sample_surface(mesh: trimesh.Trimesh, n: int, rng: np.random.Generator):
    """Area-uniform surface samples.

    Returns points (n, 3) float64 [m] and face (n,) int64 (the face each lies on).
    """
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    cdf = np.cumsum(area)
    face = np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right")
    face = np.minimum(face, len(area) - 1).astype(np.int64)
    uv = rng.random((n, 2))
    flip = uv.sum(axis=1) > 1.0  # reflect into the triangle: uniform barycentrics
    uv[flip] = 1.0 - uv[flip]
    tri = np.asarray(mesh.triangles, dtype=np.float64)[face]
    pts = tri[:, 0] + uv[:, :1] * (tri[:, 1] - tri[:, 0]) + uv[:, 1:] * (tri[:, 2] - tri[:, 0])
    return pts, face


def _ray_hits(triangles: np.ndarray, origins: np.ndarray, dirs: np.ndarray, t_hi: float):
    """Every hit of the lines ``origins + t dirs`` with the triangles at SELF_HIT < t <=
    t_hi: (ray (k,) int64, face (k,) int64, t (k,) [m]), sorted by ray then face.

    Moeller-Trumbore on the (ray, face) pairs whose line passes through the face's
    bounding sphere (centroid, farthest corner, widened by the barycentric slack) within
    the t range: a hit lies on the face, so in that sphere. The faces are grouped into
    clusters of _CLUSTER neighbours (Morton order of their centroids), each with a sphere
    holding its faces' spheres; a line that misses a cluster's sphere misses its faces.
    The tests are matrix products and gathers over blocks (no Python loop per ray); the
    pairs left get the same arithmetic as every pair did before: the same hits and t,
    bit for bit.
    """
    n, F = len(origins), len(triangles)
    z = np.zeros(0, dtype=np.int64)
    if n == 0 or F == 0:
        return z, z.copy(), np.zeros(0)
    v0 = triangles[:, 0]
    e1 = triangles[:, 1] - v0
    e2 = triangles[:, 2] - v0
    # relative threshold on the determinant: lines (nearly) parallel to a face never hit it
    det_eps = 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    centre = triangles.mean(axis=1)
    origin = centre.mean(axis=0)  # centred coordinates: small squares
    centre = centre - origin
    radius = np.linalg.norm(triangles - origin - centre[:, None], axis=2).max(axis=1)
    radius = radius * (1.0 + 1e-6) + 1e-9  # _BARY_EPS widens a face by ~1e-9 of its edges
    members, c_centre, c_radius = _clusters(centre, radius)
    o = origins - origin
    oo = np.einsum("ij,ij->i", o, o)
    od = np.einsum("ij,ij->i", o, dirs)
    rays, faces, ts = [], [], []
    step = max(1, _SPHERE_BLOCK // len(c_centre))
    for s in range(0, n, step):
        blk = slice(s, s + step)
        r, k = np.nonzero(
            _line_meets_spheres(o[blk], dirs[blk], oo[blk], od[blk], c_centre, c_radius, t_hi)
        )
        r = np.repeat(r + s, members.shape[1])
        f = members[k].ravel()
        keep = f >= 0
        r, f = r[keep], f[keep]
        along = np.einsum("ij,ij->i", dirs[r], centre[f]) - od[r]
        dist2 = np.einsum("ij,ij->i", centre[f], centre[f]) - 2.0 * np.einsum(
            "ij,ij->i", o[r], centre[f]
        )
        dist2 += oo[r] - along * along
        near = (dist2 <= radius[f] ** 2 + 1e-15) & (along >= _SELF_HIT - radius[f] - 1e-9)
        near &= along <= t_hi + radius[f] + 2e-9
        r, f = r[near], f[near]
        d = dirs[r]
        p = np.cross(d, e2[f])
        det = np.einsum("ij,ij->i", e1[f], p)
        ok = np.abs(det) > det_eps[f]
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        sv = origins[r] - v0[f]
        u = np.einsum("ij,ij->i", sv, p) * inv
        q = np.cross(sv, e1[f])
        v = np.einsum("ij,ij->i", d, q) * inv
        t = np.einsum("ij,ij->i", e2[f], q) * inv
        hit = ok & (u >= -_BARY_EPS) & (v >= -_BARY_EPS) & (u + v <= 1.0 + _BARY_EPS)
        hit &= (t > _SELF_HIT) & (t <= t_hi + 1e-9)
        rays.append(r[hit])
        faces.append(f[hit])
        ts.append(t[hit])
    ray, face, t = np.concatenate(rays), np.concatenate(faces), np.concatenate(ts)
    order = np.lexsort((face, ray))
    return ray[order], face[order], t[order]


def _line_meets_spheres(o, d, oo, od, centre, radius, t_hi) -> np.ndarray:
    """(b, c) whether each line o + t d (t in the hit range) passes through each sphere
    (centre (c, 3), radius (c,)); oo, od: the rows' o.o and o.d (centred coordinates)."""
    along = d @ centre.T - od[:, None]
    dist2 = np.einsum("ij,ij->i", centre, centre)[None] - 2.0 * (o @ centre.T) + oo[:, None]
    dist2 -= along * along
    near = dist2 <= (radius**2 + 1e-15)[None]
    near &= along >= (_SELF_HIT - radius - 1e-9)[None]
    near &= along <= (t_hi + radius + 2e-9)[None]
    return near


def _clusters(centre: np.ndarray, radius: np.ndarray):
    """Faces in groups of _CLUSTER consecutive ones in the Morton order of their centres
    (c, 3): (members (g, _CLUSTER) face ids, -1 padding; centres (g, 3); radii (g,) of
    spheres holding every member's sphere)."""
    lo, hi = centre.min(axis=0), centre.max(axis=0)
    q = ((centre - lo) / np.maximum(hi - lo, 1e-12) * 1023).astype(np.int64)
    code = np.zeros(len(centre), dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    order = np.argsort(code, kind="stable")
    g = -(-len(order) // _CLUSTER)
    members = np.full(g * _CLUSTER, -1, dtype=np.int64)
    members[: len(order)] = order
    members = members.reshape(g, _CLUSTER)
    valid = members >= 0
    m = np.where(valid, members, members[:, :1])
    c = centre[m].mean(axis=1)
    reach = np.linalg.norm(centre[m] - c[:, None], axis=2) + radius[m]
    return members, c, reach.max(axis=1) * (1.0 + 1e-9) + 1e-12


def line_exits(
    triangles: np.ndarray,
    normals: np.ndarray,
    origins: np.ndarray,
    dirs: np.ndarray,
    t_lo: float,
    t_hi: float,
):
    """Where the lines ``origins + t dirs`` leave the material, for t_lo <= t <= t_hi.

    triangles : (F, 3, 3) float64; normals : (F, 3) outward unit face normals.
    origins, dirs : (n, 3) float64, dirs unit (each line enters material at t = 0).
    Hits at numerically the same t (an edge, a vertex) are one crossing: an exit when
    every face there faces along the line (the one best aligned is the contact face), an
    entry when every one faces against it, a graze (skipped) when they disagree.
    Returns ray (k,) int64, t (k,) [m], face (k,) int64, sorted by ray then t.
    """
    ray, face, t = _ray_hits(triangles, origins, dirs, t_hi)
    if not len(ray):
        z = np.zeros(0, dtype=np.int64)
        return z, np.zeros(0), z.copy()
    order = np.lexsort((t, ray))
    ray, face, t = ray[order], face[order], t[order]
    align = np.einsum("ij,ij->i", dirs[ray], normals[face])
    new = np.r_[True, (ray[1:] != ray[:-1]) | (t[1:] - t[:-1] > 1e-9)]
    start = np.flatnonzero(new)
    exits = np.minimum.reduceat(align, start) > 0.0  # every face there faces along
    best = np.maximum.reduceat(align, start)
    gid = np.cumsum(new) - 1
    first = np.full(len(start), len(ray), dtype=np.int64)
    hits = np.flatnonzero(align >= best[gid])
    np.minimum.at(first, gid[hits], hits)  # the first best-aligned face of each crossing
    keep = exits & (t[start] >= t_lo)
    return ray[start][keep], t[start][keep], face[first[keep]]
