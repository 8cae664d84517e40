"""Solids and poses of the generated task families (``assets/families.py``).

Solids by manifold3d (watertight by construction) from exact polygons, the two ways a
CAD export is broken (missing faces, crossing shells), and random resting poses at random
spots in the arm's reach, apart from each other.
"""

from __future__ import annotations

import functools
import math

import manifold3d as m3d
import numpy as np
import trimesh

from assets.parts.make_parts import _box as box
from assets.parts.make_parts import _mesh as to_mesh
from assets.random_tasks import REACH, SPREAD
from graspdb import tolerances as tol
from graspdb.geometry.support import resting_error
from graspdb.grippers.gripper import load_gripper
from graspdb.offers.placements import stable_placements
from graspdb.transforms import rot_z, translation
from planner.robot.robots import robot_for, robot_spec
from planner.world.collision import World

TABLE = dict(height=0.0, center=[0.5, 0.0], size=[1.0, 1.2])
TABLE_LO, TABLE_HI = np.array([0.0, -0.6]), np.array([1.0, 0.6])
SEPARATION = 0.04  # [m] between footprints (parts and the assembly), room for the fingers
STEP_PINCH = 1e-4  # [m] radius steps of ``lying_pinch_radius``
PINCH_PITCHES = np.radians(np.arange(-30.0, 31.0, 5.0))  # [rad] approach pitched along the pin


# -- solids ----------------------------------------------------------------------------


def polygon(shape: str, size: float, segments: int) -> np.ndarray:
    """(n, 2) section of a prism [m]: ``round`` a regular ``segments``-gon whose flats are
    ``size`` from the centre (its inscribed radius: flats of two of them, one inside the
    other, are exactly the difference apart), a vertex on +x; ``square`` half-side ``size``."""
    if shape == "square":
        return np.array([[-size, -size], [size, -size], [size, size], [-size, size]])
    a = 2 * math.pi * np.arange(segments) / segments
    r = size / math.cos(math.pi / segments)
    return np.c_[np.cos(a), np.sin(a)] * r


def prism(section: np.ndarray, z0: float, z1: float) -> m3d.Manifold:
    return m3d.CrossSection([section]).extrude(z1 - z0).translate((0.0, 0.0, z0))


def socket(outer: np.ndarray, hole: np.ndarray, height: float, floor: float | None):
    """A prism ``outer`` [m] ``height`` tall on z = 0, minus the prism ``hole``: blind on a
    floor ``floor`` thick, or through (``floor`` None)."""
    z0 = -0.01 if floor is None else floor
    return prism(outer, 0.0, height) - prism(hole, z0, height + 0.01)


def open_edges(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    """The mesh without two faces of its largest side wall (a CAD export's gap)."""
    n = np.asarray(mesh.face_normals)
    side = np.flatnonzero(np.abs(n[:, 2]) < 1e-6)
    side = side[np.argsort(-mesh.area_faces[side], kind="stable")][:8]
    drop = rng.choice(side, size=2, replace=False)
    keep = np.setdiff1d(np.arange(len(mesh.faces)), drop)
    return trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)


# [m] how far the crossing tab reaches into the socket's wall. A point inside both shells
# counts as outside for a ray-parity inside test (check-plan's signed distance), so the
# checker measures its convex pieces up to half this beyond the mesh: kept under its
# 0.5 mm bound, as a CAD body's slight overlap is. At 2 mm no threshold of its coacd loop
# met the bound, and it ran all four (over 20 minutes on a 96-sided socket).
TAB_OVERLAP = 0.4e-3


def crossing_tab(solid: m3d.Manifold, half: float, height: float):
    """(broken, intended): the socket and a tab that reaches TAB_OVERLAP into its +x
    wall, as two shells that cross each other (no boolean), and their union."""
    tab = box([half - TAB_OVERLAP, -0.005, 0.0], [half + 0.004, 0.005, 0.6 * height])
    broken = trimesh.util.concatenate([to_mesh(solid), to_mesh(tab)])
    return broken, to_mesh(solid + tab)


# -- poses -----------------------------------------------------------------------------


def spot(rng: np.random.Generator) -> np.ndarray:
    r = rng.uniform(*REACH)
    a = rng.uniform(-SPREAD, SPREAD)
    return np.array([r * math.cos(a), r * math.sin(a)])


def rest_poses(mesh: trimesh.Trimesh, lying: bool = False) -> np.ndarray:
    """(k, 4, 4) resting poses of the part on z = 0: its stable placements (3 mm margin),
    or ``lying``: those of a round pin on its side, which the checker's rule accepts
    (1 mm margin over the points within 1 mm of the table) but a 3 mm margin does not."""
    if not lying:
        return stable_placements(mesh, mesh.center_mass).part_in_table
    ps = stable_placements(mesh, mesh.center_mass, min_margin=0.0)
    side = np.abs(ps.normal[:, 2]) < 1e-6
    V = np.asarray(mesh.vertices)
    ok = [
        T
        for T in ps.part_in_table[side]
        if resting_error(V, mesh.center_mass, T, 0.0, TABLE_LO - 9, TABLE_HI + 9) is None
    ]
    return np.array(ok)


def _circle(V: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, float]:
    xy = (V @ T[:3, :3].T + T[:3, 3])[:, :2]
    c = (xy.min(axis=0) + xy.max(axis=0)) / 2
    return c, float(np.linalg.norm(xy - c, axis=1).max())


def place(rng, parts: dict, circles: list, fixed: dict | None = None) -> dict:
    """World poses of ``parts`` (name -> (mesh, (k, 4, 4) rest poses)): a random rest
    pose, yaw and spot each, every footprint SEPARATION from the others in ``circles``
    (a list of (centre (2,), radius), extended here) and on the table."""
    out = dict(fixed or {})
    for name, (mesh, poses) in parts.items():
        if name in out:
            continue
        V = np.asarray(mesh.vertices)
        for _ in range(500):
            T = translation(*spot(rng), 0.0) @ rot_z(rng.uniform(0, 2 * math.pi))
            T = T @ poses[int(rng.integers(len(poses)))]
            c, r = _circle(V, T)
            inside = np.all(c - r > TABLE_LO) and np.all(c + r < TABLE_HI)
            if inside and all(np.linalg.norm(c - c2) > r + r2 + SEPARATION for c2, r2 in circles):
                circles.append((c, r))
                out[name] = T
                break
        else:
            raise RuntimeError(f"no free spot on the table for {name}")
    return out


def assembly_circle(at: np.ndarray, meshes_assembled: list) -> tuple[np.ndarray, float]:
    """The assembled parts' footprint around ``at`` at any yaw: (at, the largest xy
    distance of their vertices from the base's origin)."""
    r = max(
        float(
            np.linalg.norm((np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3])[:, :2], axis=1).max()
        )
        for m, T in meshes_assembled
    )
    return at, r


@functools.cache
def upright_hold(robot: str, finger: float = 0.004) -> float:
    """[m] the lowest height above the table at which the robot can hold a part standing
    upright with its hand's approach horizontal (the best roll about the approach, the
    pads at ``finger``): the open hand TABLE_CLEARANCE above the table, and so are the
    links rigid with the hand (the wrist: ``World.wrist_in_table``, whatever the arm
    does; the Panda's is 12 mm lower than its hand). A part lying down is stood up by
    such a grasp (taken from above where it lies, the hand along its axis): a lying plug
    shorter than this cannot be turned upright by pick and place, so the generator makes
    lying plugs longer (``assets/families.py``), and turns only sockets at least that
    tall over (``assets.families.turnable``)."""
    spec = robot_spec(robot)
    g = load_gripper(spec.gripper)
    world = World(robot_for(spec, np.eye(4)), TABLE["center"], TABLE["size"], TABLE["height"])
    pc = np.asarray(g.pad_center(finger), dtype=float)
    rolls = np.linspace(0.0, 2 * math.pi, 72, endpoint=False)
    base = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # hand z -> +x
    H = np.repeat(np.eye(4)[None], len(rolls), axis=0)
    for k, a in enumerate(rolls):
        c, s = math.cos(a), math.sin(a)
        H[k, :3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]) @ base
        # the pads' midpoint above the table's centre (its edges far from the wrist)
        H[k, :3, 3] = -H[k, :3, :3] @ pc + [*TABLE["center"], TABLE["height"]]
    lo = -g.min_z(H, finger) + tol.TABLE_CLEARANCE  # (72,) the hand's, per roll
    # the wrist's, per roll, by bisection on the height (it clears above some height)
    clear = world.contact_tol + tol.TABLE_CLEARANCE  # wrist_in_table's margin for 2 mm
    a, b = np.zeros(len(rolls)), np.full(len(rolls), 0.3)
    for _ in range(30):
        mid = (a + b) / 2
        Hm = H.copy()
        Hm[:, 2, 3] += mid
        hit = world.wrist_in_table(Hm, margin=clear)
        a, b = np.where(hit, mid, a), np.where(hit, b, mid)
    return float(np.maximum(lo, b).min())


@functools.cache
def lying_pinch_radius(robot: str) -> float:
    """[m] the smallest radius (on STEP_PINCH steps) of a round pin lying on the table
    whose sides the robot's gripper can pinch with its hand TABLE_CLEARANCE above the
    table: the contacts at the height of the pin's axis (its radius), the closing axis
    horizontal, the approach straight down or pitched along the pin (PINCH_PITCHES), the
    contacts anywhere along the pads (``pad_reach``, PAD_EDGE_MARGIN inside their ends),
    the hand closed on the pin and open by JAW_CLEARANCE. No other grasp of a lying pin
    can stand it up (one on its end faces closes along its axis, which then stands
    vertical), so a thinner lying pin cannot be inserted upright by this gripper
    (``assets/families.py`` draws pins from ``pin_radii``)."""
    g = load_gripper(robot_spec(robot).gripper)
    A = np.asarray(g.hand_axes)  # columns: the grasp frame's x, closing, approach
    for r in np.arange(STEP_PINCH, g.max_finger, STEP_PINCH):
        r = float(r)
        reach = float(g.pad_reach(r)) - tol.PAD_EDGE_MARGIN
        mids = np.asarray(g.pad_center(r))[None] + np.outer(np.linspace(0, reach, 5), [0, 0, 1])
        H = []
        for p in PINCH_PITCHES:
            close = np.array([1.0, 0.0, 0.0])  # across the pin, which lies along world y
            approach = np.array([0.0, math.sin(p), -math.cos(p)])
            R = np.c_[np.cross(close, approach), close, approach] @ A.T  # the hand in the world
            for m in mids:
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R, -R @ m + [0.0, 0.0, r]  # contacts' midpoint at r
                H.append(T)
        H = np.array(H)
        opened = min(r + tol.JAW_CLEARANCE, g.max_finger)
        z = np.minimum(g.min_z(H, r), g.min_z(H, opened))
        if z.max() >= tol.TABLE_CLEARANCE - 1e-9:  # a nanometre for rounding
            return r
    return math.inf
