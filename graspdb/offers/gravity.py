"""Gravity: does a part released where the assembly puts it stay there?

Two questions about a part at a pose among supports (the table top and other parts'
convex pieces), answered by dropping vertical lines from points of its surface:

- **supported**: moved down it meets something within ``DROP - SUPPORT_MIN_DEPTH``
  (the plan checker's ``support`` rule moves it DROP = 3 mm down and asks for more than
  1 mm of penetration; we ask for 1.5 mm, so that its own convex pieces may differ from
  ours by half a millimetre and it still agrees);
- **stable**: its centre of mass lies over its support polygon (the convex hull, seen
  from above, of the points where it rests: those that meet a support within
  SUPPORT_CONTACT_BAND of the first) by at least REST_MARGIN, as a part on the table
  must. A part held only by side walls, or leaning, is refused: the stated rule is
  "centre of mass over what is under it".

Pure numpy: the supports are half-space polytopes (each convex piece's hull equations).
The support polygon is made of sampled points of the part's surface (its vertices and
SUPPORT_SAMPLES points by area): it can be smaller than the true contact region by up to
about the samples' spacing (under a millimetre for the bundled parts), on the safe side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from graspdb import tolerances as tol
from graspdb.geometry.support import hull2d, polygon_margin
from graspdb.transforms import Piece, transform_points


@dataclass(frozen=True)
class Rest:
    """How a part rests: ``drop`` [m] it can fall before it meets anything (inf: nothing
    under it at all), ``margin`` [m] of its centre of mass inside its support polygon
    (-inf: no polygon), and the support ``polygon`` (k, 2) in world xy [m]."""

    drop: float
    margin: float
    polygon: np.ndarray

    @property
    def supported(self) -> bool:
        return self.drop <= tol.DROP - tol.SUPPORT_MIN_DEPTH

    @property
    def stable(self) -> bool:
        return self.supported and self.margin >= tol.REST_MARGIN

    def why(self, name: str, under: str) -> str | None:
        """None if the part stays, else one line saying why not (``under``: what it may
        rest on, e.g. 'neither the table nor A')."""
        if not self.supported:
            fall = (
                "nothing is under it"
                if math.isinf(self.drop)
                else (f"it would drop {self.drop * 1e3:.1f} mm")
            )
            return (
                f"{name} would fall: moved {tol.DROP * 1e3:.0f} mm down it meets {under} ({fall})"
            )
        if self.margin < tol.REST_MARGIN:
            if math.isinf(self.margin):
                where = "has no support polygon"
            elif self.margin < 0:
                where = f"is {-self.margin * 1e3:.1f} mm outside its support polygon"
            else:
                where = f"is only {self.margin * 1e3:.1f} mm inside its support polygon"
            return (
                f"{name} would tip: its centre of mass {where} on {under} (needs "
                f"{tol.REST_MARGIN * 1e3:.0f} mm)"
            )
        return None


def _equations(pieces: list[Piece], pose: np.ndarray) -> list[np.ndarray]:
    """Each piece's hull at ``pose`` as (m, 4) rows [n, -h], n . x <= h inside."""
    out = []
    for v, _ in pieces:
        try:
            out.append(ConvexHull(transform_points(np.asarray(v, np.float64), pose)).equations)
        except QhullError:
            continue
    return out


def _may_enter(points: np.ndarray, box: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """Indices of the points whose way down can enter a support inside ``box`` = (lo (3,),
    hi (3,)) [m]: xy within the box, by a margin (BOX_PRUNE_MARGIN) far above rounding,
    and more than SUPPORT_ENTRY / 2 above its bottom. The others' vertical lines miss it,
    or run less than SUPPORT_ENTRY / 2 inside it (it is all above lo z), so drop_distances
    takes no entry from them: leaving them out changes no result."""
    if box is None:
        return np.arange(len(points))
    m = tol.BOX_PRUNE_MARGIN
    lo, hi = box[0] - m, box[1] + m
    ok = (points[:, :2] >= lo[:2]).all(axis=1) & (points[:, :2] <= hi[:2]).all(axis=1)
    return np.flatnonzero(ok & (points[:, 2] > box[0][2] + 0.5 * tol.SUPPORT_ENTRY))


def drop_distances(
    points: np.ndarray,
    equations: list[np.ndarray],
    table_z: float | None,
    boxes: list[tuple[np.ndarray, np.ndarray]] | None = None,
):
    """(n,) how far [m] each point can move straight down before it enters a support
    (0 if inside one already, inf if nothing is under it). Entering means running more
    than SUPPORT_ENTRY inside it: a point on a support's underside or on the plane of
    one of its vertical sides (a part hanging under a floor, lying against a wall),
    whose way down only grazes it, is not held by it.

    boxes : optional, each support's bounding box (lo (3,), hi (3,)) [m], in the order of
        ``equations``: only the points that can meet it are tested (the same result)."""
    t = np.full(len(points), np.inf)
    if table_z is not None:
        t = np.where(points[:, 2] >= table_z, points[:, 2] - table_z, 0.0)
    e = tol.SUPPORT_ENTRY
    for k, eq in enumerate(equations):
        idx = _may_enter(points, None if boxes is None else boxes[k])
        if not len(idx):
            continue
        # Qhull repeats a merged facet's plane bit for bit (one copy changes no max or
        # min); the planes grouped as facing up, down and vertical, each read once
        eq = np.unique(eq, axis=0)
        nz = eq[:, 2]
        up, down = np.flatnonzero(nz > 1e-12), np.flatnonzero(nz < -1e-12)
        flat = np.flatnonzero(np.abs(nz) <= 1e-12)
        eq = eq[np.concatenate([up, down, flat])]
        nu, nd = len(up), len(down)
        s = points[idx] @ eq[:, :3].T + eq[:, 3]  # (n, m) along x(t) = p - t z: s - t n_z <= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            t_in = (s[:, :nu] / eq[:nu, 2]).max(axis=1, initial=-np.inf)
            t_out = (s[:, nu : nu + nd] / eq[nu : nu + nd, 2]).min(axis=1, initial=np.inf)
        t_in = np.maximum(t_in, 0.0)
        ok = (t_out - t_in > e) & ~(s[:, nu + nd :] > -e).any(axis=1)
        t[idx] = np.where(ok, np.minimum(t[idx], t_in), t[idx])
    return t


def rest(
    vertices: np.ndarray,
    com: np.ndarray,
    pose: np.ndarray,
    supports: list[tuple[list[Piece], np.ndarray]],
    table_z: float | None = 0.0,
    samples: np.ndarray | None = None,
) -> Rest:
    """How a part at ``pose`` rests on the table (z = ``table_z``; None: no table) and
    on ``supports`` = [(pieces, pose)] (the other parts).

    vertices : (n, 3) the part's mesh vertices; samples : (s, 3) more points of its
    surface (both in its frame [m]); com : (3,) its centre of mass [m].
    """
    pts = vertices if samples is None else np.vstack([vertices, samples])
    P = transform_points(np.asarray(pts, np.float64), pose)
    lo, hi = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    eqs, boxes = [], []
    for pieces, T in supports:
        for v, f in pieces:
            W = transform_points(np.asarray(v, np.float64), T)
            if (W[:, :2].max(axis=0) >= lo).all() and (W[:, :2].min(axis=0) <= hi).all():
                e = _equations([(v, f)], T)  # only what lies under the footprint
                eqs.extend(e)
                boxes.extend([(W.min(axis=0), W.max(axis=0))] * len(e))
    t = drop_distances(P, eqs, table_z, boxes)
    g0 = float(t.min())
    if math.isinf(g0):
        return Rest(math.inf, -math.inf, np.zeros((0, 2)))
    touching = P[t <= g0 + tol.SUPPORT_CONTACT_BAND]
    poly = hull2d(touching[:, :2])
    c = pose[:3, :3] @ np.asarray(com, np.float64) + pose[:3, 3]
    return Rest(g0, polygon_margin(poly, c[:2]), poly)


def surface_points(
    vertices: np.ndarray, faces: np.ndarray, n: int = tol.SUPPORT_SAMPLES, seed: int = 0
) -> np.ndarray:
    """(n, 3) points of a mesh's surface, by area, deterministic for a seed [m]."""
    tri = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    k = rng.choice(len(tri), size=n, p=area / area.sum())
    uv = rng.random((n, 2))
    flip = uv.sum(axis=1) > 1.0
    uv[flip] = 1.0 - uv[flip]
    t = tri[k]
    return t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])


def assembly_tips(
    parts: list[tuple[np.ndarray, float, np.ndarray]], base_vertices: np.ndarray, base_pose
) -> float:
    """Margin [m] of the centre of mass of several parts (each: com (3,) in its frame,
    volume [m^3] (uniform density), pose (4, 4)) inside the base's support polygon on the
    table (z = 0 of the base pose's frame); negative: the assembly tips over."""
    V = transform_points(np.asarray(base_vertices, np.float64), base_pose)
    poly = hull2d(V[V[:, 2] <= V[:, 2].min() + tol.REST_TOL, :2])
    w = np.array([vol for _, vol, _ in parts])
    c = np.array([T[:3, :3] @ com + T[:3, 3] for com, _, T in parts])
    return polygon_margin(poly, (w[:, None] * c).sum(axis=0)[:2] / w.sum())
