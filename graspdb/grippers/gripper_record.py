"""What every gripper record offers (the base class :class:`Gripper`).

A gripper is data: a record built once from its URDF (``graspdb/grippers/gripper_data/NAME.toml``),
stored in the database (``grippers.spec_json``, ``to_dict``) and compared by its
digest. Two kinds implement it:

- :class:`graspdb.grippers.parallel.ParallelGripper` (``kind`` "parallel", the Franka Hand): two
  fingers that slide straight along the hand's y axis, the finger joint value being
  each finger's travel;
- :class:`graspdb.grippers.linkage.LinkageGripper` (``kind`` "linkage", the Robotiq 2F-85): one
  driving joint and its ``<mimic>`` joints move the finger links along arcs; the pads
  stay parallel, their gap and height are functions of the joint value computed from
  the URDF's kinematics.

Conventions (docs/internals.md): the *hand frame* is the gripper's root link (the
robot's ee link); z is the approach axis; the *closing axis* is the gripper's
(``hand_axes[:, 1]``: y for the Franka Hand, x for the 2F-85). The *finger value* is
half the gap between the pads' contact faces [m]; ``joint_value`` maps it to what a
plan's ``finger`` says, ``finger_of`` back.
"""

from __future__ import annotations

import hashlib
import importlib
import json
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np

from graspdb.errors import BuildError, choices

# Piece kinds of ParallelGripper.piece_sides(): the palm does not move with the jaw.
PALM, LEFT, RIGHT = 0, 1, -1
_KINDS: dict[str, type[Gripper]] = {}  # kind -> its record class, in definition order
# kind -> the module that defines it, imported when a record of that kind is first read:
# a query with the Franka Hand does not load the linkage kind's modules (issue 25)
_KIND_MODULES = {"parallel": "graspdb.grippers.parallel", "linkage": "graspdb.grippers.linkage"}


def box_corners(size) -> np.ndarray:
    """The 8 corners (8, 3) of an origin-centred box of full extents ``size (3,)`` [m]."""
    h = np.asarray(size, dtype=np.float64) / 2.0
    s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
    return s * h


def read_only(a, dtype=np.float64) -> np.ndarray:
    """A read-only copy of ``a`` (records are values)."""
    arr = np.array(a, dtype=dtype)
    arr.flags.writeable = False
    return arr


class Gripper(ABC):
    """A two-finger gripper as data. Compare grippers with :meth:`digest`.

    Subclasses are frozen dataclasses with a ``_cache`` dict field. Every length is in
    metres; ``finger`` arguments are finger values (half the pad gap), scalars or arrays.
    """

    kind: ClassVar[str]
    name: str
    jaw_min: float  # [m] smallest gap between the pads' contact faces
    jaw_max: float  # [m] largest

    # ------------------------------------------------------------------ the record

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict; :meth:`from_dict` rebuilds the same gripper from it."""

    def __init_subclass__(cls, **kwargs) -> None:
        # Each kind registers itself by its ``kind``: the record's dispatch needs no
        # import of the kinds' modules (they import this one).
        super().__init_subclass__(**kwargs)
        if "kind" in cls.__dict__:
            _KINDS[cls.kind] = cls

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Gripper:
        """The gripper of a :meth:`to_dict` record (its ``kind``; none: "parallel", as
        records stored before there were two kinds). BuildError on a bad record or an
        unknown kind (the kinds are those of :mod:`graspdb.grippers.gripper`)."""
        if not isinstance(d, dict):
            raise BuildError("a gripper record must be a JSON object")
        kind = d.get("kind", "parallel")
        if kind not in _KINDS and kind in _KIND_MODULES:
            importlib.import_module(_KIND_MODULES[kind])  # registers it (__init_subclass__)
        if kind not in _KINDS:
            known = sorted(set(_KINDS) | set(_KIND_MODULES))
            raise BuildError(f"unknown gripper kind {kind!r}; known kinds: {choices(known)}")
        return _KINDS[kind].from_dict(d)

    def digest(self) -> str:
        """sha256 hex digest of the canonical (sorted-key, compact) JSON of :meth:`to_dict`."""
        cache = self._cache
        if "digest" not in cache:
            s = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
            cache["digest"] = hashlib.sha256(s.encode()).hexdigest()
        return cache["digest"]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Gripper) and self.digest() == other.digest()

    def __hash__(self) -> int:
        return hash(self.digest())

    # ------------------------------------------------------------------ the jaw

    @property
    def max_finger(self) -> float:
        """Largest finger value (half the largest gap) [m]."""
        return self.jaw_max / 2.0

    @property
    def open_value(self) -> float:
        """The finger joints' value with the jaw fully open."""
        return float(self.joint_value(self.max_finger))

    @property
    def hand_link(self) -> str | None:
        """The URDF link the hand frame is (None: the record does not say)."""
        return None

    @property
    @abstractmethod
    def hand_axes(self) -> np.ndarray:
        """(3, 3) rotation whose columns are, in the hand frame, the grasp frame's axes:
        x, the closing axis (y) and the approach axis (z). Identity for the Franka Hand."""

    @abstractmethod
    def joint_value(self, finger):
        """The plan's finger value (the finger joints' value) for finger values [m]."""

    @abstractmethod
    def finger_of(self, value):
        """The finger value [m] for finger joint values (the inverse of joint_value)."""

    @property
    @abstractmethod
    def point_speed(self) -> float:
        """An upper bound [m per unit of joint value] on how fast any point of a finger
        moves when the finger joints move: no point moves further than this times the
        change of the joint value (1 for fingers sliding with their joint)."""

    # ------------------------------------------------------------------ geometry

    @abstractmethod
    def pad_center(self, finger) -> np.ndarray:
        """(..., 3) the point midway between the pads' contact-face centres, in the hand
        frame, with the pads at ``finger`` (where a grasp's contact midpoint goes)."""

    @abstractmethod
    def pad_reach(self, finger) -> np.ndarray:
        """(...) how far [m] the contact midpoint may move from :meth:`pad_center` towards
        the fingertips (hand +z) with each contact still on its pad's face, the pads at
        ``finger``: the smaller of the two pads' extents beyond their centres along the
        approach axis (where a fingertip pinch puts its contacts)."""

    @abstractmethod
    def pieces(self, finger: float) -> list[np.ndarray]:
        """Convex collision pieces ``[(k, 3)]`` of the hand in the hand frame with the
        pads at ``finger``: the palm's first (see :meth:`palm_count`), then the fingers'."""

    @abstractmethod
    def palm_count(self) -> int:
        """How many of :meth:`pieces` are the palm (they do not move with the jaw)."""

    @property
    @abstractmethod
    def contact_reach(self) -> float:
        """[m] an upper bound on the distance from a grasp's contact midpoint to any point
        of the hand, at any opening (parts farther away cannot touch the hand)."""

    @abstractmethod
    def min_z(self, hand_poses: np.ndarray, finger) -> np.ndarray:
        """(n,) lowest z [m] of the hand geometry for hand frames ``(n, 4, 4)`` given in a
        frame whose z = 0 is the plane of interest, the pads at ``finger`` (scalar or
        (n,)). Exact for a plane: the pieces are convex, their lowest points vertices."""
