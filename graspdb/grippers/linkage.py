"""The linkage kind of gripper: one driving joint moves the fingers along arcs.

The Robotiq 2F-85 closes by turning its left knuckle joint from 0 (open, 85 mm between
the pads) to 0.8 rad; five ``<mimic>`` joints follow it and keep the fingertips parallel
while they swing up along the approach axis (14 mm over the stroke). A
:class:`LinkageGripper` holds, for every link the joints move, its convex collision
hull in its own frame and the chain of joints from the hand frame to it (origins,
axes, and each joint's value as ``mult * q + offset`` of the driving joint's value q),
so the record alone gives every link's pose at any opening (:meth:`link_poses`, plain
numpy). ``graspdb.grippers.linkage_urdf.linkage_from_urdf`` reads the chains from the URDF and
checks them against pinocchio's forward kinematics of the whole robot (mimic joints
included).

The pads are the flat inner faces of the two fingertip meshes: the rectangle between
each face's two straight long edges (the rounded corners left out), as the plan
checker's model of the 2F-85. The gap is the distance between the two faces along the
first pad's normal; the finger value is half of it (``finger_of``), and
``joint_value`` inverts it (monotone over the joint's range).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.grippers.gripper_record import Gripper, read_only
from graspdb.grippers.lowest import LowestOfAll

FIXED, REVOLUTE, PRISMATIC = 0, 1, 2
_KINDS = {"fixed": FIXED, "revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC}
_TABLE = 1025  # joint values tabulated to start inverting the gap
_SPEED_SAMPLES = 201  # joint values at which the finger points' speeds are measured
_SPEED_SAFETY = 1.05  # the sampled maxima of speed and acceleration, raised by this (smooth in q)
_LINKS_AT_KEPT = 4  # min_z's link poses kept, by openings (a query asks for one set per part)
_MEMO_MAX = 1 << 16  # scalar joint_value / finger_of answers kept per gripper (a planner asks
# for the same few hundred grasp openings thousands of times a query)


@dataclass(frozen=True, eq=False)
class FingerLink:
    """One convex piece that moves with the jaw.

    name : its URDF link;  vertices : (k, 3) hull vertices in the link frame [m]
    origins : (s, 4, 4) the joints' origins on the path from the hand frame
    kinds : (s,) FIXED, REVOLUTE or PRISMATIC;  axes : (s, 3) unit joint axes
    mult, offset : (s,) each joint's value is ``mult * q + offset`` (q the driving joint's)
    """

    name: str
    vertices: np.ndarray
    origins: np.ndarray
    kinds: np.ndarray
    axes: np.ndarray
    mult: np.ndarray
    offset: np.ndarray

    def __post_init__(self) -> None:
        for f, dt in (
            ("vertices", np.float64),
            ("origins", np.float64),
            ("kinds", np.int64),
            ("axes", np.float64),
            ("mult", np.float64),
            ("offset", np.float64),
        ):
            object.__setattr__(self, f, read_only(getattr(self, f), dt))
        s = len(self.kinds)
        ok = self.origins.shape == (s, 4, 4) and self.axes.shape == (s, 3)
        ok &= self.mult.shape == (s,) == self.offset.shape and self.vertices.ndim == 2
        if not ok or self.vertices.shape[1:] != (3,) or len(self.vertices) < 4:
            raise BuildError(f"finger link {self.name!r}: inconsistent chain or vertex arrays")
        object.__setattr__(self, "_fold", self._fold_chain())  # poses() runs it per call

    def poses(self, q: np.ndarray) -> np.ndarray:
        """(n, 4, 4) the link frame in the hand frame at driving joint values q (n,)."""
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        R = np.broadcast_to(np.eye(3), (len(q), 3, 3))
        p = np.zeros((len(q), 3))
        for A, kind, a, m, o in self._folded():
            p = p + R @ A[:3, 3]  # then the joint's origin
            R = R @ A[:3, :3]
            if kind == REVOLUTE:
                K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
                v = m * q + o
                s, c = np.sin(v)[:, None, None], np.cos(v)[:, None, None]
                R = R @ (np.eye(3) + s * K + (1.0 - c) * (K @ K))
            elif kind == PRISMATIC:
                p = p + (m * q + o)[:, None] * (R @ a)
        T = np.zeros((len(q), 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = R, p, 1.0
        return T

    def _folded(self) -> list[tuple]:
        return self._fold

    def _fold_chain(self) -> list[tuple]:
        """The chain with runs of fixed joints folded into the next origin: [(origin
        (4, 4), kind, axis, mult, offset)], the last possibly a FIXED remainder."""
        out, A = [], np.eye(4)
        for O, kind, a, m, o in zip(
            self.origins, self.kinds, self.axes, self.mult, self.offset, strict=True
        ):
            A = A @ O
            if kind != FIXED:
                out.append((A, int(kind), a, float(m), float(o)))
                A = np.eye(4)
        if not np.array_equal(A, np.eye(4)):
            out.append((A, FIXED, np.zeros(3), 0.0, 0.0))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            k: (getattr(self, k) if k == "name" else getattr(self, k).tolist())
            for k in ("name", "vertices", "origins", "kinds", "axes", "mult", "offset")
        }


@dataclass(frozen=True, eq=False)
class Pad:
    """A pad: the rectangle on a finger link's flat contact face.

    link : index into the gripper's links;  center : (3,) the rectangle's centre on the
    face, in the link frame [m];  axis : the face normal's axis in the link frame;
    sign : the inward normal (towards the other pad) is ``sign * e_axis``;
    half : (2,) half extents along the link's other two axes, in increasing order [m]
    """

    link: int
    center: np.ndarray
    axis: int
    sign: float
    half: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", read_only(self.center))
        object.__setattr__(self, "half", read_only(self.half))
        object.__setattr__(self, "link", int(self.link))
        object.__setattr__(self, "axis", int(self.axis))
        object.__setattr__(self, "sign", float(self.sign))
        if self.center.shape != (3,) or self.half.shape != (2,) or self.axis not in (0, 1, 2):
            raise BuildError("a pad needs a centre (3,), half extents (2,) and an axis 0..2")

    def to_dict(self) -> dict[str, Any]:
        return dict(
            link=self.link,
            center=self.center.tolist(),
            axis=self.axis,
            sign=self.sign,
            half=self.half.tolist(),
        )


@dataclass(frozen=True, eq=False)
class LinkageGripper(Gripper):
    """A gripper whose fingers follow one joint through a linkage, as data.

    name : str;  hand_link_name : the URDF link that is the hand frame
    joint : the driving joint;  lower, upper : its range (the plan's finger values)
    closing : (3,) unit closing axis in the hand frame (perpendicular to z)
    palm : the convex pieces fixed to the hand, ``(k, 3)`` vertices in the hand frame
    links : the moving pieces (:class:`FingerLink`);  pads : two :class:`Pad`, the first
    on the -closing side (its inward normal is +closing)
    """

    name: str
    hand_link_name: str
    joint: str
    lower: float
    upper: float
    closing: np.ndarray
    palm: tuple
    links: tuple
    pads: tuple
    _cache: dict = field(default_factory=dict, repr=False, compare=False)
    kind: ClassVar[str] = "linkage"

    def __post_init__(self) -> None:
        object.__setattr__(self, "lower", float(self.lower))
        object.__setattr__(self, "upper", float(self.upper))
        object.__setattr__(self, "closing", read_only(self.closing))
        object.__setattr__(self, "palm", tuple(read_only(v) for v in self.palm))
        object.__setattr__(self, "links", tuple(self.links))
        object.__setattr__(self, "pads", tuple(self.pads))
        who = f"gripper {self.name!r}"
        if not self.lower < self.upper:
            raise BuildError(f"{who}: joint range {self.lower}..{self.upper}")
        c = self.closing
        if c.shape != (3,) or abs(np.linalg.norm(c) - 1.0) > 1e-9 or abs(c[2]) > 1e-9:
            raise BuildError(f"{who}: the closing axis must be a unit vector across hand z")
        if len(self.pads) != 2 or any(not 0 <= p.link < len(self.links) for p in self.pads):
            raise BuildError(f"{who}: needs two pads on its finger links")
        if any(v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 for v in self.palm):
            raise BuildError(f"{who}: palm pieces must be (k, 3) vertex arrays")
        g = self._table()[1]
        if not (np.all(np.diff(g) < 0) or np.all(np.diff(g) > 0)):
            raise BuildError(f"{who}: the pad gap is not monotone over the joint's range")

    # ------------------------------------------------------------------ record

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "hand_link": self.hand_link_name,
            "joint": self.joint,
            "lower": self.lower,
            "upper": self.upper,
            "closing_axis": self.closing.tolist(),
            "palm": [v.tolist() for v in self.palm],
            "links": [k.to_dict() for k in self.links],
            "pads": [p.to_dict() for p in self.pads],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LinkageGripper:
        """Rebuild from :meth:`to_dict` output; BuildError on a missing or bad key."""
        keys = "name hand_link joint lower upper closing_axis palm links pads".split()
        missing = [k for k in keys if k not in d]
        if missing:
            raise BuildError(f"gripper record lacks {', '.join(missing)}")
        try:
            links = tuple(FingerLink(**k) for k in d["links"])
            pads = tuple(Pad(**p) for p in d["pads"])
        except (TypeError, ValueError) as e:
            raise BuildError(f"gripper record {d.get('name')!r}: bad links or pads ({e})") from e
        return cls(
            name=d["name"],
            hand_link_name=d["hand_link"],
            joint=d["joint"],
            lower=d["lower"],
            upper=d["upper"],
            closing=d["closing_axis"],
            palm=tuple(np.asarray(v, dtype=np.float64) for v in d["palm"]),
            links=links,
            pads=pads,
        )

    # ------------------------------------------------------------------ kinematics

    @property
    def hand_link(self) -> str:
        return self.hand_link_name

    def link_poses(self, q) -> np.ndarray:
        """(n, L, 4, 4) every finger link's frame in the hand frame at joint values q (n,)."""
        return np.stack([k.poses(q) for k in self.links], axis=1)

    def link_poses_each(self, q: np.ndarray) -> list[np.ndarray]:
        """[(n, 4, 4)] each finger link's frame in the hand frame at joint values q (n,),
        computed once per distinct value (grasps share their openings)."""
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        u, inv = _unique(q)
        return [k.poses(u)[inv] for k in self.links]

    def pad_faces(self, q) -> tuple[np.ndarray, np.ndarray]:
        """(centres (n, 2, 3), inward unit normals (n, 2, 3)) of the two pads' contact
        faces in the hand frame at joint values q (n,)."""
        cs, ns = [], []
        for p in self.pads:
            T = self.links[p.link].poses(q)
            cs.append(T[:, :3, :3] @ p.center + T[:, :3, 3])
            ns.append(T[:, :3, p.axis] * p.sign)
        return np.stack(cs, axis=1), np.stack(ns, axis=1)

    def gap(self, q) -> np.ndarray:
        """(n,) distance [m] between the pads' contact faces along the first pad's normal."""
        c, n = self.pad_faces(q)
        return np.einsum("ni,ni->n", c[:, 1] - c[:, 0], n[:, 0])

    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        if "table" not in self._cache:
            q = np.linspace(self.lower, self.upper, _TABLE)
            self._cache["table"] = (q, self.gap(q))
        return self._cache["table"]

    @property
    def jaw_min(self) -> float:
        return float(self._table()[1].min())

    @property
    def jaw_max(self) -> float:
        return float(self._table()[1].max())

    @property
    def open_value(self) -> float:
        q, g = self._table()
        return float(q[0] if g[0] > g[-1] else q[-1])

    @property
    def closed_value(self) -> float:
        q, g = self._table()
        return float(q[-1] if g[0] > g[-1] else q[0])

    @property
    def hand_axes(self) -> np.ndarray:
        if "axes" not in self._cache:
            y, z = self.closing, np.array([0.0, 0.0, 1.0])
            self._cache["axes"] = read_only(np.stack([np.cross(y, z), y, z], axis=1))
        return self._cache["axes"]

    def joint_value(self, finger):
        """The driving joint's value at which the pads are 2 * finger apart (clipped to
        its range): interpolated in a table of the exact gap, then two Newton steps with
        the table's slope (the table's error is ~1e-8 rad, each step squares it)."""
        f = np.asarray(finger, dtype=np.float64)
        if f.ndim == 0:  # the same answer as the array path, kept (a pure function of f)
            return self._memo("joint_value", float(f), self._joint_value)
        return self._joint_value(f)

    def _memo(self, what: str, x: float, fn) -> float:
        memo = self._cache.setdefault(what, {})
        hit = memo.get(x)
        if hit is None:
            if len(memo) >= _MEMO_MAX:
                memo.clear()
            hit = memo[x] = fn(np.float64(x))
        return hit

    def _joint_value(self, f: np.ndarray):
        q = by_unique(f.reshape(-1), self._solve_joint)
        return float(q[0]) if f.ndim == 0 else q.reshape(f.shape)

    def _solve_joint(self, f: np.ndarray) -> np.ndarray:
        """(n,) joint values for finger values f (n,) (see :meth:`joint_value`)."""
        want = 2.0 * f
        qt, gt = self._table()
        order = np.argsort(gt)
        gs, qs = gt[order], qt[order]
        q = np.interp(want, gs, qs)
        k = np.clip(np.searchsorted(gs, want), 1, len(gs) - 1)
        slope = (gs[k] - gs[k - 1]) / (qs[k] - qs[k - 1])  # d gap / dq
        for _ in range(2):
            q = np.clip(q - (self.gap(q) - want) / slope, self.lower, self.upper)
        return q

    def finger_of(self, value):
        v = np.asarray(value, dtype=np.float64)
        if v.ndim == 0:
            return self._memo("finger_of", float(v), self._finger_of)
        return self._finger_of(v)

    def _finger_of(self, v: np.ndarray):
        out = by_unique(v.reshape(-1), self.gap) / 2.0
        return float(out[0]) if v.ndim == 0 else out.reshape(v.shape)

    def _motion_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per link: the largest speed [m/rad] and acceleration [m/rad^2] of any of its
        vertices as the joint turns (finite differences at _SPEED_SAMPLES joint values
        over the range, raised by _SPEED_SAFETY: both are smooth in q)."""
        if "motion" not in self._cache:
            q = np.linspace(self.lower, self.upper, _SPEED_SAMPLES)
            h = 1e-4
            speed, accel = [], []
            for k in self.links:
                a, m, b = (self._vertices(k, q + d) for d in (-h, 0.0, h))
                speed.append(float(np.linalg.norm(b - a, axis=2).max()) / (2 * h))
                accel.append(float(np.linalg.norm(b - 2 * m + a, axis=2).max()) / h**2)
            self._cache["motion"] = (
                read_only(np.array(speed) * _SPEED_SAFETY),
                read_only(np.array(accel) * _SPEED_SAFETY),
            )
        return self._cache["motion"]

    @staticmethod
    def _vertices(k: FingerLink, q: np.ndarray) -> np.ndarray:
        """(n, v, 3) link k's vertices in the hand frame at joint values q (n,)."""
        T = k.poses(q)
        return np.einsum("nij,vj->nvi", T[:, :3, :3], k.vertices) + T[:, None, :3, 3]

    @property
    def link_speeds(self) -> np.ndarray:
        """(L,) the largest speed [m/rad] of any vertex of each link (see _motion_bounds)."""
        return self._motion_bounds()[0]

    @property
    def link_accels(self) -> np.ndarray:
        """(L,) the largest acceleration [m/rad^2] of any vertex of each link: a vertex
        strays at most ``accel * s**2 / 8`` from the chord between two openings s apart."""
        return self._motion_bounds()[1]

    def swept_hull(self, k: int, q_lo: float, q_hi: float, tol: float) -> tuple[np.ndarray, float]:
        """A conservative swept volume of link k while the joint runs over [q_lo, q_hi]:
        (points (m, 3) in the hand frame whose hull it is, grown by ``grow`` [m]).

        The hull of the link at evenly spaced openings holds every vertex's path up to
        its deviation from the chords, at most ``accel * s**2 / 8`` for a spacing s, so
        enough openings are taken for that to be at most ``tol`` [m]."""
        acc = float(self.link_accels[k])
        span = max(q_hi - q_lo, 0.0)
        m = max(1, int(np.ceil(span * np.sqrt(acc / (8.0 * tol)) - 1e-12)))
        q = np.linspace(q_lo, q_hi, m + 1)
        grow = acc * (span / m) ** 2 / 8.0
        return self._vertices(self.links[k], q).reshape(-1, 3), grow

    @property
    def point_speed(self) -> float:
        return float(self.link_speeds.max())

    # ------------------------------------------------------------------ geometry

    def pad_center(self, finger) -> np.ndarray:
        f = np.asarray(finger, dtype=np.float64)
        q = np.atleast_1d(self.joint_value(f.reshape(-1)))
        c, _ = self.pad_faces(q)
        return ((c[:, 0] + c[:, 1]) / 2.0).reshape(*f.shape, 3)

    def pad_reach(self, finger) -> np.ndarray:
        """(...) per pad, its rectangle's half extent along hand z (the two in-face axes'
        projections) plus how far its centre is ahead of the midpoint; the smaller one."""
        f = np.asarray(finger, dtype=np.float64)
        q = np.atleast_1d(self.joint_value(f.reshape(-1)))
        mid = self.pad_center(f.reshape(-1))[:, 2]  # (n,)
        reach = np.full(len(q), np.inf)
        for p in self.pads:
            T = self.links[p.link].poses(q)
            u, w = (a for a in range(3) if a != p.axis)
            half = np.abs(T[:, 2, u]) * p.half[0] + np.abs(T[:, 2, w]) * p.half[1]
            centre = T[:, 2, :3] @ p.center + T[:, 2, 3]
            reach = np.minimum(reach, centre + half - mid)
        return reach.reshape(f.shape)

    def palm_count(self) -> int:
        return len(self.palm)

    @property
    def contact_reach(self) -> float:
        """Twice the farthest any hand point comes from the hand frame's origin over the
        whole joint range (the links' swept hulls, grown): the contact midpoint lies
        between the pads, so within that distance too."""
        far = max(float(np.linalg.norm(v, axis=1).max()) for v in self.palm)
        for k in range(len(self.links)):
            pts, grow = self.swept_hull(k, self.lower, self.upper, tol.FINGER_SWEEP_TOL)
            far = max(far, float(np.linalg.norm(pts, axis=1).max()) + grow)
        return 2.0 * far

    def pieces(self, finger: float) -> list[np.ndarray]:
        T = self.link_poses([self.joint_value(float(finger))])[0]
        moved = [k.vertices @ T[i, :3, :3].T + T[i, :3, 3] for i, k in enumerate(self.links)]
        return list(self.palm) + moved

    def min_z(self, hand_poses: np.ndarray, finger) -> np.ndarray:
        poses = np.asarray(hand_poses, dtype=np.float64).reshape(-1, 4, 4)
        n = len(poses)
        f = np.ascontiguousarray(np.broadcast_to(np.asarray(finger, float), (n,)))
        # the links in the hand frame: the same openings are asked for in every placement
        key = ("links at", f.tobytes())
        if key not in self._cache:
            kept = [k for k in self._cache if k[0] == "links at"]  # oldest first
            for old in kept[: max(0, len(kept) - _LINKS_AT_KEPT + 1)]:
                del self._cache[old]
            self._cache[key] = np.stack(
                self.link_poses_each(np.atleast_1d(self.joint_value(f))), axis=1
            )  # (n, L, 4, 4)
        # each link's z row is z @ T (T its frame in the hand frame): the palm's first
        return self._lowest()(poses[:, 2, :], self._cache[key])

    def _lowest(self) -> LowestOfAll:
        """The palm's vertices (all its pieces) and each link's, one point set each."""
        if "lowest" not in self._cache:
            sets = [np.vstack(self.palm)] + [k.vertices for k in self.links]
            self._cache["lowest"] = LowestOfAll(sets)
        return self._cache["lowest"]


_UNIQUE_MIN = 16  # below this many values, computed as they are (np.unique costs more)


def _unique(x: np.ndarray) -> tuple[np.ndarray, np.ndarray | slice]:
    """(the distinct values of x (n,), indices that give x back from them); x itself
    and a full slice when short. Elementwise functions of them give x's results bit for
    bit (every computation of a joint value is elementwise)."""
    if len(x) < _UNIQUE_MIN:
        return x, slice(None)
    u, inv = np.unique(x, return_inverse=True)
    return u, inv.reshape(-1)


def by_unique(x: np.ndarray, fn):
    """``fn(x)`` for an elementwise fn of x (n,) -> (n, ...), computed once per distinct
    value of x."""
    u, inv = _unique(x)
    return fn(u)[inv]
