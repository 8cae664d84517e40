"""Exact mesh contact (graspdb/geometry/exact_contact.py) and the CAD contact tolerance of the
relative-pose check (issue 21, item 2), on generated CAD-like curved parts: 128-sided
pins in round bores with 0.05 mm radial clearance."""

from __future__ import annotations

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from assets.parts.make_parts import _box, _mesh
from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.exact_contact import ExactMesh, mesh_contact
from graspdb.geometry.sweep import check_relative, penetration_depth

SEGMENTS = 128  # as finely tessellated as CAD exports
R = 0.004  # [m] pin radius
CLEAR = 5e-5  # [m] radial clearance of the bore


def cylinder(radius: float, height: float, z0: float = 0.0) -> m3d.Manifold:
    return m3d.Manifold.cylinder(height, radius, radius, SEGMENTS).translate((0.0, 0.0, z0))


def pin(length: float = 0.05, radius: float = R) -> trimesh.Trimesh:
    """A round pin standing on z = 0."""
    return _mesh(cylinder(radius, length))


def socket(
    radius: float = R + CLEAR, size: float = 0.03, height: float = 0.02, blind: float | None = None
) -> trimesh.Trimesh:
    """A size x size x height block with a round bore of ``radius``: through, or blind
    ``blind`` deep from the top."""
    block = _box([-size / 2, -size / 2, 0.0], [size / 2, size / 2, height])
    if blind is None:
        return _mesh(block - cylinder(radius, height + 0.02, -0.01))
    return _mesh(block - cylinder(radius, blind + 0.01, height - blind))


def _T(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


@pytest.fixture(scope="module")
def through():
    s, p = socket(), pin()
    return s, p, ExactMesh(s.vertices, s.faces), ExactMesh(p.vertices, p.faces)


def test_signed_distance_matches_trimesh(through):
    s, _, A, _ = through
    pts = s.bounds[0] + np.random.default_rng(0).random((400, 3)) * (s.bounds[1] - s.bounds[0])
    ref = trimesh.proximity.signed_distance(s, pts)  # positive inside, as ours
    np.testing.assert_allclose(A.signed(pts), ref, atol=1e-5)
    assert (np.sign(A.signed(pts)) == np.sign(ref)).mean() > 0.99


def test_a_pin_in_a_bore_with_005_mm_clearance_is_apart(through):
    _, _, A, B = through
    c = mesh_contact(A, B, _T(z=-5e-5))  # 0.05 mm below the socket's bottom
    assert c.depth == 0.0 and c.is_contact
    assert c.gap == pytest.approx(CLEAR, abs=2e-6)


@pytest.mark.parametrize("angle", [0.0, 2.1])
def test_a_pin_pushed_into_the_wall_is_measured(through, angle):
    """Pushed 0.3 mm off the axis (any way): 0.25 mm into the wall, refused; 0.1 mm off
    (0.05 mm into it): contact."""
    _, _, A, B = through
    d = np.array([np.cos(angle), np.sin(angle)])
    deep = mesh_contact(A, B, _T(*(3e-4 * d)))
    assert deep.depth == pytest.approx(2.5e-4, abs=1e-5) and not deep.is_contact
    assert deep.into == (1, 0)  # the pin's surface inside the socket
    near = mesh_contact(A, B, _T(*(1e-4 * d)))
    assert near.depth == pytest.approx(5e-5, abs=1e-5) and near.is_contact
    assert near.upper <= tol.CAD_CONTACT_TOL


def test_a_pin_on_the_floor_of_a_blind_bore_is_contact():
    s, p = socket(blind=0.015), pin()
    floor = 0.02 - 0.015
    c = mesh_contact(ExactMesh(s.vertices, s.faces), ExactMesh(p.vertices, p.faces), _T(z=floor))
    assert c.is_contact and c.depth < 1e-6
    # 0.2 mm into the floor: refused, with the depth
    c = mesh_contact(
        ExactMesh(s.vertices, s.faces), ExactMesh(p.vertices, p.faces), _T(z=floor - 2e-4)
    )
    assert c.depth == pytest.approx(2e-4, abs=1e-5) and not c.is_contact


def test_bulging_pieces_are_no_false_interference(through):
    """The socket's convex hull as its only piece fills the bore (as coacd's pieces do,
    by less): the pieces 'interpenetrate' by millimetres, the meshes do not."""
    s, p, _, _ = through
    hull = [(np.asarray(s.convex_hull.vertices), np.asarray(s.convex_hull.faces))]
    pins = [(np.asarray(p.convex_hull.vertices), np.asarray(p.convex_hull.faces))]
    meshes = ((s.vertices, s.faces), (p.vertices, p.faces))
    assert penetration_depth(hull, pins, _T()) > 3e-3
    with pytest.raises(BuildError, match="interpenetrate"):
        check_relative(hull, pins, _T(), names=("socket", "pin"))  # pieces only: as before
    assert check_relative(hull, pins, _T(), names=("socket", "pin"), meshes=meshes) == 0.0
    with pytest.raises(BuildError) as e:
        check_relative(hull, pins, _T(x=3e-4), names=("socket", "pin"), meshes=meshes)
    msg = str(e.value)
    assert (
        "socket and pin interpenetrate by 0.25 mm" in msg and "pin's surface inside socket" in msg
    )


def test_random_offsets_depth_is_the_offset_less_the_clearance(through):
    """A family of random sideways offsets: the measured depth is |offset| - clearance
    (the bore and the pin are round to 0.1 %), and never a false interference."""
    _, _, A, B = through
    rng = np.random.default_rng(7)
    for _ in range(3):
        r = rng.uniform(0.0, 4e-5)  # inside the clearance: apart
        a = rng.uniform(0, 2 * np.pi)
        c = mesh_contact(A, B, _T(r * np.cos(a), r * np.sin(a), rng.uniform(-1e-3, 1e-3)))
        assert c.depth == 0.0 and c.gap > 0
    r, a = rng.uniform(2e-4, 4e-4), rng.uniform(0, 2 * np.pi)
    c = mesh_contact(A, B, _T(r * np.cos(a), r * np.sin(a)))
    assert c.depth == pytest.approx(r - CLEAR, abs=1.5e-5)


def test_format_2_assembled_poses_are_measured_on_the_meshes(through):
    """graspdb-task/2: check_assembly with the meshes takes the pin in the bore as
    contact though the socket's hull (its only piece) fills the bore; 0.3 mm off the axis
    is refused with the measured depth."""
    from graspdb.errors import TaskError
    from graspdb.sequences.assembled import check_assembly

    s, p, _, _ = through
    pieces = [
        [(np.asarray(m.convex_hull.vertices), np.asarray(m.convex_hull.faces))] for m in (s, p)
    ]
    meshes = [(s.vertices, s.faces), (p.vertices, p.faces)]
    names = ["socket", "pin"]
    with pytest.raises(TaskError, match="interpenetrate"):
        check_assembly(names, pieces, [_T(), _T()], [0.0, 0.0])  # pieces only: as before
    check_assembly(names, pieces, [_T(), _T()], [0.0, 0.0], meshes=meshes)
    with pytest.raises(TaskError, match=r"interpenetrate by 0\.25 mm .*measured on the meshes"):
        check_assembly(names, pieces, [_T(), _T(x=3e-4)], [0.0, 0.0], meshes=meshes)
