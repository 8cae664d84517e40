"""Distances between triangle surfaces: point-to-surface and a sampled one-sided Hausdorff.

Used by the mesh repair (``repair.py``) to say how far a repaired surface lies
from the surface the file gave, and by the convex split (``decompose.py``) to say how
far a piece's hull lies from the piece. Vectorised: candidate triangles for every point
come from one bulk R-tree query (``rtree.Index.intersection_v``), then exact
point-triangle distances for all (point, candidate) pairs at once.
"""

from __future__ import annotations

import numpy as np
import rtree
import trimesh
from scipy.spatial import cKDTree


def triangle_tree(triangles: np.ndarray) -> rtree.index.Index:
    """An R-tree of the triangles' (k, 3, 3) bounding boxes, ids = positions."""
    box = np.hstack([triangles.min(axis=1), triangles.max(axis=1)]).tolist()  # the same floats
    prop = rtree.index.Property()
    prop.dimension = 3
    return rtree.index.Index(((i, b, None) for i, b in enumerate(box)), properties=prop)


class Surface:
    """A triangle soup prepared for distance queries.

    triangles : (m, 3, 3) float64 [m]
    """

    def __init__(self, triangles: np.ndarray) -> None:
        self.triangles = np.ascontiguousarray(triangles, dtype=np.float64)
        self.tree = triangle_tree(self.triangles)
        # Points on the surface (corners and a coarse grid): the nearest one bounds the
        # distance from above, which limits the candidate triangles of a query.
        diag = float(np.linalg.norm(np.ptp(self.triangles.reshape(-1, 3), axis=0)))
        step = diag / 50
        if sample_count(self.triangles, step) <= 20000:
            points = grid_samples(self.triangles, step)[0]
        else:  # a fine mesh: its corners, and a grid on its triangles larger than the step
            t = self.triangles
            large = np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).max(axis=1) > step
            points = np.vstack([t.reshape(-1, 3), grid_samples(t[large], step)[0]])
        self.vertex_tree = cKDTree(points)

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact distance from each point to the surface.

        points : (n, 3) [m]. Returns (distance (n,) [m], closest triangle (n,) int64).
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros(0), np.zeros(0, np.int64)
        # Upper bound: the nearest surface point. Every triangle that could be closer has
        # its bounding box within that radius of the point.
        bound, _ = self.vertex_tree.query(points)
        r = bound[:, None] * (1 + 1e-9) + 1e-12
        ids, counts = self.tree.intersection_v(points - r, points + r)
        ids, counts = ids.astype(np.int64), counts.astype(np.int64)
        owner = np.repeat(np.arange(len(points)), counts)
        closest = trimesh.triangles.closest_point(self.triangles[ids], points[owner])
        d = np.linalg.norm(closest - points[owner], axis=1)
        # Per point: the smallest candidate distance (sort by (owner, d), take firsts).
        order = np.lexsort((d, owner))
        first = order[np.r_[0, np.flatnonzero(np.diff(owner[order])) + 1]]
        dist, tri = bound.copy(), np.full(len(points), -1, np.int64)
        dist[owner[first]] = d[first]
        tri[owner[first]] = ids[first]
        return dist, tri

    def within(self, triangles: np.ndarray, eps: float) -> np.ndarray:
        """For each triangle (k, 3, 3): the index of a triangle of this surface within
        ``eps`` of all its corners, so (by convexity) of every point of it; -1 if none."""
        k = len(triangles)
        if k == 0:
            return np.zeros(0, dtype=np.int64)
        lo, hi = triangles.min(axis=1) - eps, triangles.max(axis=1) + eps
        ids, counts = self.tree.intersection_v(lo, hi)
        ids, counts = ids.astype(np.int64), counts.astype(np.int64)
        owner = np.repeat(np.arange(k), counts)
        pts = triangles[owner].reshape(-1, 3)  # (pairs * 3, 3): each pair's three corners
        near = trimesh.triangles.closest_point(np.repeat(self.triangles[ids], 3, axis=0), pts)
        inside = (np.linalg.norm(near - pts, axis=1).reshape(-1, 3) <= eps).all(axis=1)
        host = np.full(k, -1, dtype=np.int64)
        host[owner[inside][::-1]] = ids[inside][::-1]  # the first one found
        return host


def all_within(triangles: np.ndarray, points: np.ndarray, eps: float, chunk: int = 2048) -> bool:
    """True when every point (n, 3) lies within ``eps`` [m] of the triangle soup (m, 3, 3).

    The same answer as ``Surface(triangles).distance(points)[0].max() <= eps``, cheaper.
    A point is shown within ``eps`` by the exact distance to one triangle within it:
    first the triangles of its nearest :func:`guide_samples` (rounds of _GUESS_K
    neighbours), then, for the points left, every triangle (a few points) or every one
    whose bounding box is within ``eps`` of it (an R-tree query; a triangle within
    ``eps`` of a point has its box within ``eps`` of it). A point no candidate shows
    within ``eps`` is farther: False at the first such point's block.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return True
    tris = np.ascontiguousarray(triangles, dtype=np.float64)
    diag = float(np.linalg.norm(np.ptp(tris.reshape(-1, 3), axis=0)))
    samples, owner = guide_samples(tris, diag / _MEDIAL_DIVISIONS)
    nearest = cKDTree(samples)
    tree = None  # built only when some point needs it
    r = eps * (1 + 1e-9) + 1e-12
    for s in range(0, len(points), _GUESS_BLOCK):
        p = points[s : s + _GUESS_BLOCK]
        rest = np.arange(len(p))
        for k in _GUESS_K:
            if not len(rest):
                break
            k = min(k, len(samples))
            nn = nearest.query(p[rest], k=k)[1].reshape(len(rest), k)
            rest = rest[~_any_within(tris, p, rest, owner[nn], eps)[rest]]
        if len(rest) * len(tris) <= _BRUTE_PAIRS:  # a few points left: every triangle
            every = np.broadcast_to(np.arange(len(tris)), (len(rest), len(tris)))
            if not _any_within(tris, p, rest, every, eps)[rest].all():
                return False
            continue
        for c in range(0, len(rest), chunk):
            q = rest[c : c + chunk]
            tree = tree or triangle_tree(tris)
            ids, counts = tree.intersection_v(p[q] - r, p[q] + r)
            if (counts == 0).any():
                return False
            owner_q = np.repeat(q, counts.astype(np.int64))
            if not _mark(tris, p, owner_q, ids.astype(np.int64), eps)[q].all():
                return False
    return True


# all_within's first candidates: the triangles of a point's nearest medial samples, in
# rounds of this many neighbours (most points are shown within eps by the first round)
_GUESS_K = (2, 8, 32)
_GUESS_BLOCK = 16384  # points per block (a False answer stops at the first bad block)
_MEDIAL_DIVISIONS = 50  # guide samples' spacing: the soup's diagonal over this at most
_BRUTE_PAIRS = 1_000_000  # points left x triangles up to which all pairs are measured


def _any_within(tris, p, rows, cand, eps) -> np.ndarray:
    """(len(p),) True for the points p[rows] within eps of one of their candidate triangles
    cand (len(rows), k) (exact point-triangle distances)."""
    owner = np.repeat(rows, cand.shape[1])
    return _mark(tris, p, owner, cand.ravel(), eps)


def _mark(tris, p, owner, ids, eps) -> np.ndarray:
    """(len(p),) True for the points p[owner] within eps of the triangles tris[ids]."""
    d = np.linalg.norm(trimesh.triangles.closest_point(tris[ids], p[owner]) - p[owner], axis=1)
    near = np.zeros(len(p), dtype=bool)
    near[owner[d <= eps]] = True
    return near


def guide_samples(triangles: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on the triangles (k, 3, 3) whose nearest ones tell a point's candidate
    triangles (``all_within``): :func:`medial_samples` of all, and a :func:`grid_samples`
    grid on those whose shortest edge is longer than ``step`` [m] (where the median
    leaves most of the triangle far from its samples). Returns (points (p, 3), triangle
    of each (p,))."""
    short = np.linalg.norm(triangles - np.roll(triangles, -1, axis=1), axis=2).min(axis=1)
    wide = np.flatnonzero(short > step)
    g, g_owner = grid_samples(triangles[wide], step)
    m, m_owner = medial_samples(triangles, step)
    return np.vstack([m, g]), np.concatenate([m_owner, wide[g_owner]])


def medial_samples(
    triangles: np.ndarray, step: float, cap: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """Points along each triangle's median from the corner opposite its shortest edge to
    that edge's midpoint, spaced by the shortest edge's length or ``step`` [m], whichever
    is less (but at least step / cap), both ends included.

    A CAD disc or fan is tessellated into slivers (10 mm by 0.1 mm) that meet at one
    corner: a point on one is nearer its median's samples than any neighbour's, where a
    grid over the slivers puts a neighbour's samples as near. Used to find candidate
    triangles (``all_within``), never as distances. triangles : (k, 3, 3). Returns
    (points (p, 3), triangle index of each (p,)).
    """
    e = np.linalg.norm(triangles - np.roll(triangles, -1, axis=1), axis=2)  # edge i: i -> i+1
    k = e.argmin(axis=1)
    rows = np.arange(len(triangles))
    apex = triangles[rows, (k + 2) % 3]
    mid = (triangles[rows, k] + triangles[rows, (k + 1) % 3]) / 2
    spacing = np.maximum(np.minimum(step, e[rows, k]), step / cap)
    n = np.maximum(1, np.ceil(np.linalg.norm(mid - apex, axis=1) / spacing)).astype(np.int64)
    owner = np.repeat(rows, n + 1)
    first = np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    t = (np.arange(len(owner)) - first) / np.repeat(n, n + 1)
    return apex[owner] + t[:, None] * (mid - apex)[owner], owner


def grid_samples(triangles: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points on each triangle on a barycentric grid fine enough that every point of the
    triangle is within ``step`` of a sample (the grid's sub-triangles have edges <= step).

    triangles : (k, 3, 3). Returns (points (p, 3), triangle index of each (p,)).
    """
    pts, owner = [], []
    longest = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    divisions = np.maximum(1, np.ceil(longest / step)).astype(np.int64)
    for n in np.unique(divisions):
        sel = np.flatnonzero(divisions == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = (i + j) <= n
        bary = np.stack([i[keep], j[keep], n - i[keep] - j[keep]], axis=1) / n  # (s, 3)
        p = np.einsum("sc,kcd->ksd", bary, triangles[sel]).reshape(-1, 3)
        pts.append(p)
        owner.append(np.repeat(sel, len(bary)))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.vstack(pts), np.concatenate(owner)


def sample_count(triangles: np.ndarray, step: float) -> int:
    """How many points ``grid_samples`` would make."""
    longest = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    n = np.maximum(1, np.ceil(longest / step))
    return int(((n + 1) * (n + 2) // 2).sum())


def inside(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(p,) True for points inside a closed, outward-wound mesh: generalised winding number
    (the solid angles of all triangles, Van Oosterom & Strackee) above 1/2. Exact for a
    closed mesh, robust near its surface; chunked so memory stays bounded."""
    tris = vertices[faces]
    if len(points) * len(tris) > 5e7:  # a large mesh: trimesh's ray tests are cheaper
        return trimesh.Trimesh(vertices, faces, process=False).contains(points)
    out = np.zeros(len(points), dtype=bool)
    chunk = max(1, int(2e6 // max(len(tris), 1)))
    for s in range(0, len(points), chunk):
        a = tris[None, :, 0] - points[s : s + chunk, None]
        b = tris[None, :, 1] - points[s : s + chunk, None]
        c = tris[None, :, 2] - points[s : s + chunk, None]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("pti,pti->pt", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("pti,pti->pt", a, b) * lc
            + np.einsum("pti,pti->pt", b, c) * la
            + np.einsum("pti,pti->pt", c, a) * lb
        )
        w = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
        out[s : s + chunk] = w > 0.5
    return out
