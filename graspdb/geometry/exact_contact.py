"""Exact contact of two triangle meshes: how deep one part goes into the other, certified.

The convex pieces of a curved part can stick out of its mesh by millimetres (coacd on a
bore: 2.7 mm), so a piece-against-piece depth says nothing at the 0.1 mm fidelity bound
(``CAD_CONTACT_TOL``). This module measures on the meshes themselves (closed, outward
wound: what ``graspdb.parts.repair`` stores).

Depth
-----
The overlap of parts A and B is measured as the deepest point of either surface inside
the other part: ``depth = max(max_{p in dA, p in B} d(p, dB), max_{q in dB, q in A} d(q, dA))``
(a pin pushed 0.3 mm into the wall of a bore with 0.05 mm clearance: 0.25 mm). It is 0
when the solids do not overlap.

Algorithm (:func:`mesh_contact`)
--------------------------------
1. coal BVH (OBBRSS) of both meshes; ``coal.distance`` between them is the gap. If it is
   positive the surfaces do not meet, and unless one part holds a vertex of the other
   (containment) the depth is 0. (coal's collision traversal would be quadratic on a
   pin's slivers parallel to its bore's; the distance traversal prunes them.)
2. Otherwise branch and bound over each surface's triangles that lie in the other's
   bounding box: a piece (a triangle, then halves of it by longest-edge bisection) with
   centroid c and circumradius-about-c rho has all its points within rho of c, and the
   signed distance f (positive inside the other part) is 1-Lipschitz, so its largest f is
   at most ``f(c) + rho``. Pieces whose bound is at most ``max(bound, found) (+ resolution)``
   are done; the others are halved. A piece that does not touch the surface (its
   distance to the mesh, a one-triangle BVH, is positive) is wholly on its centroid's
   side: outside it has no depth, inside at most the distance to one triangle at its
   corners (that distance is convex). So an accepted contact is certified (no point deeper
   than ``bound``, exactly, not on samples) and a refused one carries a measured depth
   (a point of the surface really that deep).
   f at a point: coal's nearest triangle (distance to a tiny sphere), signed by the
   angle-weighted pseudo-normal of the nearest feature (face, edge or vertex: Baerentzen
   & Aanaes 2005), exact for a closed manifold mesh.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import coal
import numpy as np

from graspdb import tolerances as tol

_PROBE = 1e-9  # [m] radius of the sphere whose distance to the mesh locates a point
_BARY_EPS = 1e-9  # barycentric coordinate below this: the nearest point is on an edge


@dataclass(frozen=True)
class MeshContact:
    """How two meshes meet at a relative pose (lengths in metres).

    depth : deepest point found of one surface inside the other part (0: none); real.
    upper : the true depth is at most this (certified; ``depth <= upper``).
    gap : smallest distance between the surfaces where they do not meet (0 when they do).
    into : (deeper part, host part) indices 0 = A, 1 = B of the deepest point, or None.
    """

    depth: float
    upper: float
    gap: float
    into: tuple[int, int] | None = None

    @property
    def is_contact(self) -> bool:
        """Within the fidelity bound: certified (the bound of what was not refined is
        within the measuring resolution of it)."""
        return self.depth <= tol.CAD_CONTACT_TOL and (
            self.upper <= tol.CAD_CONTACT_TOL + tol.CAD_CONTACT_RESOLUTION
        )


class ExactMesh:
    """A closed mesh prepared for signed-distance queries.

    vertices : (n, 3) [m], faces : (m, 3) int, outward wound.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.V = np.ascontiguousarray(vertices, dtype=np.float64)
        self.F = np.ascontiguousarray(faces, dtype=np.int64)
        self.bvh = coal.BVHModelOBBRSS()
        self.bvh.beginModel(len(self.F), len(self.V))
        self.bvh.addVertices(self.V)
        self.bvh.addTriangles(self.F)
        self.bvh.endModel()
        T = self.V[self.F]  # (m, 3, 3)
        self.triangles = T
        n = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        fn = np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
        self.face_normals = fn
        # edge slot s of a face is the edge opposite its corner s
        e = np.stack([self.F[:, [1, 2]], self.F[:, [2, 0]], self.F[:, [0, 1]]], axis=1)
        key = np.sort(e, axis=2).reshape(-1, 2)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        edge_n = np.zeros((inv.max() + 1, 3))
        np.add.at(edge_n, inv, np.repeat(fn, 3, axis=0))
        self.face_edges = inv.reshape(-1, 3)
        self.edge_normals = edge_n
        # angle-weighted vertex normals
        vn = np.zeros_like(self.V)
        for s in range(3):
            a, b = T[:, (s + 1) % 3] - T[:, s], T[:, (s + 2) % 3] - T[:, s]
            cos = np.einsum("ij,ij->i", a, b) / np.maximum(
                np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300
            )
            np.add.at(vn, self.F[:, s], fn * np.arccos(np.clip(cos, -1.0, 1.0))[:, None])
        self.vertex_normals = vn
        self.lo, self.hi = self.V.min(axis=0), self.V.max(axis=0)

    def signed(self, points: np.ndarray, nearest: bool = False):
        """(n,) signed distance [m] of ``points (n, 3)`` (this mesh's frame) to the surface:
        positive inside the solid (how deep), negative outside; with ``nearest``, also the
        nearest triangle of each (n,) int."""
        P = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        n = len(P)
        tri = np.empty(n, dtype=np.int64)
        probe, eye, tf = coal.Sphere(_PROBE), coal.Transform3s(), coal.Transform3s()
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        for i in range(n):  # one BVH query a point (about 15 us): no batch API in coal
            tf.setTranslation(P[i])
            res.clear()
            coal.distance(self.bvh, eye, probe, tf, req, res)
            tri[i] = res.b1
        side, dist = self._side(P, tri, with_distance=True)
        f = np.where(side < 0.0, dist, -dist)
        return (f, tri) if nearest else f

    def _side(self, P: np.ndarray, tri: np.ndarray, with_distance: bool = False):
        """(n,) < 0 for points P (n, 3) inside the solid, > 0 outside, given each one's
        nearest triangle (n,): the offset from the nearest point along the pseudo-normal
        of its feature (face, edge or vertex); and the distances (n,) if asked."""
        c, bary = _closest_on_triangles(self.triangles[tri], P)
        small = bary <= _BARY_EPS
        k = small.sum(axis=1)
        N = self.face_normals[tri].copy()
        on_edge = k == 1
        slot = np.argmax(small, axis=1)
        N[on_edge] = self.edge_normals[self.face_edges[tri[on_edge], slot[on_edge]]]
        at_vertex = k >= 2
        corner = np.argmin(small, axis=1)  # the one coordinate that is not small
        N[at_vertex] = self.vertex_normals[self.F[tri[at_vertex], corner[at_vertex]]]
        d = P - c
        side = np.einsum("ij,ij->i", d, N)
        return (side, np.linalg.norm(d, axis=1)) if with_distance else side

    def crossing(self, pieces: np.ndarray) -> np.ndarray:
        """(k,) True for the triangles ``pieces (k, 3, 3)`` (this mesh's frame) that cross
        or touch the surface: coal's distance of each (a one-triangle BVH) to the mesh is
        0. (One collision of a BVH of all pieces would be one call, but coal's collision
        traversal of near-parallel slivers, a pin in its bore, is quadratic; its distance
        traversal is not.)"""
        k = len(pieces)
        out = np.zeros(k, dtype=bool)
        eye = coal.Transform3s()
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        one = np.arange(3, dtype=np.int64).reshape(1, 3)
        for i in range(k):
            tri = coal.BVHModelOBBRSS()
            tri.beginModel(1, 3)
            tri.addVertices(np.ascontiguousarray(pieces[i]))
            tri.addTriangles(one)
            tri.endModel()
            res.clear()
            out[i] = coal.distance(self.bvh, eye, tri, eye, req, res) <= 0.0
        return out


def _closest_on_triangles(T: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points (n, 3) on triangles T (n, 3, 3) to points P (n, 3) and their
    barycentric coordinates (n, 3) (Ericson, Real-Time Collision Detection 5.1.5)."""
    a, b, c = T[:, 0], T[:, 1], T[:, 2]
    ab, ac, ap = b - a, c - a, P - a

    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = P - b
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = P - c
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = len(P)
    bary = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)

    def put(mask, w):
        nonlocal done
        m = mask & ~done
        bary[m] = w[m] if w.ndim == 2 else w
        done |= m

    one = np.ones(n)
    zero = np.zeros(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), np.stack([one, zero, zero], 1))
        put((d3 >= 0) & (d4 <= d3), np.stack([zero, one, zero], 1))
        put((d6 >= 0) & (d5 <= d6), np.stack([zero, zero, one], 1))
        v = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - v, v, zero], 1))
        w = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - w, zero, w], 1))
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zero, 1 - w, w], 1))
        den = va + vb + vc
        v, w = vb / den, vc / den
        put(np.ones(n, dtype=bool), np.stack([1 - v - w, v, w], 1))
    bary = np.nan_to_num(bary)
    return np.einsum("ni,nid->nd", bary, T), bary


def _bisect(T: np.ndarray) -> np.ndarray:
    """(2k, 3, 3): each triangle of T (k, 3, 3) halved at the midpoint of its longest edge."""
    ln = np.linalg.norm(T - np.roll(T, -1, axis=1), axis=2)  # edge s: corner s to s + 1
    s = np.argmax(ln, axis=1)
    idx = (s[:, None] + np.arange(3)[None]) % 3
    R = np.take_along_axis(T, idx[:, :, None], axis=1)  # longest edge is corners 0-1
    m = 0.5 * (R[:, 0] + R[:, 1])
    first = np.stack([R[:, 0], m, R[:, 2]], axis=1)
    second = np.stack([m, R[:, 1], R[:, 2]], axis=1)
    return np.concatenate([first, second])


def _corner_bound(pieces: np.ndarray, hosts: np.ndarray) -> np.ndarray:
    """(k,) an upper bound of the distance to the host surface over each piece (k, 3, 3):
    the distance to one host triangle (k, 3, 3) is convex, so on a piece it is largest at
    a corner, and the distance to the surface is at most that to any of its triangles."""
    k = len(pieces)
    P = pieces.reshape(-1, 3)
    c, _ = _closest_on_triangles(np.repeat(hosts, 3, axis=0), P)
    return np.linalg.norm(c - P, axis=1).reshape(k, 3).max(axis=1)


def deepest(
    triangles: np.ndarray,
    host: ExactMesh,
    bound: float,
    resolution: float = tol.CAD_CONTACT_RESOLUTION,
    budget: int = tol.CAD_CONTACT_BUDGET,
) -> tuple[float, float]:
    """(found, upper) [m]: the deepest point found of the surface ``triangles (k, 3, 3)``
    (host's frame) inside ``host``, and a certified upper bound of it (branch and bound,
    module doc). ``found`` is -inf when no point was evaluated. Stops refining once the
    largest bound left is within ``resolution`` of what was found or, after ``budget``
    evaluations, returns the bound of what is left (on the safe side)."""
    lo, hi = host.lo - bound, host.hi + bound
    keep = ((triangles.max(axis=1) >= lo) & (triangles.min(axis=1) <= hi)).all(axis=1)
    pieces = triangles[keep]
    found, upper, spent = -math.inf, -math.inf, 0
    while len(pieces):
        cross = host.crossing(pieces)
        c = pieces.mean(axis=1)
        f, near = host.signed(c, nearest=True)
        spent += len(pieces)
        found = max(found, float(f.max()))
        # a piece that does not cross the surface is wholly on its centroid's side: outside
        # it has no depth, inside at most the distance to one triangle at its corners (that
        # distance is convex); a crossing one also at most f + rho (1-Lipschitz)
        U = _corner_bound(pieces, host.triangles[near])
        rho = np.linalg.norm(pieces - c[:, None], axis=2).max(axis=1)
        top = np.where(cross, np.minimum(U, f + rho), np.where(f > 0, U, f))
        # certify the bound; past it (or once it holds) pin the maximum down
        target = bound if found <= bound else found + resolution
        open_ = top > target
        if (~open_).any():
            upper = max(upper, float(top[~open_].max()))
        if not open_.any():
            break
        past = found > bound and spent > tol.CAD_CONTACT_REFUSE_BUDGET  # refused anyway
        if past or spent + 2 * int(open_.sum()) > budget:
            upper = max(upper, float(top[open_].max()))
            break
        pieces = _bisect(pieces[open_])
    return found, max(upper, found)


def mesh_contact(
    mesh_a: ExactMesh,
    mesh_b: ExactMesh,
    relative: np.ndarray,
    bound: float = tol.CAD_CONTACT_TOL,
) -> MeshContact:
    """How A's and B's meshes meet with B at ``relative (4, 4)`` in A's frame (module doc).

    ``depth <= bound`` is certified when ``upper <= bound``; a depth beyond ``bound`` is
    measured (a real point that deep). Lengths in metres."""
    rel = np.asarray(relative, dtype=np.float64)
    R, t = rel[:3, :3], rel[:3, 3]
    tf = coal.Transform3s(R.copy(), t.copy())
    eye = coal.Transform3s()
    # the surfaces' distance: > 0, they do not meet (coal's collision traversal of
    # near-parallel slivers is quadratic, 15 s for 8k triangles, its distance 0.3 s)
    dres = coal.DistanceResult()
    gap = float(coal.distance(mesh_a.bvh, eye, mesh_b.bvh, tf, coal.DistanceRequest(), dres))
    b_in_a = mesh_b.V @ R.T + t
    a_in_b = (mesh_a.V - t) @ R
    if gap > 0.0:
        inside = mesh_a.signed(b_in_a[:1])[0] > 0 or mesh_b.signed(a_in_b[:1])[0] > 0
        if not inside:
            return MeshContact(0.0, 0.0, gap)
    fb, ub = deepest(mesh_b.triangles @ R.T + t, mesh_a, bound)
    fa, ua = deepest((mesh_a.triangles - t) @ R, mesh_b, bound)
    depth = max(fa, fb, 0.0)
    into = None if depth <= 0.0 else ((1, 0) if fb >= fa else (0, 1))
    return MeshContact(depth, max(ua, ub, depth, 0.0), 0.0, into)


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


_MESHES: dict[str, ExactMesh] = {}
_MESH_CACHE = 8  # prepared meshes kept (a build checks each pair two or three times)


def exact_mesh(vertices: np.ndarray, faces: np.ndarray) -> ExactMesh:
    """The ExactMesh of (vertices, faces), built once per content (a few kept)."""
    key = _digest(vertices, faces)
    if key not in _MESHES:
        if len(_MESHES) >= _MESH_CACHE:
            _MESHES.pop(next(iter(_MESHES)))
        _MESHES[key] = ExactMesh(vertices, faces)
    return _MESHES[key]


def cached_contact(va, fa, vb, fb, relative: np.ndarray) -> MeshContact:
    """:func:`mesh_contact` at CAD_CONTACT_TOL of meshes A (va, fa) and B (vb, fb) with B at
    ``relative`` in A's frame; the same question is answered once per process (a task's
    build asks it before writing and again in the pair's build)."""
    rel = np.ascontiguousarray(relative, dtype=np.float64)
    return _contact(_digest(va, fa), _digest(vb, fb), rel.tobytes(), (va, fa, vb, fb))


_CONTACTS: dict[tuple[str, str, bytes], MeshContact] = {}


def _contact(ka: str, kb: str, rel: bytes, arrays) -> MeshContact:
    key = (ka, kb, rel)
    if key not in _CONTACTS:
        va, fa, vb, fb = arrays
        T = np.frombuffer(rel, dtype=np.float64).reshape(4, 4)
        if len(_CONTACTS) >= 64:
            _CONTACTS.pop(next(iter(_CONTACTS)))
        _CONTACTS[key] = mesh_contact(exact_mesh(va, fa), exact_mesh(vb, fb), T)
    return _CONTACTS[key]
