"""planner/sim/seams.py: each convex piece grown across its seams, never out of the part.

The grown pieces are what MuJoCo collides: a piece that grows out of the part (into a
hole) would collide where the part has nothing, as the frame's crossbar did with its
pins. Checked on the bundled parts with seams (exact pieces), densely sampled.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from graspdb.geometry.decompose import decompose
from graspdb.parts.part import load_part
from planner.sim.seams import grown_pieces
from tests.conftest import ROOT

PARTS = ROOT / "assets" / "parts"


def _hull_points(W: np.ndarray, per_mm2: float, rng) -> np.ndarray:
    """Random points on the hull of W, about per_mm2 a square millimetre."""
    tri = W[ConvexHull(W).simplices]  # (t, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    out = []
    for t, a in zip(tri, area, strict=True):
        b = rng.dirichlet([1.0, 1.0, 1.0], size=max(3, int(a * 1e6 * per_mm2)))
        out.append(b @ t)
    return np.vstack(out)


@pytest.mark.parametrize("name", ["crossbar", "l_block", "socket", "channel", "post"])
def test_grown_pieces_stay_inside_the_part(name):
    part = load_part(PARTS / f"{name}.stl")
    mesh = trimesh.Trimesh(part.vertices, part.faces, process=False)
    pieces = decompose(mesh).pieces
    grown = grown_pieces(pieces, part.vertices, part.faces)
    assert len(grown) == len(pieces)
    rng = np.random.default_rng(0)
    for (V, _), W in zip(pieces, grown, strict=True):
        pts = _hull_points(np.asarray(W), 0.5, rng)
        # trimesh's signed distance is positive inside: no point more than 10 um outside
        assert trimesh.proximity.signed_distance(mesh, pts).min() > -1e-5, name
        # and every grown piece still holds the stored one
        eq = ConvexHull(W).equations
        assert (np.asarray(V) @ eq[:, :3].T + eq[:, 3] <= 1e-9).all()


def test_pieces_grow_where_the_part_has_room():
    """The L block's two pieces meet at a seam across its full width: both grow by the
    whole overlap (what keeps a pad next to the seam from pushing the part sideways)."""
    part = load_part(PARTS / "l_block.stl")
    mesh = trimesh.Trimesh(part.vertices, part.faces, process=False)
    pieces = decompose(mesh).pieces
    grown = grown_pieces(pieces, part.vertices, part.faces)
    for (V, _), W in zip(pieces, grown, strict=True):
        vol = ConvexHull(np.asarray(W)).volume - ConvexHull(np.asarray(V)).volume
        assert vol > 1e-8  # at least 10 mm^3 more: grown across its seam
