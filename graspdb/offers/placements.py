"""Stable placements of a part on the table, and the grasps usable in each.

A placement is a facet of the part's convex hull (coplanar hull triangles merged) that
rests on the table: ``part_in_table (4, 4)`` rotates the facet's outward normal to -z
and lifts the part so that its lowest vertex is exactly at z = 0; the translation is
``(0, 0, tz)`` (docs/internals.md). It is stable when the centre of mass, projected along
the normal, falls inside the facet polygon by at least ``min_margin``; the margin is the
distance from that projection to the nearest polygon edge.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
import trimesh

from graspdb.errors import BuildError, MeshError
from graspdb.geometry.support import hull2d, polygon_margin
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import hand_min_z, open_finger
from graspdb.offers.grasps import GraspSet
from graspdb.tolerances import (
    PLACEMENT_COPLANAR_ANG,
    PLACEMENT_MIN_MARGIN,
    PLACEMENT_PLANE_TOL,
    TABLE_CLEARANCE,
)


@dataclass
class PlacementSet:
    """Stable placements of one part, most probable first.

    part_in_table : (k, 4, 4) float64 part frame in the table frame, translation (0, 0, tz).
    margin : (k,) float64 [m] distance of the centre-of-mass projection inside the
        support polygon (>= the min_margin used).
    normal : (k, 3) float64 outward unit normal of the support facet in the part frame
        (it points straight down, -z, in the table frame).
    probability : (k,) float64 fraction of the directions seen from the centre of mass
        that cross the support facet (solid angle / 4 pi): the quasi-static chance of
        landing on it when dropped in a random orientation, ignoring rolling over from
        unstable facets. Sums to at most 1 over the placements.
    area : (k,) float64 [m^2] area of the support polygon.
    """

    part_in_table: np.ndarray
    margin: np.ndarray
    normal: np.ndarray
    probability: np.ndarray
    area: np.ndarray

    def __len__(self) -> int:
        return len(self.margin)


def _solid_angle(apex: np.ndarray, poly3: np.ndarray) -> float:
    """Solid angle [sr] of the planar convex polygon ``poly3 (m, 3)`` seen from ``apex``.

    Fan of triangles, each by the Van Oosterom-Strackee formula.
    """
    r = poly3 - apex
    a, b, c = r[0], r[1:-1], r[2:]
    la, lb, lc = np.linalg.norm(a), np.linalg.norm(b, axis=1), np.linalg.norm(c, axis=1)
    num = np.abs(np.einsum("i,ki->k", a, np.cross(b, c)))
    den = la * lb * lc + (b @ a) * lc + (c @ a) * lb + np.sum(b * c, axis=1) * la
    return float(np.sum(2.0 * np.arctan2(num, den)))


def rotation_to_down(n: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the unit vector ``n`` to (0, 0, -1), the smallest one.

    Deterministic for every n (n = +z turns by pi about x).
    """
    down = np.array([0.0, 0.0, -1.0])
    v = np.cross(n, down)
    s, c = np.linalg.norm(v), float(n @ down)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _facets(hull: trimesh.Trimesh) -> list[np.ndarray]:
    """Groups of hull faces with the same outward normal (one group per facet).

    On a convex hull, faces sharing an outward normal lie in one supporting plane, so a
    normal-only grouping merges exactly the coplanar faces. Greedy, largest face first.
    """
    N = np.asarray(hull.face_normals, dtype=np.float64)
    order = np.lexsort((np.arange(len(N)), -np.asarray(hull.area_faces)))
    free = np.ones(len(N), dtype=bool)
    cos_tol = math.cos(PLACEMENT_COPLANAR_ANG)
    groups = []
    for f in order.tolist():
        if not free[f]:
            continue
        g = np.flatnonzero(free & (N @ N[f] >= cos_tol))
        free[g] = False
        groups.append(g)
    return groups


def _wide_enough(HV: np.ndarray, normals: list, min_margin: float) -> np.ndarray:
    """(f,) False for the facets (unit normals, f of them) whose support polygon is
    provably too narrow for ``min_margin``: a point at distance r inside a convex polygon
    has a disc of radius r in it, so the polygon's width along every in-plane direction
    is at least 2 r, and the margin is at most half the smallest width measured. Two
    in-plane directions are measured, over the hull vertices HV (v, 3) near the plane
    (a wider tolerance than the polygon's: a superset, so a width never too small). A
    finely tessellated curve has thousands of facets a fraction of a millimetre wide."""
    if not normals:
        return np.zeros(0, dtype=bool)
    N = np.asarray(normals)  # (f, 3)
    pick = np.eye(3)[np.argmin(np.abs(N), axis=1)]  # the axis least along each normal
    u1 = np.cross(N, pick)
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    u2 = np.cross(N, u1)
    out = np.ones(len(N), dtype=bool)
    for s in range(0, len(N), _WIDTH_BLOCK):
        blk = slice(s, s + _WIDTH_BLOCK)
        h = HV @ N[blk].T  # (v, b)
        on = h >= h.max(axis=0) - 2.0 * PLACEMENT_PLANE_TOL - 1e-12
        width = np.full(h.shape[1], np.inf)
        for u in (u1[blk], u2[blk]):
            x = HV @ u.T
            spread = np.where(on, x, -np.inf).max(axis=0) - np.where(on, x, np.inf).min(axis=0)
            width = np.minimum(width, spread)
        out[blk] = width / 2.0 >= min_margin - 1e-9
    return out


_WIDTH_BLOCK = 512  # facets per block of _wide_enough (memory: hull vertices x this)


def stable_placements(
    mesh: trimesh.Trimesh, com: np.ndarray, min_margin: float = PLACEMENT_MIN_MARGIN
) -> PlacementSet:
    """Stable resting poses of a part on a flat table.

    mesh : the part in its part frame [m]. com : (3,) centre of mass [m].
    min_margin : [m] facets whose centre-of-mass projection lies less than this inside
        the support polygon are refused (default PLACEMENT_MIN_MARGIN = 3 mm: three times
        the plan checker's 1 mm, so a placement stays stable under pose noise).
    Returns a PlacementSet ordered by descending probability, then margin, then normal
    (lexicographic). Raises MeshError on a degenerate mesh.
    """
    V = np.asarray(mesh.vertices, dtype=np.float64)
    if len(V) < 4:
        raise MeshError("the mesh has fewer than 4 vertices")
    com = np.asarray(com, dtype=np.float64).reshape(3)
    # A pure function of its inputs, asked twice per task build (the task's pose checks,
    # then the part's rows): the last few results are kept, keyed by the inputs' bytes.
    key = hashlib.sha256(
        b"".join(
            np.ascontiguousarray(a).tobytes()
            for a in (V, np.asarray(mesh.faces, dtype=np.int64), com, np.float64(min_margin))
        )
    ).hexdigest()
    if key in _RECENT:
        return _RECENT[key]
    out = _stable_placements(mesh, V, com, min_margin)
    _RECENT[key] = out
    while len(_RECENT) > 8:
        del _RECENT[next(iter(_RECENT))]
    return out


_RECENT: dict[str, PlacementSet] = {}  # stable_placements' last results (insertion order)


def _stable_placements(
    mesh: trimesh.Trimesh, V: np.ndarray, com: np.ndarray, min_margin: float
) -> PlacementSet:
    """stable_placements' computation."""
    try:
        hull = mesh.convex_hull
    except Exception as e:  # qhull failures come in several types
        raise MeshError(f"cannot compute the convex hull: {e}") from e
    if hull.volume <= 0:
        raise MeshError("the convex hull is flat")
    HV = np.asarray(hull.vertices, dtype=np.float64)
    normals = []
    for g in _facets(hull):
        w = np.asarray(hull.area_faces)[g]
        n = (np.asarray(hull.face_normals)[g] * w[:, None]).sum(axis=0)
        normals.append(n / np.linalg.norm(n))
    rows = []
    for n, wide in zip(normals, _wide_enough(HV, normals, min_margin), strict=True):
        if not wide:  # its support polygon is too narrow for the margin (a CAD strip)
            continue
        h = HV @ n
        on = HV[h >= h.max() - PLACEMENT_PLANE_TOL]
        R = rotation_to_down(n)
        # polygon in table-frame xy coordinates (the rotation's first two rows)
        poly = hull2d(on @ R[:2].T)
        margin = polygon_margin(poly, R[:2] @ com)
        if not margin >= min_margin:
            continue
        # exact resting height: lowest mesh vertex of the rotated part at z = 0
        tz = -float((V @ R[2]).min())
        T = np.eye(4)
        T[:3, :3] = R
        T[2, 3] = tz
        # polygon back in the part frame on the support plane, for the solid angle
        poly3 = np.c_[poly, np.full(len(poly), -tz)] @ R  # R^T [x, y, z]
        prob = _solid_angle(com, poly3) / (4.0 * math.pi)
        e = np.roll(poly, -1, axis=0)
        area = 0.5 * float(np.sum(poly[:, 0] * e[:, 1] - poly[:, 1] * e[:, 0]))
        rows.append((T, margin, n, prob, area))
    if not rows:
        return PlacementSet(
            np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        )
    T, mg, nm, pr, ar = (np.array(c) for c in zip(*rows, strict=True))
    order = np.lexsort((nm[:, 2], nm[:, 1], nm[:, 0], -mg, -pr))
    return PlacementSet(T[order], mg[order], nm[order], pr[order], ar[order])


def grasps_clearing_table(
    placements: PlacementSet,
    grasps: GraspSet,
    gripper: Gripper,
    clearance: float = TABLE_CLEARANCE,
) -> list[np.ndarray]:
    """The grasps usable with the part resting in each placement.

    A grasp is kept when the whole hand stays at least ``clearance`` [m] above the table
    plane (z = 0 of the table frame), both with the jaw open at the pre-grasp finger and
    closed on the part: the lowest hand vertex of both states (hand_min_z) >= clearance.
    Returns one (m_i,) int64 array of grasp indices per placement, increasing (so in the
    grasp set's best-first order).
    """
    if len(grasps) and grasps.gripper_digest and grasps.gripper_digest != gripper.digest():
        raise BuildError("the grasps were planned for another gripper")
    n = len(grasps)
    out = []
    if n == 0:
        return [np.zeros(0, dtype=np.int64) for _ in range(len(placements))]
    f_open = open_finger(grasps.width, gripper, grasps.clearance)
    f_closed = grasps.width / 2.0
    for T in placements.part_in_table:
        H = T @ grasps.hand_in_part  # (n, 4, 4) hand frames in the table frame
        z = np.minimum(hand_min_z(gripper, H, f_open), hand_min_z(gripper, H, f_closed))
        out.append(np.flatnonzero(z >= clearance).astype(np.int64))
    return out
