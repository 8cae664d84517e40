"""The arm as data (`RobotSpec`) and its kinematics (`Robot`).

A robot is described entirely by a `RobotSpec`, read from a data file in
``planner/robot/robot_data/`` (see ``planner/robot/robots.py``): URDF and SRDF inside an installed
package, the arm joints, the hand link, the finger joints, the gripper record's name, the
home pose, and the acceleration and jerk limits the URDF does not carry. Another arm is
another file, not new code.

`Robot` holds two pinocchio models:

- `full_model`: every joint of the URDF (arm + fingers), used by the collision
  world so the finger geometry moves with the finger value: the finger joints are set
  to it and the joints that ``<mimic>`` them follow (``finger_targets``);
- `model`: reduced to the arm joints (fingers locked), used for FK and IK.

Continuous joints (the Gen3's 1, 3, 5 and 7) are read as revolute joints bounded to
+-CONTINUOUS_JOINT_RANGE (two turns each way): pinocchio would give them two position
variables (cos, sin), and a plan's configurations are plain angles. ``unwrap`` moves
such a joint by whole turns towards a reference (IK solutions near the current arm).

Only the kinematic tree and the collision geometry are loaded (the visual meshes are the
viewer's business and cost ten times as much). Pinocchio works in the robot's base frame;
`fk` applies the base pose so every pose this module returns is in the WORLD frame.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pinocchio as pin

from graspdb.errors import PlanningError
from graspdb.tolerances import CONTINUOUS_JOINT_RANGE


@dataclass(frozen=True)
class RobotSpec:
    """A single arm with a two-finger gripper, described as data.

    name : model name as written in tasks and plans ("panda")
    urdf, srdf : paths of the robot description and its collision exclusions
    package_dirs : folders that ``package://`` mesh URIs are relative to
    arm_joints : the arm's joints, in plan order (chain order)
    finger_joints : the gripper's finger joints (all set to the plan's finger value; the
        joints that ``<mimic>`` them follow)
    ee_link : the gripper's root link, the "hand frame" of docs/internals.md
    tcp_frame : the fingertip centre frame (the ee link where the URDF has none)
    gripper : name of the gripper record (graspdb/grippers/gripper_data/NAME.toml)
    home : (n_arm,) home configuration [rad]
    acceleration, jerk : (n_arm,) joint limits [rad/s^2], [rad/s^3], or None if unknown
    finger_open : the finger joints' value with the hand open (None: their upper limit)
    """

    name: str
    urdf: str
    srdf: str
    package_dirs: tuple[str, ...]
    arm_joints: tuple[str, ...]
    finger_joints: tuple[str, ...]
    ee_link: str
    tcp_frame: str
    gripper: str
    home: tuple[float, ...]
    acceleration: tuple[float, ...] | None = None
    jerk: tuple[float, ...] | None = None
    finger_open: float | None = None


@dataclass(frozen=True)
class _Urdf:
    """What the Robot reads from the URDF itself (pinocchio reads the rest)."""

    xml: str  # the URDF with continuous joints made revolute (+-CONTINUOUS_JOINT_RANGE)
    continuous: frozenset[str]
    root: str  # the link that is no joint's child
    base_links: frozenset[str]  # the root and the links fixed to it
    mimic: dict  # joint -> (joint it follows, multiplier, offset)
    children: dict  # link -> [(joint, child link)]
    parent: dict  # link -> its parent link


def _read_urdf(path: str) -> _Urdf:
    root = ET.parse(path).getroot()
    continuous, mimic, children, parent = set(), {}, {}, {}
    for j in root.findall("joint"):
        name = j.get("name")
        a, b = j.find("parent").get("link"), j.find("child").get("link")
        children.setdefault(a, []).append((name, j.get("type"), b))
        parent[b] = a
        if j.get("type") == "continuous":
            continuous.add(name)
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit", effort="0", velocity="0")
            lim.set("lower", repr(-CONTINUOUS_JOINT_RANGE))
            lim.set("upper", repr(CONTINUOUS_JOINT_RANGE))
        m = j.find("mimic")
        if m is not None:
            mimic[name] = (m.get("joint"), float(m.get("multiplier", 1)), float(m.get("offset", 0)))
    links = [e.get("name") for e in root.findall("link")]
    top = next(n for n in links if n not in parent)
    base, frontier = {top}, [top]
    while frontier:
        for _, kind, child in children.get(frontier.pop(), []):
            if kind == "fixed":
                base.add(child)
                frontier.append(child)
    kids = {k: [(n, c) for n, _, c in v] for k, v in children.items()}
    return _Urdf(
        ET.tostring(root, encoding="unicode"),
        frozenset(continuous),
        top,
        frozenset(base),
        mimic,
        kids,
        parent,
    )


def _disabled_pairs(srdf: str, urdf: _Urdf, with_geometry: set[str]) -> frozenset:
    """SRDF ``disable_collisions`` entries as unordered link-name pairs, and each link
    with collision geometry with its nearest ancestor with geometry (adjacent links touch:
    allowed where the SRDF omits them, as the plan checker does)."""
    root = ET.parse(srdf).getroot()
    out = {frozenset((d.get("link1"), d.get("link2"))) for d in root.findall("disable_collisions")}
    for link in with_geometry:
        up = urdf.parent.get(link)
        while up is not None and up not in with_geometry:
            up = urdf.parent.get(up)
        if up is not None:
            out.add(frozenset((link, up)))
    return frozenset(out)


def _limits(values, n: int, what: str, name: str) -> np.ndarray | None:
    if values is None:
        return None
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,) or not (np.isfinite(arr).all() and (arr > 0).all()):
        raise PlanningError(f"robot {name!r}: {what} limits must be {n} positive numbers")
    return arr


def _reach(model: pin.Model, data: pin.Data, ee_frame: int) -> tuple[np.ndarray, float]:
    """(shoulder (3,) in the base frame, reach [m]): every hand origin the arm can put
    anywhere lies within ``reach`` of the shoulder (a necessary test, exact as a bound).

    The shoulder is the point of the first joint's axis nearest the second joint's origin;
    the first joint only turns the rest about that axis, and each later link keeps the
    distance between consecutive joint origins (and to the hand frame) whatever the
    joints do, so by the triangle inequality the hand origin is within the sum of those
    distances, plus the second joint's distance from the axis, of the shoulder.
    """
    q = pin.neutral(model)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    origins = [data.oMi[i].translation.copy() for i in range(1, model.njoints)]
    origins.append(data.oMf[ee_frame].translation.copy())
    j1 = data.oMi[1]
    axis = j1.rotation @ _joint_axis(model, 1)
    p1, p2 = j1.translation, origins[1]
    shoulder = p1 + axis * float(axis @ (p2 - p1))
    reach = float(np.linalg.norm(p2 - shoulder))
    reach += sum(
        float(np.linalg.norm(b - a)) for a, b in zip(origins[1:-1], origins[2:], strict=True)
    )
    return shoulder, reach


def _joint_axis(model: pin.Model, j: int) -> np.ndarray:
    """Unit axis of revolute joint ``j`` in its own frame."""
    sc = model.joints[j].shortname()
    if sc.startswith("JointModelR") and sc[-1] in "XYZ" and "Unaligned" not in sc:
        return np.eye(3)["XYZ".index(sc[-1])]
    axis = getattr(model.joints[j].extract(), "axis", None)
    if axis is None:
        raise PlanningError(f"joint {model.names[j]!r} ({sc}) is not a revolute joint")
    return np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)


class Robot:
    """Kinematics of the arm of `spec` with its base at `base` in the world.

    spec : RobotSpec
    base : (4, 4) float64, world pose of the robot's root link
    """

    def __init__(self, spec: RobotSpec, base: np.ndarray | None = None) -> None:
        self.spec = spec
        for p in (spec.urdf, spec.srdf):
            if not os.path.isfile(p):
                raise PlanningError(f"robot {spec.name!r}: file not found: {p}")
        base = np.eye(4) if base is None else np.asarray(base, dtype=np.float64)
        if base.shape != (4, 4) or not np.isfinite(base).all():
            raise PlanningError(f"robot base must be a finite (4, 4) pose, got shape {base.shape}")
        self.base = base
        self.base_inv = np.linalg.inv(base)

        # The kinematic tree and the collision meshes only: the visual meshes (COLLADA
        # for the Panda) take 0.45 s to read and no planning query needs them.
        self.urdf = urdf = _read_urdf(spec.urdf)
        full = pin.buildModelFromXML(urdf.xml)
        collision = pin.buildGeomFromUrdfString(
            full, urdf.xml, pin.GeometryType.COLLISION, package_dirs=list(spec.package_dirs)
        )
        self.full_model: pin.Model = full
        self.full_collision_model: pin.GeometryModel = collision
        names = list(full.names)
        for j in (*spec.arm_joints, *spec.finger_joints):
            if j not in names:
                raise PlanningError(f"robot {spec.name!r}: joint {j!r} is not in {spec.urdf}")
        # q indices in the full model of the arm joints, and of every joint the finger
        # value drives (the finger joints and, through <mimic>, the joints that follow)
        self.arm_idx_q = np.array([full.idx_qs[full.getJointId(j)] for j in spec.arm_joints])
        driven = self._finger_drive(spec, urdf, names)
        self.finger_idx_q = np.array([full.idx_qs[full.getJointId(j)] for j in driven])
        self.finger_mult = np.array([driven[j][0] for j in driven])
        self.finger_offset = np.array([driven[j][1] for j in driven])
        if full.nq != len(spec.arm_joints) + len(driven):
            raise PlanningError(
                f"robot {spec.name!r}: the URDF has {full.nq} position variables, expected "
                f"{len(spec.arm_joints)} arm joints + {len(driven)} joints the fingers drive"
            )

        lock = [full.getJointId(j) for j in driven]
        self.model: pin.Model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data: pin.Data = self.model.createData()
        self.full_data: pin.Data = full.createData()
        if [self.model.names[i] for i in range(1, self.model.njoints)] != list(spec.arm_joints):
            raise PlanningError(f"robot {spec.name!r}: arm joints must be listed in chain order")
        self.n = self.model.nq
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.continuous = np.array([j in urdf.continuous for j in spec.arm_joints])
        self.home = np.array(spec.home, dtype=np.float64)
        if self.home.shape != (self.n,):
            raise PlanningError(
                f"robot {spec.name!r}: home has {self.home.size} values, not {self.n}"
            )
        fq = np.array([full.idx_qs[full.getJointId(j)] for j in spec.finger_joints])
        # the finger joints' range from the URDF (for the Panda 0 .. 0.04 m each)
        self.finger_range = (
            float(full.lowerPositionLimit[fq].max()),
            float(full.upperPositionLimit[fq].min()),
        )
        self.finger_open = (
            self.finger_range[1] if spec.finger_open is None else float(spec.finger_open)
        )
        vel = full.velocityLimit[self.arm_idx_q]
        self.velocity_limit = np.asarray(vel, dtype=np.float64)  # (n,) [rad/s], the URDF's
        self.acceleration_limit = _limits(spec.acceleration, self.n, "acceleration", spec.name)
        self.jerk_limit = _limits(spec.jerk, self.n, "jerk", spec.name)
        for f in (spec.ee_link, spec.tcp_frame):
            if not self.model.existFrame(f):
                raise PlanningError(f"robot {spec.name!r}: frame {f!r} is not in {spec.urdf}")
        self.ee_frame = self.model.getFrameId(spec.ee_link)
        self.tcp_frame = self.model.getFrameId(spec.tcp_frame)
        self.root_link = urdf.root
        self.base_links = urdf.base_links  # touch the table they stand on: not checked
        geom = {full.frames[g.parentFrame].name for g in collision.geometryObjects}
        self.disabled_pairs = _disabled_pairs(spec.srdf, urdf, geom)
        self.shoulder_in_base, self.reach = _reach(self.model, self.data, self.ee_frame)

    @staticmethod
    def _finger_drive(spec: RobotSpec, urdf: _Urdf, names: list[str]) -> dict:
        """Joint -> (multiplier, offset) of the finger value: the finger joints (1, 0), and
        every joint that <mimic>s one of them (directly or through another). Any other
        joint outside the arm is an error: the planner sets each joint of the URDF."""
        drive = {j: (1.0, 0.0) for j in spec.finger_joints}
        grown = True
        while grown:
            grown = False
            for j, (src, m, o) in urdf.mimic.items():
                if j not in drive and src in drive:
                    m0, o0 = drive[src]
                    drive[j] = (m * m0, m * o0 + o)
                    grown = True
        moving = [n for n in names[1:] if n not in spec.arm_joints]
        loose = [n for n in moving if n not in drive]
        if loose:
            raise PlanningError(
                f"robot {spec.name!r}: joints {loose} are neither arm joints nor driven by "
                f"the finger joints {list(spec.finger_joints)}"
            )
        return {j: drive[j] for j in moving}

    # ------------------------------------------------------------------ helpers

    @cached_property
    def finger_links(self) -> tuple[str, ...]:
        """Names of the links moved by the finger joints (with the joints that mimic
        them): every link below one of those joints."""
        driven = {self.full_model.names[i] for i in range(1, self.full_model.njoints)}
        driven -= set(self.spec.arm_joints)
        out, frontier = (
            [],
            [c for kids in self.urdf.children.values() for j, c in kids if j in driven],
        )
        while frontier:
            link = frontier.pop(0)
            if link not in out:
                out.append(link)
                frontier += [c for _, c in self.urdf.children.get(link, [])]
        return tuple(out)

    @cached_property
    def hand_links(self) -> tuple[str, ...]:
        """The ee link and every link below it (the gripper: palm and fingers)."""
        out, frontier = [], [self.spec.ee_link]
        while frontier:
            link = frontier.pop(0)
            out.append(link)
            frontier += [c for _, c in self.urdf.children.get(link, [])]
        return tuple(out)

    def frame_id(self, frame: str) -> int:
        """Frame index in the reduced model."""
        if not self.model.existFrame(frame):
            raise PlanningError(f"robot {self.spec.name!r} has no frame {frame!r}")
        return self.model.getFrameId(frame)

    def full_q(self, q: np.ndarray, finger: float) -> np.ndarray:
        """(nq_full,) full-model configuration: arm `q` (7,) [rad], the finger joints at
        `finger` (the plan's value) and their mimic joints following."""
        x = np.empty(self.full_model.nq)
        x[self.arm_idx_q] = q
        x[self.finger_idx_q] = self.finger_mult * finger + self.finger_offset
        return x

    def unwrap(self, q: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """`q` (7,) with each continuous joint moved by whole turns to the angle nearest
        `ref` (7,) within its limits (the same pose of the arm, the shortest way there)."""
        q = np.array(q, dtype=np.float64)
        c = self.continuous
        if c.any():
            two_pi = 2.0 * np.pi
            near = ref[c] + (q[c] - ref[c] + np.pi) % two_pi - np.pi
            near = np.where(near > self.upper[c], near - two_pi, near)
            near = np.where(near < self.lower[c], near + two_pi, near)
            q[c] = near
        return q

    def random_q(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform configurations within the joint limits: (7,) or (n, 7) [rad]."""
        size = (self.n,) if n is None else (n, self.n)
        return rng.uniform(self.lower, self.upper, size=size)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True if `q` (..., 7) [rad] is inside the joint limits (+- tol)."""
        q = np.asarray(q)
        return bool(((q >= self.lower - tol) & (q <= self.upper + tol)).all())

    # ------------------------------------------------------------------ kinematics

    def fk(self, q: np.ndarray, frame: str | int | None = None) -> np.ndarray:
        """World pose (4, 4) of `frame` (name or id; default: the ee link) at q (7,) [rad]."""
        fid = self.ee_frame if frame is None else frame
        if isinstance(fid, str):
            fid = self.frame_id(fid)
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        M = pin.updateFramePlacement(self.model, self.data, fid)
        return self.base @ M.homogeneous

    def fk_base(self, q: np.ndarray, fid: int) -> pin.SE3:
        """Pose of frame `fid` in the robot BASE frame at q (7,) [rad] (no copy to numpy)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid)

    def frame_jacobian(self, q: np.ndarray, fid: int) -> tuple[pin.SE3, np.ndarray]:
        """(pose in the BASE frame, (6, 7) LOCAL frame Jacobian) of frame `fid` at q (7,) [rad].

        computeJointJacobians runs the forward pass (joint placements) and the Jacobians
        in one call; computeFrameJacobian alone does NOT update the joint placements.
        """
        pin.computeJointJacobians(self.model, self.data, q)
        M = pin.updateFramePlacement(self.model, self.data, fid)
        return M, pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL)
