"""The Franka Hand kind of gripper: two fingers sliding straight along the hand's y axis.

A :class:`ParallelGripper` holds the jaw range, where the pads are, and the collision
geometry of the palm and of the fingers, all in the hand frame (z = approach, y =
closing axis), read from the URDF by :func:`parallel_from_urdf`.

Geometry conventions
--------------------
- The palm is one convex piece: the convex hull vertices ``palm_vertices (k, 3)``.
- The left finger's collision boxes are given in its *finger frame*, which sits at
  ``(0, +finger, finger_origin_z)`` in the hand frame (finger = half the jaw gap) with
  the hand's orientation. The right finger is the mirror image at ``-y`` (box centres
  with y negated, roll and yaw negated: that is the reflection ``M R M``,
  ``M = diag(1, -1, 1)``, which is a proper rotation because boxes are symmetric).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from graspdb.errors import BuildError
from graspdb.grippers.gripper_record import LEFT, PALM, RIGHT, Gripper, box_corners, read_only
from graspdb.grippers.urdf import origin, parse_urdf, resolve, robot_share_dir
from graspdb.transforms import rpy_matrix

_IDENTITY = read_only(np.eye(3))


@dataclass(frozen=True, eq=False)
class ParallelGripper(Gripper):
    """Two fingers sliding straight along the hand's y axis, as data (the Franka Hand).

    Fields (all lengths in metres, all arrays float64, read-only):
    name : str
    jaw_min, jaw_max : smallest / largest jaw gap (distance between the pads) [m]
    finger_axis : (3,) unit closing axis of the left finger in the hand frame (hand +y)
    finger_origin_z : z of the finger joint origin in the hand frame [m]
    pad_box_center : (3,) centre of the left finger's pad box in the left finger frame [m]
        (the record's ``pad_center``)
    pad_size : (3,) full extents of the pad box [m]
    pad_center_z : z of the pad centre in the hand frame [m] (where contacts go)
    pad_half_extents : (2,) half extents of the pad face along hand x and z [m]
    palm_vertices : (k, 3) convex hull vertices of the palm in the hand frame [m]
    box_centers : (m, 3) left finger collision box centres in the left finger frame [m]
    box_rpy : (m, 3) their URDF roll-pitch-yaw [rad]
    box_sizes : (m, 3) their full extents [m]
    """

    name: str
    jaw_min: float
    jaw_max: float
    finger_axis: np.ndarray
    finger_origin_z: float
    pad_box_center: np.ndarray
    pad_size: np.ndarray
    pad_center_z: float
    pad_half_extents: np.ndarray
    palm_vertices: np.ndarray
    box_centers: np.ndarray
    box_rpy: np.ndarray
    box_sizes: np.ndarray
    _cache: dict = field(default_factory=dict, repr=False, compare=False)
    kind: ClassVar[str] = "parallel"

    def __post_init__(self) -> None:
        for f in (
            "finger_axis",
            "pad_box_center",
            "pad_size",
            "pad_half_extents",
            "palm_vertices",
            "box_centers",
            "box_rpy",
            "box_sizes",
        ):
            object.__setattr__(self, f, read_only(getattr(self, f)))
        for f in ("jaw_min", "jaw_max", "finger_origin_z", "pad_center_z"):
            object.__setattr__(self, f, float(getattr(self, f)))
        if not (0.0 <= self.jaw_min < self.jaw_max):
            raise BuildError(f"gripper {self.name!r}: jaw range {self.jaw_min}..{self.jaw_max} m")
        if self.palm_vertices.ndim != 2 or self.palm_vertices.shape[1] != 3:
            raise BuildError(f"gripper {self.name!r}: palm_vertices must be (k, 3)")
        m = len(self.box_centers)
        if self.box_rpy.shape != (m, 3) or self.box_sizes.shape != (m, 3):
            raise BuildError(f"gripper {self.name!r}: finger box arrays must all be (m, 3)")
        if not np.allclose(self.finger_axis, [0.0, 1.0, 0.0]):
            # The whole builder assumes the hand-frame convention: fingers move along +-y.
            raise BuildError(f"gripper {self.name!r}: the finger axis must be the hand's +y axis")

    # ------------------------------------------------------------------ serialisation

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (floats and lists of floats); inverse of :meth:`from_dict`."""
        return {
            "name": self.name,
            "jaw_min": self.jaw_min,
            "jaw_max": self.jaw_max,
            "finger_axis": self.finger_axis.tolist(),
            "finger_origin_z": self.finger_origin_z,
            "pad_center": self.pad_box_center.tolist(),
            "pad_size": self.pad_size.tolist(),
            "pad_center_z": self.pad_center_z,
            "pad_half_extents": self.pad_half_extents.tolist(),
            "palm_vertices": self.palm_vertices.tolist(),
            "box_centers": self.box_centers.tolist(),
            "box_rpy": self.box_rpy.tolist(),
            "box_sizes": self.box_sizes.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ParallelGripper:
        """Rebuild from :meth:`to_dict` output. Raises BuildError on a missing key."""
        keys = (
            "name jaw_min jaw_max finger_axis finger_origin_z pad_center pad_size pad_center_z "
            "pad_half_extents palm_vertices box_centers box_rpy box_sizes"
        ).split()
        missing = [k for k in keys if k not in d]
        if missing:
            raise BuildError(f"gripper record lacks {', '.join(missing)}")
        kw = {k: d[k] for k in keys}
        kw["pad_box_center"] = kw.pop("pad_center")
        return cls(**kw)

    # ------------------------------------------------------------------ geometry

    def joint_value(self, finger):
        """The finger joints' value (what a plan's ``finger`` says) for a finger value
        ``finger`` [m] (half the jaw gap), scalar or array. Each prismatic finger
        travels half the gap, so for this kind of gripper it is the finger value itself."""
        return finger

    def finger_of(self, value):
        """The finger value [m] (half the jaw gap) for a finger joints' value (the inverse
        of :meth:`joint_value`)."""
        return value

    def box_vertices(self, side: int) -> list[np.ndarray]:
        """Corners of each finger box, ``[(8, 3)]`` in the hand frame at finger = 0.

        side : LEFT (+1, the +y finger) or RIGHT (-1, mirrored at -y).
        The finger value is a pure translation ``(0, side * finger, 0)`` on top of this.
        """
        key = ("boxes", side)
        if key not in self._cache:
            M = np.diag([1.0, float(side), 1.0])
            out = []
            for c, rpy, size in zip(self.box_centers, self.box_rpy, self.box_sizes, strict=True):
                R = M @ rpy_matrix(rpy) @ M
                centre = M @ c + np.array([0.0, 0.0, self.finger_origin_z])
                out.append(read_only(box_corners(size) @ R.T + centre))  # cached: read-only
            self._cache[key] = out
        return self._cache[key]

    def piece_sides(self) -> np.ndarray:
        """(p,) int: PALM (0), LEFT (+1) or RIGHT (-1) for each piece of :meth:`pieces`."""
        m = len(self.box_centers)
        return np.array([PALM] + [LEFT] * m + [RIGHT] * m, dtype=np.int64)

    def pieces_at_zero(self) -> list[np.ndarray]:
        """Convex pieces ``[(k, 3)]`` in the hand frame at finger = 0 (see :meth:`pieces`)."""
        return [self.palm_vertices] + self.box_vertices(LEFT) + self.box_vertices(RIGHT)

    def pieces(self, finger: float) -> list[np.ndarray]:
        """Convex collision pieces of the hand in the hand frame with the fingers at +-finger.

        finger : half the jaw gap [m].
        Returns ``[(k, 3) float64]``: the palm hull, then the left finger boxes (8 corners
        each), then the right ones; :meth:`piece_sides` says which is which.
        """
        f = float(finger)
        return [
            v + np.array([0.0, s * f, 0.0])
            for v, s in zip(self.pieces_at_zero(), self.piece_sides(), strict=True)
        ]

    # ------------------------------------------------------------------ the Gripper API

    @property
    def hand_axes(self) -> np.ndarray:
        """The grasp frame is the hand frame: the fingers close along its y axis."""
        return _IDENTITY

    @property
    def point_speed(self) -> float:
        """Each finger slides with its joint: 1 m per m."""
        return 1.0

    def pad_center(self, finger) -> np.ndarray:
        """(..., 3) ``(0, 0, pad_center_z)``: the pads' centres do not depend on the jaw."""
        shape = np.shape(finger)
        out = np.zeros((*shape, 3))
        out[..., 2] = self.pad_center_z
        return out

    def pad_reach(self, finger) -> np.ndarray:
        """(...) the pad face's half extent along hand z: the pads slide, they do not tilt."""
        return np.full(np.shape(finger), float(self.pad_half_extents[1]))

    def palm_count(self) -> int:
        return 1

    @property
    def contact_reach(self) -> float:
        """The farthest hand point at finger 0, plus the fingers' travel, plus the contact
        midpoint's offset ``(0, 0, pad_center_z)``."""
        hand = np.vstack(self.pieces_at_zero())
        return float(np.linalg.norm(hand, axis=1).max() + self.max_finger + abs(self.pad_center_z))

    def min_z(self, hand_poses: np.ndarray, finger) -> np.ndarray:
        """(n,) lowest hand z [m]; the finger boxes translate by +-finger along hand y."""
        poses = np.asarray(hand_poses, dtype=np.float64).reshape(-1, 4, 4)
        n = len(poses)
        f = np.broadcast_to(np.asarray(finger, dtype=np.float64), (n,))
        if "min_z" not in self._cache:
            pcs, sides = self.pieces_at_zero(), self.piece_sides()
            V = np.vstack(pcs)  # (K, 3) at finger 0, grouped: palm, left, right
            counts = [
                sum(len(v) for v, s in zip(pcs, sides, strict=True) if s == k) for k in (PALM, LEFT)
            ]
            self._cache["min_z"] = (read_only(V), counts[0], counts[0] + counts[1])
        V, a, b = self._cache["min_z"]
        rz = poses[:, 2, :3]  # (n, 3): z row of each rotation
        Z = V @ rz.T  # (K, n); each finger's vertices all move by the same +-finger along y
        shift = f * rz[:, 1]
        left, right = Z[a:b].min(axis=0) + shift, Z[b:].min(axis=0) - shift
        return np.minimum(Z[:a].min(axis=0), np.minimum(left, right)) + poses[:, 2, 3]


def parallel_from_urdf(
    urdf_path: str | os.PathLike,
    *,
    name: str,
    hand_link: str,
    finger_joint: str,
    share_dir: str | os.PathLike | None = None,
) -> ParallelGripper:
    """Build a :class:`ParallelGripper` from a URDF whose hand link carries one collision mesh.

    hand_link : the hand frame (e.g. ``panda_hand``); its collision meshes make the palm.
    finger_joint : the prismatic joint of the +y finger; its child's boxes make the
        finger geometry and the box with the highest z is the pad.
    The jaw range is twice the finger joint limits. Raises BuildError on anything else.
    """
    # trimesh-heavy: only when a gripper is read from its URDF, never on the online path
    import trimesh

    urdf_path = Path(urdf_path)
    share = Path(share_dir) if share_dir is not None else robot_share_dir()
    root = parse_urdf(urdf_path)
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    if hand_link not in links or finger_joint not in joints:
        raise BuildError(f"URDF {urdf_path} has no link {hand_link!r} or joint {finger_joint!r}")
    j = joints[finger_joint]
    if j.get("type") != "prismatic" or j.find("parent").get("link") != hand_link:
        raise BuildError(f"{finger_joint!r} is not a prismatic joint on {hand_link!r}")
    jxyz, jrpy = origin(j.find("origin"))
    axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
    if np.abs(jrpy).max() > 1e-12 or abs(jxyz[0]) + abs(jxyz[1]) > 1e-12:
        raise BuildError(f"{finger_joint!r}: the finger joint must sit on the hand's z axis")
    lim = j.find("limit")
    lo, hi = float(lim.get("lower")), float(lim.get("upper"))

    # palm: hull of every collision mesh of the hand link, in the hand frame
    pts = []
    for c in links[hand_link].findall("collision"):
        mesh_el = c.find("geometry").find("mesh")
        if mesh_el is None:
            raise BuildError(f"{hand_link!r}: only mesh collision geometry is supported")
        m = trimesh.load(resolve(mesh_el.get("filename"), share, urdf_path.parent), force="mesh")
        scale = [float(v) for v in mesh_el.get("scale", "1 1 1").split()]
        xyz, rpy = origin(c.find("origin"))
        pts.append((np.asarray(m.vertices, dtype=np.float64) * scale) @ rpy_matrix(rpy).T + xyz)
    if not pts:
        raise BuildError(f"{hand_link!r} has no collision geometry")
    palm = trimesh.convex.convex_hull(np.vstack(pts)).vertices

    child = links[j.find("child").get("link")]
    centres, rpys, sizes = [], [], []
    for c in child.findall("collision"):
        box = c.find("geometry").find("box")
        if box is None:
            raise BuildError(f"{child.get('name')!r}: only box collision geometry is supported")
        xyz, rpy = origin(c.find("origin"))
        centres.append(xyz)
        rpys.append(rpy)
        sizes.append([float(v) for v in box.get("size").split()])
    if not centres:
        raise BuildError(f"{child.get('name')!r} has no collision boxes")
    k = int(np.argmax([c[2] for c in centres]))  # the fingertip box is the pad
    pad_c, pad_s = np.array(centres[k]), np.array(sizes[k])
    return ParallelGripper(
        name=name,
        jaw_min=2.0 * lo,
        jaw_max=2.0 * hi,
        finger_axis=axis / np.linalg.norm(axis),
        finger_origin_z=float(jxyz[2]),
        pad_box_center=pad_c,
        pad_size=pad_s,
        pad_center_z=float(jxyz[2] + pad_c[2]),
        pad_half_extents=np.array([pad_s[0] / 2.0, pad_s[2] / 2.0]),
        palm_vertices=np.asarray(palm, dtype=np.float64),
        box_centers=np.array(centres),
        box_rpy=np.array(rpys),
        box_sizes=np.array(sizes),
    )
