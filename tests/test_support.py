"""graspdb.geometry.support: the hull's distinct points are np.unique's (axis=0)."""

from __future__ import annotations

import numpy as np

from graspdb.geometry.support import _unique_rows, hull2d


def test_unique_rows_is_np_unique_on_rows():
    rng = np.random.default_rng(3)
    for _ in range(500):
        n = int(rng.integers(1, 40))
        # coarse grids: many repeated rows and repeated x with different y
        p = rng.integers(-3, 4, (n, 2)).astype(np.float64) * rng.choice([1.0, 0.5, 1e-3])
        got = _unique_rows(p)
        want = np.unique(p, axis=0)
        assert got.shape == want.shape and (got == want).all()


def test_hull_of_a_square_with_repeats_and_inner_points():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64)
    pts = np.vstack([sq, sq, [[0.5, 0.5], [0.5, 0.0]]])
    assert hull2d(pts).tolist() == [[0, 0], [1, 0], [1, 1], [0, 1]]
