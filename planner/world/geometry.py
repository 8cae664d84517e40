"""The collision geometry the world is made of: coal shapes for robot links and part
pieces, and the records the world keeps for each object (planner/world/collision.py)."""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from graspdb.errors import BuildError, PlanningError
from graspdb.geometry.convex import coal_convex
from graspdb.transforms import Piece


def se3(T: np.ndarray) -> pin.SE3:
    return pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))


def link_convex(geom: coal.BVHModelBase) -> coal.ConvexBase:
    """The convex hull of a robot link's collision mesh, as the checker uses (coal's qhull).

    Built once per mesh: the robot model (and its meshes) lives for the process, and
    every query's World asks again (qhull on the arm's links: ~5 ms a query)."""
    if geom.convex is None:
        geom.buildConvexHull(False, "Qt")
    return geom.convex


@dataclass
class PartObj:
    pieces: list[coal.ConvexBase]
    vertices: np.ndarray  # (k, 3) all piece vertices, part frame
    pose: np.ndarray  # (4, 4) world pose (stale while held)
    ee_in_part: np.ndarray | None = None  # (4, 4) set while held


@dataclass
class Obj:
    name: str
    owner: str
    kind: str  # robot | table | plane | obstacle | part
    joint: int
    frame: int
    placement: pin.SE3
    geometry: coal.CollisionGeometry


@dataclass
class Checker:
    data: pin.GeometryData
    manager: object
    keep: pin.GeometryModel  # the manager holds raw pointers to it


def mesh_bvh(vertices: np.ndarray, faces: np.ndarray) -> coal.BVHModelOBBRSS:
    """coal BVH (OBBRSS) of a triangle mesh: vertices (n, 3) [m], faces (m, 3) int."""
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(faces), len(vertices))
    bvh.addVertices(np.ascontiguousarray(vertices, dtype=np.float64))
    bvh.addTriangles(np.ascontiguousarray(faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def piece_convex(vertices: np.ndarray, faces: np.ndarray) -> coal.ConvexBase:
    """A part's convex piece: its hull, or the piece as stored when qhull refuses (flat)."""
    try:
        return coal_convex(vertices)
    except BuildError:
        return coal_convex(vertices, faces)


def pieces_ok(name: str, pieces: list[Piece]) -> list[Piece]:
    if not pieces:
        raise PlanningError(f"part {name!r}: no convex pieces")
    out = []
    for i, (v, f) in enumerate(pieces):
        v = np.asarray(v, dtype=np.float64)
        f = np.asarray(f, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or not np.isfinite(v).all():
            raise PlanningError(f"part {name!r}: piece {i} vertices must be finite (k>=4, 3)")
        if f.ndim != 2 or f.shape[1] != 3:
            raise PlanningError(f"part {name!r}: piece {i} faces must be (l, 3)")
        out.append((v, f))
    return out
