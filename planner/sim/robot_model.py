"""The robot of a plan as a MuJoCo model: its URDF imported with collision geometry only.

MuJoCo's URDF importer reads the file with ``<visual>`` dropped and ``package://`` URIs
made absolute; it turns each ``<mimic>`` joint into a joint equality (the Panda's second
finger, the 2F-85's five followers). Collision meshes MuJoCo cannot decode (the Gen3's
arm links collide with their ``.dae`` meshes) are converted to STL in memory by trimesh.

On top of the import (``RobotSim``):
- every arm joint gets a position servo, torque = kp (q_ref - q) + kv (qd_ref - qd) clipped
  to the URDF's effort limit, and its armature; kp, kv and the armature are the robot data
  file's ``[sim]`` table (``planner/robot/robot_data/NAME.toml``), whose comment gives their
  source. The links' weight is compensated (``gravcomp``), as the arm's controller does.
- the gripper's driving joint gets a servo whose force is clipped to the gripper's grip
  force (``graspdb/grippers/gripper_data/NAME.toml`` ``[sim]``): it squeezes with that force.
- the robot's geoms collide with the world's (parts, table, obstacles), not each other.
No mocap body moves anything: the hand holds a part by friction only.
"""

from __future__ import annotations

import io
import re
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from graspdb.errors import TaskError
from graspdb.grippers.gripper import GRIPPER_DATA
from planner.robot.robots import ROBOT_DATA, robot_spec

ROBOT_PREFIX = ""  # the robot's MuJoCo names are its URDF's
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 1, 0  # collides with the world (bit 1), never itself
MESH_FORMATS = (".stl", ".obj", ".msh")  # what MuJoCo decodes itself


@dataclass(frozen=True)
class ServoGains:
    """One robot's servo data: kp [N m/rad], kv [N m s/rad], armature [kg m^2], each (7,);
    effort (7,) [N m], the URDF's limits; grip_force [N] per pad, close_speed [m/s];
    drive: the gripper's driving joint's kp, kv and armature, in its joint's units."""

    kp: np.ndarray
    kv: np.ndarray
    armature: np.ndarray
    effort: np.ndarray
    grip_force: float
    close_speed: float
    drive: tuple[float, float, float]


def _sim_table(path: Path, keys: tuple[str, ...]) -> dict:
    d = tomllib.loads(path.read_text()).get("sim")
    missing = [k for k in keys if d is None or k not in d]
    if missing:
        raise TaskError(
            f"{path.name} has no [sim] {', '.join(missing)}: the robot cannot be simulated"
        )
    return d


def servo_gains(model: str, urdf: str, arm_joints: tuple[str, ...], gripper: str) -> ServoGains:
    """The servo data of robot ``model`` from its and its gripper's data files."""
    rd = _sim_table(ROBOT_DATA / f"{model}.toml", ("kp", "kv", "armature"))
    drive_keys = ("drive_kp", "drive_kv", "drive_armature")
    gd = _sim_table(GRIPPER_DATA / f"{gripper}.toml", ("grip_force", "close_speed", *drive_keys))
    efforts = {
        j.get("name"): float(j.find("limit").get("effort", "inf"))
        for j in ET.parse(urdf).getroot().iter("joint")
        if j.find("limit") is not None
    }
    vals = [np.asarray(rd[k], dtype=float) for k in ("kp", "kv", "armature")]
    if any(v.shape != (len(arm_joints),) for v in vals):
        raise TaskError(f"{model}.toml [sim]: kp, kv and armature need {len(arm_joints)} values")
    return ServoGains(
        *vals,
        effort=np.array([efforts.get(j, np.inf) for j in arm_joints]),
        grip_force=float(gd["grip_force"]),
        close_speed=float(gd["close_speed"]),
        drive=tuple(float(gd[k]) for k in drive_keys),
    )


def _mesh_assets(text: str) -> tuple[str, dict[str, bytes]]:
    """The URDF text with meshes MuJoCo cannot read replaced by in-memory STL assets."""
    import trimesh  # only for the robots whose collision meshes are COLLADA

    assets: dict[str, bytes] = {}

    def repl(m: re.Match) -> str:
        path = Path(m.group(1))
        if path.suffix.lower() in MESH_FORMATS:
            return m.group(0)
        name = f"converted_{len(assets)}_{path.stem}.stl"
        mesh = trimesh.load(path, force="mesh")
        buf = io.BytesIO()
        mesh.export(buf, file_type="stl")
        assets[name] = buf.getvalue()
        return f'filename="{name}"'

    return re.sub(r'filename="([^"]+)"', repl, text), assets


def load_urdf_spec(urdf: str, share: str) -> mujoco.MjSpec:
    """The URDF as an MjSpec: collision geometry only, every link kept as a body."""
    text = Path(urdf).read_text()
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = text.replace("package://", share.rstrip("/") + "/")
    text, assets = _mesh_assets(text)
    compiler = (
        '<mujoco><compiler strippath="false" discardvisual="true" fusestatic="false"/></mujoco>'
    )
    text = re.sub(r"(<robot\b[^>]*>)", r"\1" + compiler, text, count=1)
    return mujoco.MjSpec.from_string(text, assets=assets)


@dataclass
class RobotSim:
    """The robot's part of the scene, with the names used to find it after compiling.

    arm_joints, finger_joint, ee_body: MuJoCo names (prefixed); gains: its servo data."""

    arm_joints: tuple[str, ...]
    finger_joint: str
    ee_body: str
    gripper_bodies: tuple[str, ...]
    gains: ServoGains
    finger_range: tuple[float, float]


def robot_world(model: str, base: np.ndarray) -> tuple[mujoco.MjSpec, RobotSim]:
    """A world holding robot ``model`` (its data file's URDF) at ``base`` (4, 4), and the
    robot's names in it. (The robot is the world rather than attached to one: attaching
    renames the files of the meshes converted in memory.)"""
    spec = robot_spec(model)
    gains = servo_gains(model, spec.urdf, spec.arm_joints, spec.gripper)
    robot = load_urdf_spec(spec.urdf, spec.package_dirs[0])
    for body in robot.bodies:
        body.gravcomp = 1.0
    for geom in robot.geoms:
        geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
        geom.friction = [0.0, 0.0, 0.0]  # the part's mu rules (MuJoCo takes the larger)
    for name, kp, kv, arm, eff in zip(
        spec.arm_joints, gains.kp, gains.kv, gains.armature, gains.effort, strict=True
    ):
        robot.joint(name).armature = arm
        _servo(robot, name, kp, kv, eff)
    drive = spec.finger_joints[0]
    lo, hi = (float(v) for v in robot.joint(drive).range)
    kp, kv, armature = gains.drive
    robot.joint(drive).armature = armature
    # The URDF's effort on the finger joint (the Panda's 100 N) is not the hand's force:
    # the gripper data's grip force limits the servo instead.
    robot.joint(drive).actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
    # its force limit (here the grip force, a placeholder) is set per grasp (replay)
    _servo(robot, drive, kp, kv, gains.grip_force)

    ee = spec.ee_link
    gripper_bodies = tuple(ROBOT_PREFIX + b for b in _below(robot, ee))
    for body in robot.worldbody.bodies:  # the links fixed to the URDF's root
        T = np.eye(4)
        T[:3, :3] = _matrix(body.quat)
        T[:3, 3] = body.pos
        T = np.asarray(base, dtype=float) @ T
        body.pos, body.quat = T[:3, 3], _quat(T[:3, :3])
    return robot, RobotSim(
        arm_joints=tuple(ROBOT_PREFIX + j for j in spec.arm_joints),
        finger_joint=ROBOT_PREFIX + drive,
        ee_body=ROBOT_PREFIX + ee,
        gripper_bodies=gripper_bodies,
        gains=gains,
        finger_range=(lo, hi),
    )


def _below(robot: mujoco.MjSpec, link: str) -> list[str]:
    """Names of the bodies below ``link`` (the fingers and their linkage)."""
    out, todo = [], list(robot.body(link).bodies)
    while todo:
        b = todo.pop()
        out.append(b.name)
        todo.extend(b.bodies)
    return out


def _servo(robot: mujoco.MjSpec, joint: str, kp: float, kv: float, effort: float) -> None:
    """A position servo whose reference is the actuator's state: ``act`` integrates
    ``ctrl`` (a reference velocity) and the force, kp act - kp q - kv qd, uses the
    integrated value of the step (``actearly``). A reference that runs linearly between
    two plan samples is then one state and one constant control, and MuJoCo steps it
    without Python in between (``mj_step(m, d, n)``)."""
    act = robot.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
    act.actearly = True
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.gainprm[0] = kp
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    act.biasprm[:3] = [0.0, -kp, -kv]
    if np.isfinite(effort):
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]


def _matrix(q) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=float))
    return R.reshape(3, 3)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q
