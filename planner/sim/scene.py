"""The world of a plan as a compiled MuJoCo model: robot, parts, table and obstacles.

- Parts are free bodies whose collision geoms are the database's exact convex pieces
  (MuJoCo collides a mesh as its convex hull, so the raw mesh never is one), each grown
  across its seams with the others (planner/sim/seams.py says why). Their mass
  is the task part's ``density`` [kg/m^3] (default ``SIM_DENSITY``) times the stored
  mesh's volume, with its centre of mass and inertia; their friction the task part's
  ``friction`` (default ``SIM_FRICTION``, check-plan's cone). MuJoCo takes the larger
  of two geoms' friction: the robot, table and obstacles carry 0, so a part's own rules.
- Table and obstacles are static boxes.
- Solver: elliptic friction cones, ``impratio`` SIM_IMPRATIO (MuJoCo Menagerie's 2F-85
  value), the implicit-in-velocity integrator (stiff servos), ``multiccd`` (on in MuJoCo
  4) so that flat faces touch at several points (a pad resists torque), island sleeping
  (a part at rest costs nothing until something touches it), timestep SIM_TIMESTEP
  (the replay changes it: SIM_TIMESTEP_GRIP, SIM_TIMESTEP_FREE) and contacts
  as stiff as the step allows (graspdb/tolerances.py says why).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import NotFoundError, TaskError
from graspdb.parts.task import parse_pose
from graspdb.store import Database, part_by_file, part_by_geometry, read_pieces
from planner.plans.planfile import pose
from planner.sim.robot_model import RobotSim, _quat, robot_world
from planner.sim.seams import grown_pieces

WORLD_CONTYPE, WORLD_CONAFFINITY = 2, 3  # parts, table, obstacles: touch each other and the robot


@dataclass(frozen=True)
class SimPart:
    """One part in the model. body: MuJoCo body id; qpos: its free joint's qpos address;
    com (3,) [m] in its mesh frame; mass [kg]; density [kg/m^3]; friction mu."""

    name: str
    body: int
    qpos: int
    com: np.ndarray
    mass: float
    density: float
    friction: float
    geoms: frozenset[int]
    geom_mask: np.ndarray  # (ngeom,) bool: its geoms


@dataclass
class Scene:
    """A compiled model and the ids the replay needs."""

    model: mujoco.MjModel
    robot: RobotSim
    parts: dict[str, SimPart]
    arm_qpos: np.ndarray  # (7,) qpos addresses of the arm joints
    arm_dof: np.ndarray  # (7,) dof addresses
    arm_act: np.ndarray  # (7,) actuator ids
    arm_ref: np.ndarray  # (7,) their states' addresses in ``act``: the servo references
    finger_qpos: int
    finger_act: int
    finger_ref: int  # the finger servo's state address in ``act``
    ee_body: int
    gripper_geoms: frozenset[int]
    gripper_mask: np.ndarray  # (ngeom,) bool: the gripper's geoms


def _part_number(spec: dict, key: str, default: float, name: str) -> float:
    v = spec.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v <= 0:
        raise TaskError(f"parts.{name}.{key} must be a positive number, got {v!r}")
    return float(v)


def _stored_part(db: Database, name: str, sha: str):
    with db.session() as s:
        rec = part_by_file(s, sha) or part_by_geometry(s, sha)
        if rec is None:
            raise NotFoundError(
                f"part {name} (sha256 {sha[:12]}) is not in the database",
                command=["build", "--task", "<the plan's task>"],
            )
        return rec, read_pieces(s, rec.id)


def build_scene(doc: dict, db: Database) -> Scene:
    """The model of plan ``doc`` (a found plan, see planner.plans.planfile.load_plan), its
    parts' pieces read from ``db``. TaskError for an unknown robot or a bad part key."""
    world, robot = robot_world(doc["robot"]["model"], pose(doc["robot"]["base"], "robot.base"))
    opt = world.option
    opt.timestep = tol.SIM_TIMESTEP
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = tol.SIM_IMPRATIO
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP  # resting parts cost nothing
    world.compiler.autolimits = True
    solref = [tol.SIM_SOLREF_STEPS * tol.SIM_TIMESTEP, 1.0]  # the replay sets it per step

    task = doc["task"]
    table = task.get("table", {})
    size = np.asarray(table.get("size", [1.0, 1.2]), dtype=float)
    centre = np.asarray(table.get("center", [0.5, 0.0]), dtype=float)
    height = float(table.get("height", 0.0))
    half = [size[0] / 2, size[1] / 2, tol.TABLE_THICKNESS / 2]
    _box(world.worldbody, "table", half, [*centre, height - half[2]], np.eye(3))
    for i, ob in enumerate(task.get("obstacles", [])):
        T = parse_pose(ob.get("pose"), f"obstacles[{i}].pose")
        half = np.asarray(ob["size"], dtype=float) / 2
        _box(world.worldbody, f"obstacle{i}", half, T[:3, 3], T[:3, :3])

    specs = {}
    for name, p in doc["parts"].items():
        tp = task.get("parts", {}).get(name, {})
        density = _part_number(tp, "density", tol.SIM_DENSITY, name)
        mu = _part_number(tp, "friction", tol.SIM_FRICTION, name)
        rec, pieces = _stored_part(db, name, p["sha256"])
        T = pose(p["initial"], f"parts.{name}.initial")
        body = world.worldbody.add_body(name=f"part/{name}", pos=T[:3, 3], quat=_quat(T[:3, :3]))
        body.add_freejoint(name=f"part/{name}")
        body.explicitinertial = True
        body.mass = density * rec.volume
        body.ipos = np.asarray(rec.com, dtype=float)
        J = density * np.asarray(rec.inertia, dtype=float)
        body.fullinertia = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
        for k, V in enumerate(grown_pieces(pieces, rec.vertices, rec.faces)):
            mesh = world.add_mesh(name=f"part/{name}/{k}")
            mesh.uservert = np.asarray(V, dtype=np.float32).ravel()  # MuJoCo takes the hull
            mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # unused: explicit
            g = body.add_geom(name=f"part/{name}/{k}", type=mujoco.mjtGeom.mjGEOM_MESH)
            g.meshname = mesh.name
            g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
            # torsional friction (condim 4): a pad touches over a patch, not a point, and
            # resists twisting; rolling is not resisted (condim 6 would)
            g.condim = 4
            g.friction = [mu, mu * tol.SIM_PATCH_RADIUS, 0.0]
            g.mass = 0.0
        specs[name] = (body.mass, np.asarray(rec.com, dtype=float), density, mu)

    for g in world.geoms:
        g.solref, g.solimp = solref, list(tol.SIM_SOLIMP)[:3] + [0.5, 2.0]
    for eq in world.equalities:  # the URDF's <mimic> joints, name1 following name2
        eq.solref, eq.solimp = solref, list(tol.SIM_SOLIMP)[:3] + [0.5, 2.0]
        world.joint(eq.name1).armature = tol.SIM_MIMIC_ARMATURE
    model = world.compile()
    return _scene(model, robot, specs)


def _box(parent, name, half, pos, R) -> None:
    g = parent.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=pos)
    g.quat = _quat(R)
    g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    g.friction = [0.0, 0.0, 0.0]


def _scene(model: mujoco.MjModel, robot: RobotSim, specs: dict) -> Scene:
    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def aid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    def bid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    arm = np.array([jid(j) for j in robot.arm_joints])
    parts = {}
    for name, (mass, com, density, mu) in specs.items():
        b = bid(f"part/{name}")
        geoms = frozenset(np.flatnonzero(model.geom_bodyid == b).tolist())
        qpos = int(model.jnt_qposadr[jid(f"part/{name}")])
        mask = model.geom_bodyid == b
        parts[name] = SimPart(name, b, qpos, com, float(mass), density, mu, geoms, mask)
    grip = {bid(n) for n in robot.gripper_bodies}
    arm_act = np.array([aid(j) for j in robot.arm_joints])
    grip_mask = np.isin(model.geom_bodyid, list(grip))
    return Scene(
        model=model,
        robot=robot,
        parts=parts,
        arm_qpos=model.jnt_qposadr[arm].copy(),
        arm_dof=model.jnt_dofadr[arm].copy(),
        arm_act=arm_act,
        arm_ref=model.actuator_actadr[arm_act].copy(),
        finger_qpos=int(model.jnt_qposadr[jid(robot.finger_joint)]),
        finger_act=aid(robot.finger_joint),
        finger_ref=int(model.actuator_actadr[aid(robot.finger_joint)]),
        ee_body=bid(robot.ee_body),
        gripper_geoms=frozenset(np.flatnonzero(grip_mask).tolist()),
        gripper_mask=grip_mask,
    )
