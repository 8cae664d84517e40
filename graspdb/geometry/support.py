"""Support polygons on the table: does a part at a pose rest there stably?

Pure numpy (no shapely, no trimesh), so the online planner can use it without loading
the builder's libraries. The rule is the plan checker's (../shared/tools/check_plan.py
``Checker.resting``): the lowest point within REST_TOL of the table top, and the centre of
mass over the support polygon (the hull of the points within REST_TOL of the table,
clipped to the table's rectangle) by at least REST_MARGIN.
"""

from __future__ import annotations

import math

import numpy as np

from graspdb.tolerances import REST_MARGIN, REST_TOL


def hull2d(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (m, 2) of (n, 2) points (Andrew's monotone chain).

    Deterministic (points sorted by x then y); collinear points are dropped.
    """
    p = _unique_rows(np.asarray(pts, dtype=np.float64).reshape(-1, 2))
    if len(p) < 3:
        return p

    def half(seq: np.ndarray) -> list:
        h: list = []
        for q in seq:
            while len(h) >= 2:
                a, b = h[-2], h[-1]
                if (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]) > 1e-18:
                    break
                h.pop()
            h.append(q)
        return h[:-1]

    return np.array(half(p) + half(p[::-1]))


def _unique_rows(p: np.ndarray) -> np.ndarray:
    """The distinct rows of ``p (n, 2)``, sorted by x then y: ``np.unique(p, axis=0)``
    by a lexsort (np.unique loads numpy.ma, 10 ms of a ``graspdb plan`` process)."""
    s = p[np.lexsort((p[:, 1], p[:, 0]))]
    keep = np.ones(len(s), dtype=bool)
    keep[1:] = (s[1:] != s[:-1]).any(axis=1)
    return s[keep]


def clip_polygon(poly: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A CCW convex polygon (m, 2) clipped to the rectangle [lo, hi] (Sutherland-Hodgman)."""
    out = [tuple(p) for p in np.asarray(poly, dtype=np.float64)]
    for axis, bound, sign in ((0, lo[0], 1), (0, hi[0], -1), (1, lo[1], 1), (1, hi[1], -1)):
        inp, out = out, []
        for i, p in enumerate(inp):
            q = inp[i - 1]
            p_in, q_in = sign * (p[axis] - bound) >= 0, sign * (q[axis] - bound) >= 0
            if p_in != q_in:
                s = (bound - q[axis]) / (p[axis] - q[axis])
                out.append((q[0] + s * (p[0] - q[0]), q[1] + s * (p[1] - q[1])))
            if p_in:
                out.append(p)
        if not out:
            break
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def polygon_margin(poly: np.ndarray, pt: np.ndarray) -> float:
    """Signed distance [m] of ``pt (2,)`` inside the CCW convex polygon ``poly (m, 2)``.

    Negative outside; -inf for a degenerate polygon (fewer than 3 corners).
    """
    poly = np.asarray(poly, dtype=np.float64)
    if len(poly) < 3:
        return -math.inf
    e = np.roll(poly, -1, axis=0) - poly
    ln = np.linalg.norm(e, axis=1)
    ok = ln > 1e-15
    if not ok.any():
        return -math.inf
    cross = e[:, 0] * (pt[1] - poly[:, 1]) - e[:, 1] * (pt[0] - poly[:, 0])
    return float((cross[ok] / ln[ok]).min())


def resting_error(
    vertices: np.ndarray,
    com: np.ndarray,
    pose: np.ndarray,
    height: float,
    lo: np.ndarray,
    hi: np.ndarray,
) -> str | None:
    """None if a part at ``pose`` rests stably on the table, else why not (with numbers).

    vertices : (n, 3) part frame [m];  com : (3,) part frame [m];  pose : (4, 4) world.
    height : world z of the table top [m];  lo, hi : (2,) corners of the table top [m].
    """
    v = vertices @ pose[:3, :3].T + pose[:3, 3]
    gap = float(v[:, 2].min() - height)
    if abs(gap) > REST_TOL:
        where = "above" if gap > 0 else "below"
        return f"its lowest point is {abs(gap) * 1e3:.2f} mm {where} the table top"
    poly = hull2d(v[v[:, 2] <= height + REST_TOL, :2])
    if len(poly) >= 3:
        poly = clip_polygon(poly, lo, hi)
        poly = hull2d(poly) if len(poly) >= 3 else poly
    if len(poly) < 3 or abs(_area(poly)) <= 0:
        return "its support on the table is degenerate (off the table or on an edge)"
    c = pose[:3, :3] @ com + pose[:3, 3]
    margin = polygon_margin(poly, c[:2])
    if margin < REST_MARGIN:
        return (
            f"its centre of mass is {margin * 1e3:.2f} mm inside the support polygon "
            f"(needs {REST_MARGIN * 1e3:.0f} mm): it would tip over"
        )
    return None


def _area(poly: np.ndarray) -> float:
    e = np.roll(poly, -1, axis=0)
    return 0.5 * float(np.sum(poly[:, 0] * e[:, 1] - poly[:, 1] * e[:, 0]))
