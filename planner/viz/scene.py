"""What a plan shows: robot visual meshes, table, obstacles, parts, and the timeline.

Everything here is display-independent: the viewer (viser) and the offline
renderer both draw the same ``Mesh`` lists posed by the same ``Timeline``.

Robot geometry comes from the URDF's ``<visual>`` elements (for the Panda: the
``.dae`` meshes of example-robot-data, read by trimesh through pycollada, with
their material colours). A visual mesh that cannot be read falls back to the
link's collision mesh in grey (``RobotVisual.source`` says which was used).
Link poses come from pinocchio's full model (arm + fingers) of ``planner.robot.arm``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import trimesh

from graspdb.errors import GraspdbError
from graspdb.parts.task import parse_pose
from graspdb.transforms import rpy_matrix
from planner.plans.planfile import POSE_TOL, PlanFileError, StepInfo, describe_steps, pose
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec

MAX_JOINT_STEP = 0.03  # [rad] largest joint change between two animation frames
FINGER_FRAMES = 6  # frames to close or open the hand
FINGER_SECONDS = 0.3  # [s] of playback for a grasp or release (the plan gives them no time)
FRAME_PERIOD = 1 / 60  # [s] of a timed move between two frames, at least
TABLE_THICKNESS = 0.03  # [m] drawn below the table top
TABLE_CELL = 0.05  # [m] longest triangle edge of the drawn table
ROBOT_GREY = (0.62, 0.63, 0.65)  # collision-mesh fallback colour
PART_COLOURS = ((0.18, 0.42, 0.85), (0.95, 0.52, 0.12))  # A blue, B orange
TABLE_COLOUR = (0.80, 0.72, 0.58)
OBSTACLE_COLOUR = (0.72, 0.30, 0.30)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh to draw. vertices (n, 3) float64 [m]; faces (m, 3) int64;
    rgb (3,) float in 0..1; name: a stable label (viewer scene path, outlines)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgb: tuple[float, float, float]

    def transformed(self, T: np.ndarray) -> Mesh:
        """The mesh with its vertices mapped by the pose T (4, 4)."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return Mesh(self.name, v, self.faces, self.rgb)


def box_mesh(name: str, size, rgb, T: np.ndarray | None = None) -> Mesh:
    """An origin-centred box of full extents size (3,) [m], posed by T (4, 4)."""
    b = trimesh.creation.box(extents=np.asarray(size, dtype=np.float64))
    m = Mesh(name, np.asarray(b.vertices, np.float64), np.asarray(b.faces, np.int64), rgb)
    return m if T is None else m.transformed(T)


def _rgb(m: trimesh.Trimesh) -> tuple[float, float, float] | None:
    """A mesh's material or face colour, or None."""
    vis = m.visual
    mat = getattr(vis, "material", None)
    c = getattr(mat, "baseColorFactor", None) if mat is not None else None
    if c is None and mat is not None:
        c = getattr(mat, "main_color", None)
    if c is None and getattr(vis, "kind", None) in ("face", "vertex"):
        c = np.asarray(vis.face_colors).mean(axis=0)
    if c is None:
        return None
    c = np.asarray(c, dtype=np.float64)[:3]
    return tuple(float(x) for x in (c / 255.0 if c.max() > 1.0 else c))


def load_meshes(path: str | Path, name: str, rgb=None, scale=(1.0, 1.0, 1.0)) -> list[Mesh]:
    """A mesh file -> one Mesh per colour (its own colours unless ``rgb`` is given)."""
    scene = trimesh.load(str(path), force="scene")
    by_colour: dict[tuple, list[trimesh.Trimesh]] = {}
    for m in scene.dump(concatenate=False):
        if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0:
            continue
        c = rgb or _rgb(m) or ROBOT_GREY
        by_colour.setdefault(tuple(round(x, 3) for x in c), []).append(m)
    out = []
    S = np.asarray(scale, dtype=np.float64)
    for i, (c, ms) in enumerate(by_colour.items()):
        v, f, off = [], [], 0
        for m in ms:
            v.append(np.asarray(m.vertices, np.float64) * S)
            f.append(np.asarray(m.faces, np.int64) + off)
            off += len(m.vertices)
        out.append(Mesh(f"{name}/{i}", np.concatenate(v), np.concatenate(f), c))
    return out


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    o = el.find("origin") if el is not None else None
    if o is not None:
        T[:3, 3] = [float(x) for x in o.get("xyz", "0 0 0").split()]
        T[:3, :3] = rpy_matrix([float(x) for x in o.get("rpy", "0 0 0").split()])
    return T


def _resolve(uri: str, package_dirs: tuple[str, ...], urdf: str) -> Path:
    if uri.startswith("package://"):
        rel = uri[len("package://") :]
        for d in package_dirs:
            if (Path(d) / rel).is_file():
                return Path(d) / rel
        return Path(package_dirs[0]) / rel
    if uri.startswith("file://"):
        uri = uri[len("file://") :]
    return Path(urdf).parent / uri


def _geometry(el, name: str, rgb, package_dirs, urdf) -> list[Mesh]:
    """A URDF <geometry> -> meshes in the element's frame (mesh, box, cylinder, sphere)."""
    g = el.find("geometry")
    if g is None:
        return []
    mesh = g.find("mesh")
    if mesh is not None:
        scale = [float(x) for x in mesh.get("scale", "1 1 1").split()]
        path = _resolve(mesh.get("filename", ""), package_dirs, urdf)
        return load_meshes(path, name, rgb, scale)
    box = g.find("box")
    if box is not None:
        return [box_mesh(name, [float(x) for x in box.get("size").split()], rgb or ROBOT_GREY)]
    cyl = g.find("cylinder")
    if cyl is not None:
        c = trimesh.creation.cylinder(
            radius=float(cyl.get("radius")), height=float(cyl.get("length"))
        )
        return [Mesh(name, np.asarray(c.vertices), np.asarray(c.faces), rgb or ROBOT_GREY)]
    sph = g.find("sphere")
    if sph is not None:
        s = trimesh.creation.icosphere(2, radius=float(sph.get("radius")))
        return [Mesh(name, np.asarray(s.vertices), np.asarray(s.faces), rgb or ROBOT_GREY)]
    return []


class RobotVisual:
    """The robot's visual meshes per link and their world poses.

    meshes : link name -> [Mesh] in the link frame;  source : 'visual' or 'collision'
    (the latter when a visual mesh could not be read, e.g. without pycollada).
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        spec = robot.spec
        root = ET.parse(spec.urdf).getroot()
        fm = robot.full_model
        self.frame_ids: dict[str, int] = {}
        self.meshes: dict[str, list[Mesh]] = {}
        self.source = "visual"
        for link in root.findall("link"):
            lname = link.get("name")
            if not fm.existFrame(lname):
                continue
            ms: list[Mesh] = []
            try:
                for k, vis in enumerate(link.findall("visual")):
                    rgb = _urdf_colour(vis, root)
                    for m in _geometry(vis, f"{lname}/v{k}", rgb, spec.package_dirs, spec.urdf):
                        ms.append(m.transformed(_origin(vis)))
            except (ValueError, OSError, ImportError, GraspdbError):
                # pycollada missing or an unreadable file: show the collision shape instead
                self.source = "collision"
                ms = []
                for k, col in enumerate(link.findall("collision")):
                    for m in _geometry(
                        col, f"{lname}/c{k}", ROBOT_GREY, spec.package_dirs, spec.urdf
                    ):
                        ms.append(m.transformed(_origin(col)))
            if ms:
                self.meshes[lname] = ms
                self.frame_ids[lname] = fm.getFrameId(lname)

    def link_poses(self, q: np.ndarray, finger: float) -> dict[str, np.ndarray]:
        """World pose (4, 4) of each link with meshes at arm q (7,) [rad], finger [m]."""
        r = self.robot
        x = r.full_q(np.asarray(q, dtype=np.float64), float(finger))
        pin.framesForwardKinematics(r.full_model, r.full_data, x)
        return {
            name: r.base @ r.full_data.oMf[fid].homogeneous for name, fid in self.frame_ids.items()
        }

    def posed(self, q: np.ndarray, finger: float) -> list[Mesh]:
        """All robot meshes in the world at (q, finger)."""
        out = []
        for link, T in self.link_poses(q, finger).items():
            out.extend(m.transformed(T) for m in self.meshes[link])
        return out


def _urdf_colour(vis, root) -> tuple[float, float, float] | None:
    mat = vis.find("material")
    if mat is None:
        return None
    col = mat.find("color")
    if col is None:  # a named material defined at the top level
        for m in root.findall("material"):
            if m.get("name") == mat.get("name") and m.find("color") is not None:
                col = m.find("color")
    if col is None:
        return None
    r, g, b = (float(x) for x in col.get("rgba", "0.6 0.6 0.6 1").split()[:3])
    return (r, g, b)


@cache
def robot_visual(model: str, base: tuple) -> RobotVisual:
    """The (cached) visual robot of a plan: model name and base pose as a tuple of 16."""
    return RobotVisual(Robot(robot_spec(model), np.array(base, dtype=np.float64).reshape(4, 4)))


@dataclass(frozen=True, eq=False)
class Frame:
    """One animation frame. step: index into the plan's steps (-1: the start);
    q (7,) [rad]; finger [m]; parts: name -> world pose (4, 4); held: part or None;
    time: execution time [s] (None in an untimed plan); wall: playback time [s] at speed 1
    (the execution time plus FINGER_SECONDS per grasp and release so far)."""

    step: int
    q: np.ndarray
    finger: float
    parts: dict[str, np.ndarray]
    held: str | None
    time: float | None = 0.0
    wall: float = 0.0


@dataclass(frozen=True)
class Keyframe:
    """A picture worth taking: frame index, kind ('grasp', 'release', 'final'), title."""

    frame: int
    kind: str
    title: str


class PlanScene:
    """A found plan made drawable: static meshes, part meshes, robot, frames, keyframes.

    static : table and obstacles in the world;  parts : name -> [Mesh] in the part frame
    frames : the animation: a timed move's trajectory samples (at least FRAME_PERIOD
    apart), an untimed move's path interpolated linearly (at most MAX_JOINT_STEP rad
    per frame, 1/30 s each);  steps : a StepInfo per plan step
    step_frames : (first, last) frame index of each step
    timed : every move has a trajectory;  duration : execution time [s] (None if untimed)
    """

    def __init__(self, doc: dict) -> None:
        if doc.get("status") != "found" or "steps" not in doc:
            raise PlanFileError("the plan is infeasible: no motion to show")
        self.doc = doc
        base = pose(doc["robot"].get("base", np.eye(4).tolist()), "robot.base")
        self.robot = robot_visual(str(doc["robot"].get("model", "panda")), tuple(base.ravel()))
        self.static = _static_meshes(doc["task"])
        self.part_names = list(doc["parts"])
        self.parts = {
            name: load_meshes(p["mesh"], f"part/{name}", PART_COLOURS[i % 2])
            for i, (name, p) in enumerate(doc["parts"].items())
        }
        self.finals = {n: pose(p["final"], f"parts.{n}.final") for n, p in doc["parts"].items()}
        self._build_frames()

    def _build_frames(self) -> None:
        doc = self.doc
        steps = doc["steps"]
        q = np.asarray(doc["start"], dtype=np.float64)
        first_move = next((s for s in steps if s["type"] == "move"), None)
        finger = float(first_move["finger"]) if first_move else self.robot.robot.finger_open
        parts = {n: pose(p["initial"], f"parts.{n}.initial") for n, p in doc["parts"].items()}
        held, ee_in_part = None, np.eye(4)
        frames = [Frame(-1, q, finger, dict(parts), None)]
        clock = wall = 0.0  # execution and playback time [s]
        self.timed = True
        spans, keys, at_goal = [], [], {}
        r = self.robot.robot

        def held_pose(qq):
            return r.fk(qq) @ np.linalg.inv(ee_in_part)

        for i, st in enumerate(steps):
            first = len(frames)
            if st["type"] == "move":
                path = np.asarray(st["path"], dtype=np.float64)
                tr = st.get("trajectory")
                if isinstance(tr, dict):  # timed: its samples, at their times
                    X = np.asarray(tr["positions"], dtype=np.float64)
                    dt = float(tr["dt"])
                    stride = max(1, round(FRAME_PERIOD / dt))
                    ks = list(range(stride, len(X) - 1, stride)) + [len(X) - 1]
                    timeline = [(X[k], k * dt) for k in ks]
                    span = (len(X) - 1) * dt
                else:  # untimed: the path, 1/30 s a frame
                    timeline = []
                    for a, b in zip(path[:-1], path[1:], strict=True):
                        n = max(1, math.ceil(float(np.abs(b - a).max()) / MAX_JOINT_STEP))
                        timeline += [(a + (b - a) * t, 0.0) for t in np.arange(1, n + 1) / n]
                    timeline = [(qq, (k + 1) / 30) for k, (qq, _) in enumerate(timeline)]
                    span = len(timeline) / 30
                    self.timed = False
                for qq, t in timeline:
                    if held:
                        parts = dict(parts, **{held: held_pose(qq)})
                    frames.append(Frame(i, qq, finger, parts, held, clock + t, wall + t))
                clock, wall = clock + span, wall + span
                q = path[-1]
            elif st["type"] in ("grasp", "release"):
                f1 = float(st["finger"])
                if st["type"] == "grasp":
                    held = st["part"]
                    ee_in_part = pose(st["ee_in_part"], f"steps[{i}].ee_in_part")
                for t in np.arange(1, FINGER_FRAMES + 1) / FINGER_FRAMES:
                    f = finger + (f1 - finger) * t
                    frames.append(Frame(i, q, f, parts, held, clock, wall + FINGER_SECONDS * t))
                finger, wall = f1, wall + FINGER_SECONDS
                if st["type"] == "release":
                    name = st["part"]
                    at_goal[i] = bool(
                        np.abs(parts[name][:3, 3] - self.finals[name][:3, 3]).max() < POSE_TOL
                    )
                    held = None
                    frames[-1] = Frame(i, q, finger, parts, None, clock, wall)
            spans.append((first, len(frames) - 1))
        if not self.timed:
            frames = [replace(f, time=None) for f in frames]
        self.frames: list[Frame] = frames
        self.walls = np.array([f.wall for f in frames])
        self.duration = clock if self.timed else None
        self.step_frames: list[tuple[int, int]] = spans
        self.steps: list[StepInfo] = describe_steps(doc, at_goal)
        for info, (_a, b) in zip(self.steps, spans, strict=True):
            if info.kind in ("grasp", "release"):
                keys.append(Keyframe(b, info.kind, f"step {info.index + 1}: {info.text}"))
        keys.append(Keyframe(len(frames) - 1, "final", "the final assembly"))
        self.keyframes: list[Keyframe] = keys

    def frame_at(self, wall: float) -> int:
        """Index of the frame shown `wall` seconds into the playback at speed 1."""
        return int(
            np.clip(np.searchsorted(self.walls, wall, side="right") - 1, 0, len(self.walls) - 1)
        )

    def time_text(self, k: int) -> str:
        """The clock of frame k for people: execution time of the plan."""
        t = self.frames[k].time
        if t is None:
            return "untimed plan (no trajectories): played at 30 frames/s"
        return f"**t = {t:.2f} s** of {self.duration:.2f} s"

    def meshes_at(self, k: int, parts: dict[str, np.ndarray] | None = None) -> list[Mesh]:
        """Everything in the world at frame k: static, parts (at ``parts``' poses, name ->
        (4, 4), when given: a physics replay's), robot."""
        fr = self.frames[k]
        out = list(self.static)
        for name, T in (fr.parts if parts is None else parts).items():
            out.extend(m.transformed(T) for m in self.parts[name])
        out.extend(self.robot.posed(fr.q, fr.finger))
        return out


def _static_meshes(task: dict) -> list[Mesh]:
    """Table (a slab under its top face) and the obstacle boxes, from the plan's task."""
    t = task.get("table", {})
    h = float(t.get("height", 0.0))
    cx, cy = (float(v) for v in t.get("center", [0.5, 0.0]))
    sx, sy = (float(v) for v in t.get("size", [1.0, 1.2]))
    T = np.eye(4)
    T[:3, 3] = [cx, cy, h - TABLE_THICKNESS / 2]
    slab = box_mesh("table", [sx, sy, TABLE_THICKNESS], TABLE_COLOUR, T)
    # small triangles: the rasteriser drops a triangle that reaches behind the eye
    v, f = trimesh.remesh.subdivide_to_size(slab.vertices, slab.faces, max_edge=TABLE_CELL)
    out = [Mesh("table", np.asarray(v, np.float64), np.asarray(f, np.int64), TABLE_COLOUR)]
    for i, o in enumerate(task.get("obstacles", []) or []):
        P = parse_pose(o["pose"], f"obstacles[{i}].pose")
        out.append(box_mesh(f"obstacle/{i}", o["size"], OBSTACLE_COLOUR, P))
    return out


def scene_bounds(meshes: list[Mesh], skip: tuple[str, ...] = ("table",)) -> np.ndarray:
    """(2, 3) min and max corner of the meshes' vertices (skipping the named ones) [m]."""
    pts = [m.vertices for m in meshes if m.name not in skip]
    allp = np.concatenate(pts) if pts else np.zeros((1, 3))
    return np.stack([allp.min(axis=0), allp.max(axis=0)])
