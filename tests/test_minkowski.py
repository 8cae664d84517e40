"""graspdb.geometry.minkowski: the Minkowski difference's planes from Gauss maps are Qhull's
polytope.

Each case is compared with the straightforward computation it replaces (one Qhull hull of
all vertex differences), on the shapes CAD pieces have: random convex pieces, boxes
(coplanar triangles, parallel edges), and tessellated cylinders and cones (many parallel
edges, nearly coplanar faces), in random poses. Rays are cast from the origin as the
sweep does, with its three plane shifts (contact tolerance in, 0, the planning gap out).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspdb.errors import BuildError
from graspdb.geometry import sweep
from graspdb.geometry.minkowski import _cross, difference, gauss, moved
from graspdb.transforms import transform_points

SHIFTS = (-2e-4, 0.0, 1e-2)  # [m] SWEEP_CONTACT_TOL in, on, PLANNING_MARGIN out


def _pose(rng, spread=0.01):
    q = rng.normal(size=4)
    T = trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))
    T[:3, 3] = rng.uniform(-spread, spread, 3)
    return T


def _shape(rng, kind: str) -> np.ndarray:
    if kind == "random":
        v = rng.normal(size=(40, 3)) * 0.01 * rng.uniform(0.3, 1.0, 3)
        return v[ConvexHull(v).vertices]
    if kind == "box":
        return trimesh.creation.box(extents=rng.uniform(0.005, 0.03, 3)).vertices
    if kind == "cylinder":
        m = trimesh.creation.cylinder(radius=rng.uniform(0.003, 0.01), height=0.02, sections=96)
        return m.vertices
    m = trimesh.creation.cone(radius=0.008, height=0.015, sections=64)
    return m.vertices


def _qhull(vb: np.ndarray, vo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    eq = ConvexHull((vb[:, None] - vo[None]).reshape(-1, 3)).equations
    return eq[:, :3], -eq[:, 3]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(
    "kinds", [("random", "random"), ("box", "random"), ("cylinder", "box"), ("cone", "cylinder")]
)
def test_planes_are_the_hull_of_all_differences(seed, kinds):
    rng = np.random.default_rng(seed)
    vb = _shape(rng, kinds[0])
    T = _pose(rng)
    vo = _shape(rng, kinds[1])
    normals, offsets = difference(gauss(vb), moved(gauss(vo), T))
    ref_n, ref_h = _qhull(vb, transform_points(vo, T))
    # every plane supports M (none cuts into it): the sweep never misses a collision
    support = (vb @ normals.T).max(axis=0) - (transform_points(vo, T) @ normals.T).min(axis=0)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert (support - offsets).max() <= 1e-12
    # and together they are M: rays meet both polytopes at the same s
    D = np.vstack([sweep.sphere_directions(200), rng.normal(size=(50, 3))])
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    met = 0
    for shift in SHIFTS:
        lo, hi = sweep._ray_intervals(normals, offsets + shift, D)
        rlo, rhi = sweep._ray_intervals(ref_n, ref_h + shift, D)
        assert np.array_equal(hi >= lo, rhi >= rlo)
        both = rhi >= rlo
        assert np.allclose(lo[both], rlo[both], rtol=0, atol=1e-9)
        assert np.allclose(hi[both], rhi[both], rtol=0, atol=1e-9)
        met += int(both.sum())
    assert met > 0  # some rays do meet it
    assert max(offsets.min(), 0.0) == pytest.approx(max(ref_h.min(), 0.0), abs=1e-12)


def test_the_sweep_matches_qhull_polytopes_on_a_tight_pin_and_bore():
    """A pin in a 0.1 mm bore made of 8 wedges: valid directions and retracts as with
    Qhull's hulls of all differences."""
    pin = trimesh.creation.cylinder(radius=0.005, height=0.02, sections=120).vertices
    pieces_o = [(pin, None)]
    wedges = []
    for k in range(8):
        a0, a1 = k * np.pi / 4, (k + 1) * np.pi / 4
        t = np.linspace(a0, a1, 16)
        ring = np.concatenate([np.c_[0.0051 * np.cos(t), 0.0051 * np.sin(t)],
                               np.c_[0.02 * np.cos(t), 0.02 * np.sin(t)]])  # fmt: skip
        v = np.vstack(
            [np.c_[ring, np.full(len(ring), -0.01)], np.c_[ring, np.full(len(ring), 0.01)]]
        )
        wedges.append((v, None))
    D = sweep.candidate_directions(64, None)
    prm = sweep.SweepParams()
    sweep._LAST.clear()
    valid, retract = sweep.evaluate_directions(wedges, pieces_o, np.eye(4), D, prm)
    v_ref = np.ones(len(D), bool)
    s_ref = np.zeros(len(D))
    for vb, _ in wedges:
        n, h = _qhull(vb, pin)
        d0 = max(h.min(), 0.0)
        lo, hi = sweep._ray_intervals(n, h - max(prm.contact_tol, d0) - sweep._TOL_EPS, D)
        nlo, nhi = sweep._ray_intervals(n, h + prm.clear_gap, D)
        v_ref &= ~(hi > lo)
        s_ref = np.where(nhi >= nlo, np.maximum(s_ref, nhi), s_ref)
    r_ref = np.maximum(s_ref + prm.retract_extra, prm.retract_min)
    assert np.array_equal(valid, v_ref)
    assert valid[4] and valid[5] and not valid[0]  # out along the bore's axis only
    assert np.allclose(retract, r_ref, rtol=0, atol=1e-9)
    sweep._LAST.clear()


def test_a_flat_piece_is_refused():
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float64) * 0.01
    with pytest.raises(BuildError, match="degenerate convex piece"):
        gauss(flat)


def test_cross_and_arcs_are_numpys_bit_for_bit():
    """edge_planes' own cross product and a map's cached arc normals: np.cross's bits."""
    rng = np.random.default_rng(7)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(500, 3)) * 1e-3
    assert np.array_equal(_cross(a, b), np.cross(a, b))
    g = gauss(rng.normal(size=(40, 3)))
    ref = np.cross(-g.b, -g.a)  # as edge_planes took the other piece's: d x c
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert len(g.arcs) and np.array_equal(g.arcs, ref) and g.arcs is g.arcs
