"""The lowest of a point set along many directions, exactly, from a cube map of candidates.

A hand's lowest point above a plane is the minimum of ``d . v + t`` over its pieces'
vertices v, for one direction d (the plane's normal in the piece's frame) per pose:
the 2F-85's nine pieces have about 1,300 vertices, evaluated for every grasp candidate
under every placement. :class:`Lowest` evaluates only the vertices that can be the
minimum for d: the directions are binned on a cube map (``6 * CELLS**2`` cells), and a
cell lists each vertex v that is the lowest for some direction in the cell, by a bound.

The bound. Let c be a cell's centre direction (unit), delta the largest chord from c to
the cell's corners (the cell, a convex spherical quadrilateral, is within delta of c)
and v* the lowest vertex along c. For a unit direction u in the cell,
``u . (v - v*) >= c . (v - v*) - delta |v - v*|``, so v is lower than v* along u only if
``c . (v - v*) <= delta |v - v*|``: those vertices (and v* itself) are the cell's
candidates. The minimum over them is the minimum over all, to the last bit: the values
are the same products and sums (``_values``), and the bound is widened by ``_SLACK`` [m]
(far above their rounding) and delta by a relative ``_WIDEN`` (a direction rounded into a
neighbouring cell). Nothing about the set's shape is assumed: any (k, 3) points.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

try:  # the compiled kernel (setup.py builds it); without it, the numpy passes below
    from graspdb.grippers import _lowest
except ImportError:  # a source tree without build_ext
    _lowest = None

CELLS = 16  # cube-map cells per face edge: 6 * 16**2 cells, 2-4 candidates each on average
_SLACK = 1e-12  # [m] added to the bound (the values' rounding is ~1e-17 m)
_WIDEN = 1e-9  # relative widening of each cell's chord bound
_BRUTE = 64  # below this many directions, every vertex is evaluated (no table built)


class Lowest:
    """``min over v in V of rows[:, :3] . v + rows[:, 3]`` for many rows, exactly.

    vertices : (k, 3) float64 points [m] (a convex piece's vertices, or several pieces').
    The table (a CSR list of candidate vertex indices per cell) is built on the first
    call with at least _BRUTE rows; fewer rows evaluate every vertex, the same values.
    """

    def __init__(self, vertices: np.ndarray):
        self.V = np.ascontiguousarray(vertices, dtype=np.float64).reshape(-1, 3)
        self._xyz = [np.ascontiguousarray(self.V[:, i]) for i in range(3)]  # 1-d takes
        lo, hi = self.V.min(axis=0), self.V.max(axis=0)
        self._mid, self._half = (lo + hi) / 2.0, (hi - lo) / 2.0  # the points' box
        self._start: np.ndarray | None = None  # (cells + 1,) CSR offsets into _cand
        self._cand: np.ndarray | None = None  # candidate vertex indices, cell by cell

    def __call__(self, rows: np.ndarray) -> np.ndarray:
        """(n,) the minimum of ``rows[:, :3] . v + rows[:, 3]`` over the vertices, for
        rows (n, 4) float64 (a direction, not necessarily unit, and an offset [m])."""
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        n = len(rows)
        if n < _BRUTE:
            vals = _values(self.V[:, None, :], rows[None, :, :3])  # (k, n)
            return vals.min(axis=0) + rows[:, 3]
        self.table()
        d = [np.ascontiguousarray(rows[:, i]) for i in range(3)]
        cell = _cells(*d, CELLS)
        lo, count = self._start[cell], self._count[cell]  # (n,) each, count >= 1
        first = np.cumsum(count) - count  # each row's first slot in the flat lists
        vid = self._cand[np.arange(int(count.sum())) - np.repeat(first - lo, count)]
        row = np.repeat(np.arange(n), count)
        # the same products and sums as _values, on 1-d gathers (fancy 2-d rows are slow)
        x, y, z = (c[vid] for c in self._xyz)
        vals = x * d[0][row] + y * d[1][row] + z * d[2][row]
        return np.minimum.reduceat(vals, first) + rows[:, 3]

    def table(self) -> tuple[np.ndarray, np.ndarray]:
        """(start (cells + 1,), candidates): the CSR table, built when first asked for."""
        if self._start is None:
            self._start, self._cand = _table(self.V, CELLS)
            self._count = np.diff(self._start)
        return self._start, self._cand

    def bound(self, rows: np.ndarray) -> np.ndarray:
        """(n,) a lower bound of :meth:`__call__` (the points' box's lowest corner), less
        _SLACK: below the minimum whatever the rounding."""
        d = rows[:, :3]
        return d @ self._mid - np.abs(d) @ self._half + rows[:, 3] - _SLACK


def lowest_of_all(sets: list[Lowest], rows: list[np.ndarray]) -> np.ndarray:
    """(n,) the minimum over every point set of ``sets`` of :class:`Lowest`, each with its
    own rows (n, 4) (a hand's pieces, each in its own frame): the same bits as the
    minimum of every set's minimum. Each pose evaluates first the set whose box is
    lowest, then only the sets whose box's lowest corner is below what it has so far."""
    rows = [np.asarray(r, dtype=np.float64).reshape(-1, 4) for r in rows]
    lb = np.stack([s.bound(r) for s, r in zip(sets, rows, strict=True)])  # (sets, n)
    if not np.isfinite(lb).all():  # nan or inf rows: every set, nan as every point gives
        return np.minimum.reduce([s(r) for s, r in zip(sets, rows, strict=True)])
    first = np.argmin(lb, axis=0)
    z = np.empty(lb.shape[1])
    for i, (s, r) in enumerate(zip(sets, rows, strict=True)):
        sel = np.flatnonzero(first == i)
        z[sel] = s(r[sel])
    for i, (s, r) in enumerate(zip(sets, rows, strict=True)):
        sel = np.flatnonzero((first != i) & (lb[i] < z))
        if len(sel):
            z[sel] = np.minimum(z[sel], s(r[sel]))
    return z


class LowestOfAll:
    """:func:`lowest_of_all` over fixed point sets (a hand's pieces) given set 0's rows and
    the other sets' frames in set 0's frame, through the compiled kernel (``_lowest.c``:
    the same passes per pose, the same bits) where it is built and the inputs are finite;
    ``compiled`` False: numpy's passes.

    sets : S point sets (k_s, 3) float64 [m]."""

    def __init__(self, sets: Sequence[np.ndarray]):
        self.lows = [Lowest(v) for v in sets]
        self.compiled = _lowest is not None
        self._packed: tuple | None = None

    def __call__(self, z: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(n,) the lowest value over the sets for rows z (n, 4) of set 0 (a direction and
        an offset [m]) and the frames (n, S - 1, 4, 4) of the sets 1.. in set 0's frame:
        set s's row is ``z @ frames[:, s - 1]``."""
        z = np.ascontiguousarray(z, dtype=np.float64).reshape(-1, 4)
        F = np.ascontiguousarray(frames, dtype=np.float64).reshape(len(z), len(self.lows) - 1, 4, 4)
        if (
            not self.compiled
            or len(z) < _BRUTE
            or not (np.isfinite(z).all() and np.isfinite(F).all())
        ):
            return lowest_of_all(self.lows, rows_in_frames(z, F))
        if self._packed is None:
            self._packed = self._pack()
        out = np.empty(len(z))
        _lowest.lowest(z, F, *self._packed, CELLS, _SLACK, out)
        return out

    def _pack(self) -> tuple:
        """(points (K, 3), boxes (S, 6), start, candidates) as the kernel reads them."""
        xyz = np.vstack([lw.V for lw in self.lows])
        box = np.array([np.r_[lw._mid, lw._half] for lw in self.lows])
        first = np.cumsum([0] + [len(lw.V) for lw in self.lows])
        starts, cands, at = [np.zeros(1, dtype=np.int64)], [], 0
        for lw, f0 in zip(self.lows, first[:-1], strict=False):
            start, cand = lw.table()
            starts.append(start[1:] + at)
            cands.append(cand + f0)
            at += len(cand)
        arrays = (xyz, box, np.concatenate(starts), np.concatenate(cands))
        return tuple(np.ascontiguousarray(a) for a in arrays)


def rows_in_frames(z: np.ndarray, frames: np.ndarray) -> list[np.ndarray]:
    """[z (n, 4)] and, for each frame (n, S - 1, 4, 4), ``z @ T`` (n, 4): four broadcast
    products and sums in order (einsum is several times slower, and the kernel computes
    the same sums in the same order)."""
    out = [z]
    for s in range(frames.shape[1]):
        T = frames[:, s]
        out.append(
            z[:, 0, None] * T[:, 0]
            + z[:, 1, None] * T[:, 1]
            + z[:, 2, None] * T[:, 2]
            + z[:, 3, None] * T[:, 3]
        )
    return out


def _values(V: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``d . v`` as the same three products and two sums whatever the shapes (V (..., 3),
    d (..., 3), broadcast): both paths of :class:`Lowest` give the same bits."""
    return V[..., 0] * d[..., 0] + V[..., 1] * d[..., 1] + V[..., 2] * d[..., 2]


def _cells(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, G: int) -> np.ndarray:
    """(n,) the cube-map cell of each direction (dx, dy, dz) (n,) each: the face of its
    largest coordinate (ties: the lowest axis) and sign, then the other two coordinates
    (the next axes, cyclically) over it binned into G x G."""
    ax, ay, az = np.abs(dx), np.abs(dy), np.abs(dz)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    f = np.where(is_x, 0, np.where(is_y, 1, 2))
    top = np.where(is_x, dx, np.where(is_y, dy, dz))
    u = np.where(is_x, dy, np.where(is_y, dz, dx))
    v = np.where(is_x, dz, np.where(is_y, dx, dy))
    out = (2 * f + (top >= 0.0)) * G
    scale = np.abs(top)
    scale[~(scale > 0.0)] = 1.0  # a zero or nan direction: any cell (values 0 or nan)
    for i, x in enumerate((u, v)):
        b = np.floor((x / scale + 1.0) * (G / 2.0))  # x / scale in [-1, 1]
        b = np.clip(np.nan_to_num(b, nan=0.0), 0, G - 1).astype(np.int64)
        out = out + b if i == 0 else out * G + b
    return out


def _cube_points(f: int, sign: float, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(..., 3) unit directions of the cube-face points (coordinate f = sign, the next two
    axes (f + 1, f + 2) % 3 = u, v), the layout :func:`_cells` bins by."""
    p = np.zeros((*np.shape(u), 3))
    p[..., f] = sign
    p[..., (f + 1) % 3] = u
    p[..., (f + 2) % 3] = v
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def _table(V: np.ndarray, G: int) -> tuple[np.ndarray, np.ndarray]:
    """The candidates of every cell (see the module docstring): (start (6 G^2 + 1,),
    flat vertex indices), cells in :func:`_cells`'s order."""
    edge = np.linspace(-1.0, 1.0, G + 1)
    mid = (edge[:-1] + edge[1:]) / 2.0
    cs, deltas = [], []
    for f in range(3):
        for sign in (-1.0, 1.0):
            c = _cube_points(f, sign, *np.meshgrid(mid, mid, indexing="ij"))  # (G, G, 3)
            corners = [
                _cube_points(f, sign, *np.meshgrid(edge[a:], edge[b:], indexing="ij"))[:G, :G]
                for a in (0, 1)
                for b in (0, 1)
            ]
            deltas.append(np.max([np.linalg.norm(c - k, axis=-1) for k in corners], axis=0))
            cs.append(c)
    c = np.concatenate(cs).reshape(-1, 3)  # (6 G^2, 3) in _cells's order
    delta = np.concatenate(deltas).reshape(-1) * (1.0 + _WIDEN)
    proj = c @ V.T  # (cells, k)
    best = V[np.argmin(proj, axis=1)]  # (cells, 3) v* per cell
    gain = proj - np.sum(c * best, axis=1)[:, None]  # c . (v - v*) >= 0 (to rounding)
    dist = np.linalg.norm(V[None, :, :] - best[:, None, :], axis=2)  # (cells, k)
    cell, vid = np.nonzero(gain <= delta[:, None] * dist + _SLACK)  # by cell, then vertex
    start = np.zeros(len(c) + 1, dtype=np.int64)
    start[1:] = np.cumsum(np.bincount(cell, minlength=len(c)))
    return start, vid.astype(np.int64)
