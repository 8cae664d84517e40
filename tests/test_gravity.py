"""graspdb.offers.gravity: support and tipping, on boxes whose answers are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from graspdb import tolerances as tol
from graspdb.offers.gravity import assembly_tips, rest, surface_points
from graspdb.transforms import translation
from tests.conftest import box_piece


def _box(lo, hi):
    v, f = box_piece(lo, hi)
    return v, f, [(v, f)]


BLOCK = _box([-0.01, -0.01, 0.0], [0.01, 0.01, 0.02])  # 20 mm cube, origin at its foot
PLATE = _box([-0.05, -0.05, 0.0], [0.05, 0.05, 0.01])  # 10 mm thick plate
COM = np.array([0.0, 0.0, 0.01])


def _rest(pose, supports, table=0.0):
    v, f, _ = BLOCK
    return rest(v, COM, pose, supports, table, surface_points(v, f, 500))


def test_on_a_plate_it_stays():
    r = _rest(translation(0, 0, 0.01), [(PLATE[2], np.eye(4))])
    assert r.supported and r.stable and r.drop == pytest.approx(0.0, abs=1e-9)
    assert r.margin == pytest.approx(0.01, abs=1e-6)  # the cube's own footprint
    assert r.why("B", "neither the table nor A") is None


def test_above_anything_it_falls_by_how_much():
    r = _rest(translation(0, 0, 0.015), [(PLATE[2], np.eye(4))])  # 5 mm above the plate
    assert not r.supported and r.drop == pytest.approx(0.005, abs=1e-9)
    assert "would fall" in r.why("B", "neither the table nor A") and "5.0 mm" in r.why("B", "x")
    # a gap the checker would accept (under 2 mm) is not enough for us: 1.5 mm at most
    assert _rest(translation(0, 0, 0.0114), [(PLATE[2], np.eye(4))]).supported
    assert not _rest(translation(0, 0, 0.0116), [(PLATE[2], np.eye(4))]).supported
    # nothing under it at all, no table either
    r = _rest(translation(0.2, 0, 0.05), [(PLATE[2], np.eye(4))], table=None)
    assert math.isinf(r.drop) and "nothing is under it" in r.why("B", "x")


def test_over_an_edge_it_tips():
    # the cube's centre 3 mm past the plate's edge: it rests on 7 mm of its footprint
    r = _rest(translation(0.053, 0, 0.01), [(PLATE[2], np.eye(4))], table=None)
    assert r.supported and not r.stable
    # the support polygon is sampled: a little smaller than the true one, on the safe side
    assert -0.004 < r.margin <= -0.003
    assert "would tip" in r.why("B", "A") and "mm outside" in r.why("B", "A")


def test_the_table_holds_it_through_a_hole():
    """A peg standing in a through-hole rests on the table, not on the socket."""
    ring = [box_piece([-0.03, -0.03, 0], [-0.011, 0.03, 0.04])]
    r = _rest(translation(0, 0, 0.0), [(ring, np.eye(4))])
    assert r.supported and r.stable


def test_an_assembly_tips_over_its_base():
    v, _, _ = PLATE
    heavy = (np.array([0.0, 0.0, 0.05]), 1e-3, translation(0.2, 0.0, 0.0))  # far out
    light = (np.array([0.0, 0.0, 0.005]), 1e-4, np.eye(4))
    assert assembly_tips([light, heavy], v, np.eye(4)) < tol.REST_MARGIN
    assert assembly_tips([light], v, np.eye(4)) == pytest.approx(0.05, abs=1e-9)


def test_a_support_above_does_not_hold_it():
    """Touching the underside of a plate (the plate above the cube) is not resting on it:
    the cube falls to the table, 30 mm below."""
    r = _rest(translation(0, 0, 0.03), [(PLATE[2], translation(0, 0, 0.05))])
    assert not r.supported and r.drop == pytest.approx(0.03, abs=1e-9)
    # and the plate held just under the cube's foot still holds it
    assert _rest(translation(0, 0, 0.03), [(PLATE[2], translation(0, 0, 0.02))]).supported
