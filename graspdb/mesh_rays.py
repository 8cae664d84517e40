"""Where lines through a mesh leave its material, and the surface samples they start from.

Steps 1 and 2 of the grasp sampler (:mod:`graspdb.grasps`): ``sample_surface`` draws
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
_RAY_BLOCK = 400_000  # rays x triangles per vectorised block (memory ~ 10 arrays x 8 B x this)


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
    t_hi: (ray (k,) int64, face (k,) int64, t (k,) [m]), one vectorised Moeller-Trumbore
    pass per block of rays (no Python loop per ray)."""
    n, F = len(origins), len(triangles)
    v0 = triangles[:, 0]
    e1 = triangles[:, 1] - v0
    e2 = triangles[:, 2] - v0
    # relative threshold on the determinant: lines (nearly) parallel to a face never hit it
    det_eps = 1e-12 * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    rays, faces, ts = [], [], []
    step = max(1, _RAY_BLOCK // max(F, 1))
    for s in range(0, n, step):
        o, d = origins[s : s + step], dirs[s : s + step]
        p = np.cross(d[:, None, :], e2[None])  # (c, F, 3)
        det = np.einsum("fi,cfi->cf", e1, p)
        ok = np.abs(det) > det_eps[None]
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        sv = o[:, None, :] - v0[None]
        u = np.einsum("cfi,cfi->cf", sv, p) * inv
        q = np.cross(sv, e1[None])
        v = np.einsum("ci,cfi->cf", d, q) * inv
        t = np.einsum("fi,cfi->cf", e2, q) * inv
        hit = ok & (u >= -_BARY_EPS) & (v >= -_BARY_EPS) & (u + v <= 1.0 + _BARY_EPS)
        hit &= (t > _SELF_HIT) & (t <= t_hi + 1e-9)
        r, f = np.nonzero(hit)
        rays.append(r + s)
        faces.append(f)
        ts.append(t[r, f])
    return np.concatenate(rays), np.concatenate(faces), np.concatenate(ts)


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
