"""graspdb.grippers.lowest: the cube map's candidates give every vertex's minimum, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspdb.grippers import lowest as lowest_mod
from graspdb.grippers.gripper import load_gripper
from graspdb.grippers.lowest import (
    _BRUTE,
    CELLS,
    Lowest,
    LowestOfAll,
    _cells,
    _values,
    lowest_of_all,
    rows_in_frames,
)


def _brute(V: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Every vertex evaluated: the reference."""
    return _values(V[:, None, :], rows[None, :, :3]).min(axis=0) + rows[:, 3]


def _directions(rng, n: int) -> np.ndarray:
    """Random unit directions, then the hard ones: the axes, the cube's edges and
    corners, the cells' boundaries (exact bin edges), and non-unit lengths."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    edge = np.linspace(-1.0, 1.0, CELLS + 1)
    hard = [np.eye(3), -np.eye(3), [[1, 1, 0], [1, -1, 1], [0, 1, -1], [-1, -1, -1]]]
    hard.append(np.c_[np.ones(CELLS + 1), edge, edge[::-1]])  # on bin edges of face +x
    hard.append(np.c_[edge, -np.ones(CELLS + 1), edge])
    hard.append(np.c_[edge * 1e-12, edge, np.full(CELLS + 1, -1.0)])
    h = np.vstack(hard).astype(float)
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    h = np.vstack([h, h * 3.7, h * 1e-3])  # lengths other than 1: the same argmin
    # nearly a bin edge: a direction rounded into the neighbouring cell
    near = h[: len(h) // 3] + rng.normal(scale=1e-15, size=(len(h) // 3, 3))
    return np.vstack([d, h, near])


def _point_sets(rng):
    g = load_gripper("robotiq_2f85")
    yield np.vstack(g.palm)
    for k in g.links:
        yield k.vertices
    # a fine sphere (many near-ties), a box (flat faces on the cube map's axes),
    # random clouds (not convex: the minimum over the points, whatever their shape)
    yield np.asarray(trimesh.creation.icosphere(subdivisions=3, radius=0.03).vertices)
    yield np.asarray(trimesh.creation.box(extents=[0.02, 0.05, 0.01]).vertices) + [0.01, 0, 0]
    c = rng.normal(size=(300, 3)) * [0.01, 0.04, 0.02]
    yield c
    yield c[ConvexHull(c).vertices]
    # a flat disc of many coplanar points normal to a cube-map axis, and a tilted one
    a = np.linspace(0, 2 * np.pi, 120, endpoint=False)
    disc = np.c_[0.02 * np.cos(a), 0.02 * np.sin(a), np.zeros_like(a)]
    yield np.vstack([disc, [[0, 0, 0.01]]])
    yield (
        np.vstack([disc, [[0, 0, 0.01]]])
        @ trimesh.transformations.random_rotation_matrix(rand=rng.random(3))[:3, :3].T
    )


@pytest.mark.parametrize("seed", range(3))
def test_the_table_gives_every_vertexs_minimum_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    for V in _point_sets(rng):
        d = _directions(rng, 3000)
        rows = np.c_[d, rng.normal(scale=0.1, size=len(d))]
        low = Lowest(V)
        got = low(rows)
        assert low._start is not None  # the table path was taken
        np.testing.assert_array_equal(got, _brute(V, rows))
        # the few-rows path (no table) gives the same bits
        np.testing.assert_array_equal(Lowest(V)(rows[: _BRUTE - 1]), got[: _BRUTE - 1])


def test_the_candidates_are_few_and_the_cells_cover_the_sphere():
    g = load_gripper("robotiq_2f85")
    low = Lowest(g.links[4].vertices)
    low(np.c_[np.eye(3).repeat(_BRUTE, axis=0), np.zeros(3 * _BRUTE)])
    counts = np.diff(low._start)
    assert len(counts) == 6 * CELLS**2 and counts.min() >= 1
    assert counts.mean() < len(g.links[4].vertices) / 10  # what makes it fast
    rng = np.random.default_rng(0)
    cells = _cells(*rng.normal(size=(3, 100_000)), CELLS)
    assert np.array_equal(np.unique(cells), np.arange(6 * CELLS**2))


def test_degenerate_rows():
    V = np.random.default_rng(1).normal(size=(50, 3))
    rows = np.zeros((_BRUTE, 4))
    rows[:, 3] = 0.25
    rows[1, :3] = np.nan  # a nan direction: nan, as every vertex gives
    rows[2, :3] = [np.inf, 0.0, 0.0]
    with np.errstate(invalid="ignore"):
        got, want = Lowest(V)(rows), _brute(V, rows)
    np.testing.assert_array_equal(got, want)
    assert got[0] == 0.25 and np.isnan(got[1])


@pytest.mark.parametrize("seed", range(3))
def test_the_lowest_of_several_sets_is_the_minimum_of_their_minima(seed):
    """lowest_of_all skips a set where its box is above what a pose has: the same bits
    as every set evaluated, for a hand's pieces each with its own rows."""
    rng = np.random.default_rng(seed)
    g = load_gripper("robotiq_2f85")
    sets = [np.vstack(g.palm)] + [k.vertices for k in g.links]
    lows = [Lowest(v) for v in sets]
    n = 2000
    rows = []
    for _ in sets:  # rotations' z rows and offsets: some sets often lowest, some never
        d = _directions(rng, n)[:n]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        rows.append(np.c_[d, rng.normal(scale=0.02, size=n)])
    rows[3][:, 3] -= 0.05  # one set lowest for most poses
    got = lowest_of_all(lows, rows)
    want = np.minimum.reduce([_brute(v, r) for v, r in zip(sets, rows, strict=True)])
    np.testing.assert_array_equal(got, want)
    # ties between sets (the same points twice) and a pose whose row is nan
    rows[1] = rows[0].copy()
    lows[1] = Lowest(sets[0])
    rows[2][5, :3] = np.nan
    got = lowest_of_all(lows, rows)
    want = np.minimum.reduce([_brute(lw.V, r) for lw, r in zip(lows, rows, strict=True)])
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got[5])


def _frames(rng, n: int, S: int) -> np.ndarray:
    """(n, S, 4, 4) random rigid frames (a hand's links in its frame, say)."""
    F = np.tile(np.eye(4), (n, S, 1, 1))
    q = rng.normal(size=(n, S, 4))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    w, x, y, z = np.moveaxis(q, 2, 0)
    F[..., 0, :3] = np.stack(
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1
    )
    F[..., 1, :3] = np.stack(
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1
    )
    F[..., 2, :3] = np.stack(
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1
    )
    F[..., :3, 3] = rng.normal(scale=0.03, size=(n, S, 3))
    return F


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_kernel_gives_the_numpy_passes_bits(seed):
    """LowestOfAll through _lowest.c against lowest_of_all (numpy) and every vertex
    (the reference here), on random rows and frames: the same bits."""
    # setup.py builds it at install; a source tree without it runs numpy's passes
    assert lowest_mod._lowest is not None, "build it: python setup.py build_ext --inplace"
    rng = np.random.default_rng(seed)
    g = load_gripper("robotiq_2f85")
    sets = [np.vstack(g.palm)] + [k.vertices for k in g.links]
    both = LowestOfAll(sets)
    n = 3000
    z = np.c_[_directions(rng, n)[:n], rng.normal(scale=0.05, size=n)]
    F = _frames(rng, n, len(sets) - 1)
    got = both(z, F)
    rows = rows_in_frames(z, F)
    want = np.minimum.reduce([_brute(v, r) for v, r in zip(sets, rows, strict=True)])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got, lowest_of_all(both.lows, rows))
    # a non-finite pose goes to numpy's passes (nan where every vertex gives nan)
    z[7, 0] = np.nan
    with np.errstate(invalid="ignore"):
        got = both(z, F)
    assert np.isnan(got[7]) and np.array_equal(np.delete(got, 7), np.delete(want, 7))
