"""Exact sweeps on the meshes (graspdb/geometry/exact_sweep.py, issue 21 item 2): a part whose
convex pieces bulge past CAD_CONTACT_TOL (coacd's) is swept against its mate on the
meshes, certified along the whole line. A 128-sided pin in a bore with 0.05 mm
clearance, the socket forced onto the coacd path (2.4 mm excess), is inserted; the same
pin 0.3 mm too thick is refused with the measured depth; a path that grazes a ridge by
0.2 mm half-way, with both ends clear, is refused."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import fcl  # an independent cross-check of the certified lines (docs/internals.md)
import manifold3d as m3d
import numpy as np
import pytest

from assets.parts.make_parts import _mesh
from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.geometry.decompose import decompose
from graspdb.geometry.exact_contact import cached_contact
from graspdb.geometry.exact_sweep import line_sweep, needs_exact, pair_directions
from graspdb.geometry.sweep import check_relative, evaluate_directions
from graspdb.grippers.gripper import load_gripper
from graspdb.offers.grasps import plan_grasps
from graspdb.offers.placements import grasps_clearing_table, stable_placements
from graspdb.pairs.assembly import assembly_rows
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.sequences.disassembly import DisassemblyParams
from graspdb.sequences.removal import Removals
from graspdb.store.records import CandidateStatus
from tests.test_exact_contact import _T, CLEAR, SEGMENTS, R, cylinder, pin, socket

pytestmark = pytest.mark.slow  # certified sweeps of fine meshes

UP, DOWN = np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]])
FOOT = -5e-5  # the pin's foot 0.05 mm below the socket's bottom: both on the table


@dataclass
class _Part:
    """A PartLike (graspdb.pairs.pairparams) with its pieces' measured excess."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    com: np.ndarray
    volume: float
    pieces_excess: float

    @property
    def geometry_sha256(self) -> str:
        return hashlib.sha256(self.vertices.tobytes() + self.faces.tobytes()).hexdigest()


def _part(name, mesh, excess) -> _Part:
    V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    return _Part(name, V, F, np.asarray(mesh.center_mass), float(mesh.volume), excess)


def _fcl_meets(a, b, T: np.ndarray, d: np.ndarray, s_max: float, step: float = 5e-5):
    """The s in [0, s_max] (at ``step``) at which python-fcl finds meshes a and b, b at T
    moved by s d, intersecting (their surfaces cross)."""

    def obj(m):
        bvh = fcl.BVHModel()
        bvh.beginModel(len(m.vertices), len(m.faces))
        bvh.addSubModel(np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64))
        bvh.endModel()
        return fcl.CollisionObject(bvh)

    A, B = obj(a), obj(b)
    out = []
    for s_ in np.arange(0.0, s_max, step):
        B.setTransform(fcl.Transform(T[:3, :3], T[:3, 3] + s_ * d))
        if fcl.collide(A, B, fcl.CollisionRequest(), fcl.CollisionResult()):
            out.append(float(s_))
    return out


@pytest.fixture(scope="module")
def coacd_socket():
    """The socket's pieces from coacd (the exact split forbidden, one coarse run: 4 s)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tol, "DECOMPOSE_MAX_REFLEX", 0)
        mp.setattr(tol, "DECOMPOSE_SECONDS", 0.0)
        s = socket()
        dec = decompose(s, threshold=0.3)
    assert dec.method.startswith("coacd") and dec.excess > 1e-3  # millimetres of bulge
    return s, dec


def test_only_pieces_past_the_bound_take_the_exact_path():
    assert not needs_exact(3e-5, 0.0, None)  # exact pieces: the pieces' sweep
    assert needs_exact(0.0, 2.4e-3)


def test_a_pin_with_005_mm_clearance_in_a_coacd_socket_is_inserted(coacd_socket):
    """The meshes accept up and down along the bore's axis (no false interference) and
    nothing else (the pieces' sweep accepted a real collision)."""
    s, dec = coacd_socket
    p = pin()
    T = _T(z=FOOT)
    D = np.vstack([UP, DOWN, [[1.0, 0, 0], [0, 0.6, 0.8]]])
    params = AssemblyParams()
    pieces_p = [(np.asarray(p.vertices), np.asarray(p.faces))]
    valid, _ = evaluate_directions(dec.pieces, pieces_p, T, D, params)
    # what the pieces' sweep said: their assembled overlap (millimetres) is its allowance,
    # so it lets the pin out at 37 degrees off the axis, through the bore's wall
    assert valid[3]
    meshes = ((s.vertices, s.faces), (p.vertices, p.faces), T, "A")
    valid, retract = evaluate_directions(dec.pieces, pieces_p, T, D, params, exact=meshes)
    assert valid.tolist() == [True, True, False, False]
    # python-fcl agrees: up the bore nothing meets, at 37 degrees the wall is met
    assert _fcl_meets(s, p, T, D[0], 0.03, step=2e-4) == []
    assert _fcl_meets(s, p, T, D[3], 0.005, step=2e-4)
    # up: past the socket's top (20 mm) by the clear gap and the extra travel
    assert retract[0] >= 0.02 - FOOT + params.clear_gap + params.retract_extra - 1e-9


def test_its_candidate_has_the_insertion(coacd_socket):
    """The whole pair build (assembly_rows) on the coacd path: accepted candidates, the
    socket as the base, the pin inserted along the table normal."""
    s, dec = coacd_socket
    p = pin()
    grip = load_gripper("panda_hand")
    A, B = _part("socket", s, dec.excess), _part("pin", p, 0.0)
    pl_a, pl_b = stable_placements(s, A.com), stable_placements(p, B.com)
    pieces_b = [(B.vertices, B.faces)]
    g_a = plan_grasps(s, A.com, dec.pieces, grip, n_samples=150, placements=pl_a.part_in_table)
    g_b = plan_grasps(p, B.com, pieces_b, grip, n_samples=150, placements=pl_b.part_in_table)
    clear_a = grasps_clearing_table(pl_a, g_a, grip)
    clear_b = grasps_clearing_table(pl_b, g_b, grip)
    rows = assembly_rows(
        A, B, _T(z=FOOT), grip, pl_a, pl_b, g_a, g_b, clear_a, clear_b, dec.pieces, pieces_b,
        AssemblyParams(n_directions=8),
    )  # fmt: skip
    ok = [c for c in rows.candidates if c.status is CandidateStatus.OK and c.base == "A"]
    assert ok, [c.reason for c in rows.candidates]
    up = [c for c in ok if np.allclose(c.direction, [0, 0, 1], atol=1e-9)]
    assert up and len(up[0].other_grasps)
    assert not any("insertion direction" in c.reason for c in rows.candidates if c.base == "A")


def test_the_same_pin_03_mm_too_thick_is_refused_with_its_depth(coacd_socket):
    s, dec = coacd_socket
    thick = _mesh(cylinder(R + CLEAR + 3e-4, 0.05))
    pieces = [(np.asarray(thick.vertices), np.asarray(thick.faces))]
    with pytest.raises(BuildError) as e:
        check_relative(
            dec.pieces, pieces, _T(z=FOOT), names=("socket", "pin"),
            meshes=((s.vertices, s.faces), (thick.vertices, thick.faces)),
        )  # fmt: skip
    msg = str(e.value)
    assert "socket and pin interpenetrate by 0.30 mm" in msg, msg
    assert "measured on the meshes: pin's surface inside socket" in msg


def _ridged_socket(into: float) -> tuple:
    """The socket with a 1 mm ring at 14-15 mm height that narrows the bore by ``into``
    [m] beyond the clearance, and a 5 mm pin resting in the bore's lower part (z 2-7 mm,
    touching nothing)."""
    s = socket()
    ring = m3d.Manifold.cylinder(
        1e-3, R + 2 * CLEAR, R + 2 * CLEAR, SEGMENTS
    ) - m3d.Manifold.cylinder(1e-3, R - into, R - into, SEGMENTS)
    ridged = _mesh(m3d.Manifold(m3d.Mesh64(  # the socket as a manifold, plus the ring
        vert_properties=np.ascontiguousarray(s.vertices, np.float64),
        tri_verts=np.ascontiguousarray(s.faces, np.uint64),
    )) + ring.translate((0.0, 0.0, 0.014)))  # fmt: skip
    return ridged, pin(length=0.005), _T(z=0.002)


def test_a_path_that_grazes_a_ridge_half_way_is_refused():
    """The pin leaves upwards through a ring 0.2 mm into its path (both ends of the path
    are clear: only a continuous check sees it) and downwards freely."""
    s, p, T = _ridged_socket(2e-4)
    ls = line_sweep((s.vertices, s.faces), (p.vertices, p.faces), T, np.vstack([UP, DOWN]))
    up, down = 0, 1
    assert np.isfinite(ls.hit[up]) and not np.isfinite(ls.hit[down])
    # the pin's top (7 mm) meets the ring (14 mm) after about 7 mm
    assert 0.007 - tol.CAD_CONTACT_TOL - CLEAR <= ls.hit[up] <= 0.009
    # refused on a real point deeper than the bound (the first found), never deeper
    # than the ring reaches into the path
    assert tol.CAD_CONTACT_TOL < ls.depth[up] <= 2e-4 + tol.CAD_CONTACT_RESOLUTION
    # the ends: at the start and above the socket (the retracted pose) they are apart
    for z in (0.002, 0.025):
        c = cached_contact(s.vertices, s.faces, p.vertices, p.faces, _T(z=z))
        assert c.depth == 0.0 and c.gap > 0.0
    assert ls.uncertified == 0


def test_a_ring_within_the_clearance_lets_it_pass():
    """The same ring only 0.04 mm into the bore's clearance (0.01 mm from the pin's path):
    certified free all along, no hit."""
    s, p, T = _ridged_socket(-4e-5)
    ls = line_sweep((s.vertices, s.faces), (p.vertices, p.faces), T, UP)
    assert not np.isfinite(ls.hit[0]) and ls.uncertified == 0


def test_the_two_base_choices_ask_the_same_question(coacd_socket):
    """Pin as the base: the socket leaving it downwards is the pin leaving upwards."""
    s, _ = coacd_socket
    p = pin()
    a, b = (s.vertices, s.faces), (p.vertices, p.faces)
    va, ra = pair_directions(a, b, _T(z=FOOT), UP, AssemblyParams(), base="A")
    vb, rb = pair_directions(a, b, _T(z=FOOT), DOWN, AssemblyParams(), base="B")
    assert va.tolist() == vb.tolist() == [True]
    assert ra.tolist() == rb.tolist()


@dataclass
class _Seq:
    record: _Part
    pieces: list
    grasps: object = None
    placements: object = None
    grasps_key: str = ""

    @property
    def name(self) -> str:
        return self.record.name


def test_a_format_2_removal_runs_on_the_meshes(coacd_socket):
    """Removals.pair with the coacd socket: the pin leaves up and down, not sideways
    (the pieces' sweep blocks all four)."""
    s, dec = coacd_socket
    p = pin()
    parts = [
        _Seq(_part("socket", s, dec.excess), dec.pieces),
        _Seq(_part("pin", p, 0.0), [(np.asarray(p.vertices), np.asarray(p.faces))]),
    ]
    D = np.vstack([UP, DOWN, [[1.0, 0, 0]], [[0, -1.0, 0]]])
    grip = load_gripper("panda_hand")
    rem = Removals(parts, [np.eye(4), _T(z=FOOT)], grip, DisassemblyParams(), D)
    hit, _, _ = rem.pair(1, 0)  # the pin moving, the socket in place
    assert np.isinf(hit).tolist() == [True, True, False, False]
    hit_s, _, _ = rem.pair(0, 1)  # the socket moving off the pin: the same lines
    assert np.isinf(hit_s).tolist() == [True, True, False, False]


@pytest.mark.parametrize("seed", [0, 1])
def test_tilted_lines_out_of_random_bores_match_the_geometry(seed):
    """A family: a 128-sided pin in a bore of random clearance (0.05-0.5 mm), leaving
    along a line tilted so that its foot shifts by l sideways by the time it clears the
    bore's top (20.05 mm of travel up). The rim then sits l - clearance into the wall: a
    line with l - c = -0.03 mm (never touching) is free, one with l - c = 0.13-0.2 mm
    (deeper than the bound only for the last few millimetres) is refused on a real point
    between the bound and l - c deep."""
    rng = np.random.default_rng(seed)
    c = float(rng.uniform(5e-5, 5e-4))
    s, p = socket(radius=R + c), pin()
    az = rng.uniform(0.0, 2 * np.pi)
    D = []
    into = float(rng.uniform(1.3e-4, 2e-4))  # past the bound: only near the bore's top
    for shift in (c - 3e-5, c + into):
        theta = np.arctan(shift / (0.02 - FOOT))
        D.append([np.sin(theta) * np.cos(az), np.sin(theta) * np.sin(az), np.cos(theta)])
    ls = line_sweep((s.vertices, s.faces), (p.vertices, p.faces), _T(z=FOOT), np.array(D))
    assert not np.isfinite(ls.hit[0]), (c, ls)
    assert np.isfinite(ls.hit[1]) and tol.CAD_CONTACT_TOL < ls.depth[1] <= into + 2e-5, (c, ls)
    assert ls.uncertified == 0
    # python-fcl, every 0.05 mm: the free line never meets the bore, the refused one does
    # (from where the pin first touches the wall, before the refused point)
    assert _fcl_meets(s, p, _T(z=FOOT), np.array(D[0]), 0.025) == []
    met = _fcl_meets(s, p, _T(z=FOOT), np.array(D[1]), 0.025)
    assert met and met[0] <= ls.hit[1]
