"""The Minkowski difference of two convex pieces as half-spaces, from their Gauss maps.

For convex polytopes K and O, ``M = K - O`` (all vertex differences' hull, what the
sweep of :mod:`graspdb.geometry.sweep` casts rays into) has three kinds of facets:

- each face of K, with M's support ``h_M(n) = h_K(n) + h_-O(n)``;
- each face of -O (normal -m for a face m of O), likewise;
- for an edge of K and an edge of O whose arcs on the Gauss map cross (the arc of an
  edge joins the normals of its two faces; -O's arcs are O's negated), the face spanned
  by both edges: normal ``n = e_K x e_O`` pointing into both arcs, offset
  ``n . (p_K - p_O)`` for points p on the edges (there the edges are K's and -O's
  supports).

So M's planes come from the pieces' own hulls (a few hundred points each, computed once
per piece) and vectorised products, instead of one Qhull hull of all k * l differences
per pair (its merges of near-coplanar facets were most of a CAD pair's build).

Exactness: every plane is a supporting plane of M (the faces' offsets are maxima over
the vertices; an edge pair is taken only where its arcs cross by more than rounding, so
the edges are the supports). Left out are the planes of edge pairs whose arcs cross
within rounding of an arc's end (their normal is that of a face within ~1e-7 rad: M's
facet is a sliver next to that face's), and of edges parallel within _PARALLEL (a sliver
parallelogram under _PARALLEL times the edge length wide). Leaving a facet out can only
make the polytope larger: slivers of nanometres, on the safe side (more collision, a
longer retract); Qhull's merged facets differ from M's by as much.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspdb.errors import BuildError

_CROSS_EPS = 1e-14  # products of two sines: an arc crossing by less is left out
_PARALLEL = 1e-6  # sin of the angle between two edges below which they are parallel


@dataclass(frozen=True)
class Gauss:
    """A convex piece's hull: its faces (unit normals (f, 3), offsets (f,): n . x <= h),
    its edges between two different faces (the faces' normals a, b (e, 3), a point p
    (e, 3) and the unit direction u (e, 3) of each edge) and its vertices (k, 3) [m]."""

    normals: np.ndarray
    offsets: np.ndarray
    a: np.ndarray
    b: np.ndarray
    p: np.ndarray
    u: np.ndarray
    vertices: np.ndarray

    @cached_property
    def arcs(self) -> np.ndarray:
        """(e, 3) the unit normals of the arcs' great circles, b x a normalised: computed
        once a map, however many pairs it enters (``edge_planes``)."""
        n = _cross(self.b, self.a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return n


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of rows (n, 3), bit for bit (the same products and differences, in
    its order), without its axis handling: most of its cost on a piece's few arcs."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def gauss(v: np.ndarray) -> Gauss:
    """The Gauss map of the hull of points v (k, 3) [m]; BuildError when degenerate."""
    try:
        h = ConvexHull(np.asarray(v, dtype=np.float64))
    except QhullError as e:
        raise BuildError(f"degenerate convex piece in the assembly sweep ({e})") from e
    eq = h.equations
    # Qhull repeats a merged facet's plane bit for bit on each of its triangles: one face
    faces, face_of = np.unique(eq, axis=0, return_inverse=True)
    face_of = face_of.reshape(-1)
    ns = len(h.simplices)
    t, r = np.repeat(np.arange(ns), 3), np.tile(np.arange(3), ns)
    u = h.neighbors[t, r]  # the triangle across from vertex r of triangle t
    keep = (t < u) & (face_of[t] != face_of[u])
    t, r, u = t[keep], r[keep], u[keep]
    # one edge per pair of faces (a long edge may be split between triangles)
    pair = np.stack([face_of[t], face_of[u]], axis=1)
    _, first = np.unique(np.sort(pair, axis=1), axis=0, return_index=True)
    first = np.sort(first)
    t, r, u = t[first], r[first], u[first]
    tri = h.simplices[t]
    k = np.arange(len(t))
    p0, p1 = h.points[tri[k, (r + 1) % 3]], h.points[tri[k, (r + 2) % 3]]
    e = p1 - p0
    return Gauss(
        normals=np.ascontiguousarray(faces[:, :3]),
        offsets=-faces[:, 3],
        a=eq[t, :3],
        b=eq[u, :3],
        p=p0,
        u=e / np.linalg.norm(e, axis=1, keepdims=True),
        vertices=h.points[h.vertices],
    )


def moved(g: Gauss, T: np.ndarray) -> Gauss:
    """The Gauss map of the piece moved by the pose T (4, 4)."""
    R, t = T[:3, :3], T[:3, 3]
    n = g.normals @ R.T
    return Gauss(
        normals=n,
        offsets=g.offsets + n @ t,
        a=g.a @ R.T,
        b=g.b @ R.T,
        p=g.p @ R.T + t,
        u=g.u @ R.T,
        vertices=g.vertices @ R.T + t,
    )


def face_planes(k: Gauss, o: Gauss) -> tuple[np.ndarray, np.ndarray]:
    """M = K - O's facets parallel to K's and to -O's faces: normals (f, 3), offsets (f,)."""
    hk = k.offsets - (o.vertices @ k.normals.T).min(axis=0)
    ho = o.offsets + (k.vertices @ -o.normals.T).max(axis=0)
    return np.vstack([k.normals, -o.normals]), np.concatenate([hk, ho])


def edge_planes(k: Gauss, o: Gauss) -> tuple[np.ndarray, np.ndarray]:
    """M = K - O's facets of crossing edge pairs (module doc): normals (c, 3), offsets (c,)."""
    a, b, c, d = k.a, k.b, -o.a, -o.b
    # d x c = (-o.b) x (-o.a) = o.b x o.a, bit for bit (negation is exact)
    ba, dc = k.arcs, o.arcs
    # (e_K, e_O): sides of K's arc ends from -O's circle. A CAD piece's arcs are short,
    # so few pairs pass this test; the other two are made for those pairs only.
    adc, bdc = a @ dc.T, b @ dc.T
    ik, jo = np.nonzero(adc * bdc < -_CROSS_EPS)
    bdc = bdc[ik, jo]
    cba = np.einsum("ij,ij->i", ba[ik], c[jo])  # sides of -O's arc ends from K's circle
    dba = np.einsum("ij,ij->i", ba[ik], d[jo])
    keep = (cba * dba < -_CROSS_EPS) & (cba * bdc > _CROSS_EPS)
    ik, jo = ik[keep], jo[keep]
    n = _cross(k.u[ik], o.u[jo])
    nn = np.linalg.norm(n, axis=1)
    ok = nn > _PARALLEL
    ik, jo, n = ik[ok], jo[ok], n[ok] / nn[ok, None]
    n = np.where((np.einsum("ij,ij->i", n, a[ik] + b[ik]) < 0.0)[:, None], -n, n)
    return n, np.einsum("ij,ij->i", n, k.p[ik] - o.p[jo])


def difference(k: Gauss, o: Gauss) -> tuple[np.ndarray, np.ndarray]:
    """All of M = K - O's planes (module doc): unit normals (m, 3), offsets (m,) [m]."""
    nf, hf = face_planes(k, o)
    ne, he = edge_planes(k, o)
    return np.ascontiguousarray(np.vstack([nf, ne])), np.concatenate([hf, he])
