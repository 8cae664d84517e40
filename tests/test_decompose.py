"""graspdb.geometry.decompose: exact convex pieces, their measured error, the coacd fallback."""

from __future__ import annotations

import manifold3d as m3d  # a required dependency: a missing one fails, never skips
import numpy as np
import pytest
import trimesh

from assets.parts.make_parts import bore_block, make_parts
from graspdb import tolerances as tol
from graspdb.geometry.decompose import (
    _hull_samples,
    _near_convex,
    _own_faces,
    decompose,
    exact_pieces,
    piece_error,
    reflex_edges,
)
from graspdb.geometry.surface_distance import all_within

pytestmark = pytest.mark.slow  # exact convex pieces of fine meshes


@pytest.fixture(scope="module")
def parts():
    return make_parts()


@pytest.mark.parametrize(
    "name, n_min, n_max",
    [("l_block", 2, 2), ("socket", 4, 5), ("channel", 3, 6), ("cup", 40, 80)],
)
def test_exact_pieces_cover_the_part_and_nothing_else(parts, name, n_min, n_max):
    mesh = parts[name]
    d = decompose(mesh)
    assert d.method == "exact" and n_min <= len(d.pieces) <= n_max
    # float32 vertices (as an STL stores them) put the facets a few micrometres off plane
    assert d.excess <= 2e-5 and d.deficit < 1e-6
    # the pieces' volumes add up to the part's (they are its cells, disjoint)
    vol = sum(trimesh.Trimesh(v, f).volume for v, f in d.pieces)
    assert vol == pytest.approx(mesh.volume, rel=1e-4)
    for v, f in d.pieces:  # each piece convex
        h = trimesh.Trimesh(v, f)
        assert h.is_convex


def test_a_bore_of_48_sides_is_exact_to_a_micrometre():
    mesh = bore_block(0.01)
    d = decompose(mesh)
    assert d.method == "exact" and d.excess <= 2e-6 and d.deficit < 1e-9
    assert len(reflex_edges(mesh)[0]) > 48  # the bore's sides and its floor's rim


def test_a_convex_part_is_its_own_hull(parts):
    d = decompose(parts["block"])
    assert d.method == "hull" and len(d.pieces) == 1 and d.excess == d.deficit == 0.0


def test_deterministic(parts):
    a, b = decompose(parts["cup"]), decompose(parts["cup"])
    assert len(a.pieces) == len(b.pieces)
    for (va, fa), (vb, fb) in zip(a.pieces, b.pieces, strict=True):
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_array_equal(fa, fb)


def test_too_many_reflex_edges_falls_back_to_coacd_and_measures_it(parts, monkeypatch):
    monkeypatch.setattr(tol, "DECOMPOSE_MAX_REFLEX", 0)
    monkeypatch.setattr(tol, "PIECE_EXCESS_TARGET", 1.0)  # one coacd run is enough here
    assert exact_pieces(parts["socket"]) is None
    d = decompose(parts["socket"])
    assert d.method.startswith("coacd t=")
    # measured both ways, and the measure agrees with an independent one at the vertices
    excess, deficit = piece_error(parts["socket"], d.pieces)
    assert (excess, deficit) == (d.excess, d.deficit)
    V = np.vstack([v for v, _ in d.pieces])
    sd = trimesh.proximity.signed_distance(parts["socket"], V)
    assert d.excess >= -sd.min() - 1e-9


def test_piece_error_sees_a_bulge_and_a_gap(parts):
    mesh = parts["socket"]
    hull = mesh.convex_hull
    e, d = piece_error(mesh, [(np.asarray(hull.vertices), np.asarray(hull.faces))])
    assert 0.005 < e <= 0.011 + 1e-9  # the hull fills the 22 mm hole (11 mm at its centre)
    assert d < 1e-9
    lo = np.asarray(mesh.vertices)[:, 2].min()
    half = mesh.slice_plane([0, 0, 0.02], [0, 0, -1], cap=True)  # the lower half only
    e, d = piece_error(
        mesh, [(np.asarray(half.convex_hull.vertices), np.asarray(half.convex_hull.faces))]
    )
    assert d == pytest.approx(0.02, abs=1e-3) and lo == 0.0  # the upper 20 mm uncovered


def _cad_pair(segments: int = 96):
    from bench.cad_pair import plug, socket

    return plug(segments=segments), socket(segments=segments)


def test_a_fine_tessellation_has_reflex_edges():
    """Small faces of a fine CAD tessellation are not slivers because the mesh has a long
    edge elsewhere: the fillet under the pin's head is reflex (it was taken as convex,
    its hull 2.6 mm proud of the shaft)."""
    pin, _ = _cad_pair()
    assert len(reflex_edges(pin)[0]) >= 96 * 8


@pytest.mark.parametrize("which", [0, 1])
def test_curved_cad_parts_get_exact_pieces_within_the_target(which):
    """A headed pin and a block with a chamfered bore (96 facets around): split at their
    reflex edges until each piece's hull is within DECOMPOSE_NEAR_CONVEX of it, with no
    coacd; the measured excess meets the target, the pieces are disjoint cells."""
    mesh = _cad_pair()[which]
    d = decompose(mesh)
    assert d.method == "exact"
    assert d.excess <= tol.PIECE_EXCESS_TARGET and d.deficit < 1e-6
    assert len(d.pieces) <= tol.DECOMPOSE_MAX_PIECES
    vol = sum(trimesh.Trimesh(v, f).volume for v, f in d.pieces)
    assert vol == pytest.approx(mesh.volume, rel=2e-3)  # hulls of near-convex cells
    again = decompose(mesh)
    assert [p[0].tobytes() for p in again.pieces] == [p[0].tobytes() for p in d.pieces]


def test_piece_excess_agrees_with_trimesh_signed_distance(parts):
    """The excess measure (exact distances, sign from the closest face or the winding
    number) equals trimesh's signed distance on the same points."""
    from graspdb.geometry.piece_error import _largest_outside

    mesh = parts["socket"]
    rng = np.random.default_rng(3)
    lo, hi = mesh.bounds
    pts = rng.uniform(lo - 0.005, hi + 0.005, size=(400, 3))
    sd = trimesh.proximity.signed_distance(mesh, pts)
    want = max(0.0, float(-sd.min()))
    assert _largest_outside(mesh, pts) == pytest.approx(want, abs=1e-9)


def _plate(size, thick, bores, sides):
    """A square plate (size x size x thick [m], centred) with through-bores (x, y, r) of
    ``sides`` facets, exact (manifold3d, float64)."""
    solid = m3d.Manifold.cube((size, size, thick), center=True)
    for x, y, r in bores:
        solid = solid - m3d.Manifold.cylinder(2 * thick, r, r, sides, center=True).translate(
            (x, y, 0.0)
        )
    out = solid.to_mesh64()
    return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))


def test_plates_with_small_bores_are_not_their_hulls():
    """Large plates with 2-4 small bores (the issue's 200 mm plate with four 7 mm bores,
    and random ones): the hull's grid samples miss most bores, the bores' loops do not."""
    missed = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        n = 4 if seed == 0 else int(rng.integers(2, 5))
        size, r = (0.2, np.full(n, 0.0035)) if seed == 0 else (
            rng.uniform(0.2, 0.3), rng.uniform(0.002, 0.004, n)
        )  # fmt: skip
        xy = np.array([[-0.07, -0.07], [0.07, -0.07], [-0.07, 0.07], [0.07, 0.07]])
        if seed:
            xy = rng.uniform(-0.35, 0.35, (n, 2)) * size
        mesh = _plate(size, float(rng.uniform(0.005, 0.015)), np.c_[xy[:n], r], 48)
        assert mesh.is_watertight
        hull = mesh.convex_hull
        grid = _hull_samples(hull, ~_own_faces(hull, mesh))
        missed += all_within(mesh.triangles, grid, tol.DECOMPOSE_NEAR_CONVEX)
        assert not _near_convex(mesh), seed
    assert missed >= 4  # the grid alone would have taken most of them as their hulls


def test_the_pieces_of_a_plate_leave_its_bores_open():
    bores = [(x, y, 0.0035) for x in (-0.02, 0.02) for y in (-0.02, 0.02)]
    mesh = _plate(0.06, 0.008, bores, 12)
    d = decompose(mesh)
    assert d.method == "exact" and d.excess <= 1e-6 and d.deficit < 1e-9
    vol = sum(trimesh.Trimesh(v, f).volume for v, f in d.pieces)
    assert vol == pytest.approx(mesh.volume, rel=1e-6)  # the hull is 4 % more
    axis = np.array([[x, y, z] for x, y, _ in bores for z in (-0.003, 0.0, 0.003)])
    for v, f in d.pieces:  # no piece holds a point of a bore's axis
        h = trimesh.Trimesh(v, f)
        inside = (
            axis @ h.face_normals.T - np.einsum("ij,ij->i", h.face_normals, h.triangles[:, 0]) < 0
        ).all(axis=1)
        assert not inside.any()
