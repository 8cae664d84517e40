"""Reading and validating ``graspdb-task/1`` and ``graspdb-task/2`` tasks
(../shared/formats/README.md).

The offline builder needs the task's parts and their assembly (``graspdb build
--task``) and the planner needs all of it, so the reader lives here, below both. Every
problem is a one-line TaskError or PoseError naming the key and the value.

Format 1 has exactly two parts and ``assembly.relative`` (B's frame in A's); format 2
has two to TASK_MAX_PARTS parts, each with its ``assembled`` pose in the assembly frame.
A format-1 task is read as a format-2 one too: ``Task.assembled`` gives A at the
identity and B at ``relative`` (``Task.format`` says which it was: plans for format-1
tasks stay ``graspdb-plan/1``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from graspdb.errors import PoseError, TaskError
from graspdb.geometry.support import resting_error as _resting
from graspdb.parts.inputs import read_capped
from graspdb.tolerances import QUAT_NORM_TOL, TASK_MAX_BYTES, TASK_MAX_PARTS
from graspdb.transforms import quat_matrix, rpy_matrix

if TYPE_CHECKING:
    from graspdb.parts.screw import Screw

TASK_FORMAT = "graspdb-task/1"
DEFAULT_ROBOT = "panda"  # robot.model when a task does not say (its data names its gripper)
TASK_FORMAT_2 = "graspdb-task/2"
TASK_FORMATS = (TASK_FORMAT, TASK_FORMAT_2)


def _numbers(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise PoseError(f"{where}: expected a list of {n} numbers, got {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise PoseError(f"{where}: expected numbers, got {v!r}")
        try:  # TOML and JSON integers are unbounded: 10**400 has no float
            f = float(v)
        except OverflowError:
            f = math.inf
        if not math.isfinite(f):
            raise PoseError(f"{where}: {_short_number(v)} is not a finite number")
        out.append(f)
    return np.array(out)


def _short_number(v) -> str:
    text = str(v)
    return text if len(text) <= 24 else f"{text[:12]}...({len(text)} digits)"


def parse_pose(spec, where: str) -> np.ndarray:
    """``{xyz, rpy}`` or ``{xyz, quat = [w, x, y, z]}`` -> (4, 4) (the format's two forms)."""
    if not isinstance(spec, dict):
        raise PoseError(f"{where}: expected a pose {{xyz = [...], rpy = [...]}}, got {spec!r}")
    keys = set(spec)
    if "xyz" not in keys or len(keys & {"rpy", "quat"}) != 1 or keys - {"xyz", "rpy", "quat"}:
        raise PoseError(
            f"{where}: a pose needs 'xyz' and exactly one of 'rpy' or 'quat', got keys "
            f"{sorted(keys)}"
        )
    T = np.eye(4)
    T[:3, 3] = _numbers(spec["xyz"], 3, f"{where}.xyz")
    if "rpy" in spec:
        T[:3, :3] = rpy_matrix(_numbers(spec["rpy"], 3, f"{where}.rpy"))
    else:
        q = _numbers(spec["quat"], 4, f"{where}.quat")
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            raise PoseError(f"{where}.quat: norm is {norm:.6g}, not 1 (give a unit quaternion)")
        T[:3, :3] = quat_matrix(q / norm)
    return T


def pose_spec(T: np.ndarray) -> dict:
    """A (4, 4) pose as the task format's ``{xyz, quat}``."""
    # scipy-heavy: only when a pose is written out; the planner's online path loads no scipy
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return dict(xyz=[float(v) for v in T[:3, 3]], quat=[float(w), float(x), float(y), float(z)])


@dataclass(frozen=True)
class Table:
    """The supporting plane. height [m], center (2,) [m], size (2,) [m]."""

    height: float
    center: np.ndarray
    size: np.ndarray

    @property
    def lo(self) -> np.ndarray:
        return self.center - self.size / 2

    @property
    def hi(self) -> np.ndarray:
        return self.center + self.size / 2


@dataclass(frozen=True)
class TaskPart:
    """name; mesh: absolute path (None for a part named by the service); initial (4, 4)."""

    name: str
    mesh: Path | None
    initial: np.ndarray
    stored: str | None = None  # a stored part's name or sha256 (service requests)


@dataclass(frozen=True)
class Obstacle:
    """A static box: size (3,) [m], pose (4, 4) of its centre."""

    size: np.ndarray
    pose: np.ndarray


@dataclass(frozen=True)
class Task:
    """A parsed task.

    Format 1: ``parts`` is ordered [A, B]; ``relative`` is B's frame in A's. Format 2:
    ``parts`` in the file's order, ``relative`` None. Either way ``assembled`` maps each
    part's name to its (4, 4) pose in the assembly frame (format 1: A at the identity).
    """

    robot_model: str
    robot_base: np.ndarray
    robot_start: np.ndarray | None
    table: Table
    parts: list[TaskPart]
    relative: np.ndarray | None
    at: np.ndarray
    obstacles: list[Obstacle] = field(default_factory=list)
    raw: dict = field(default_factory=dict)  # the task as read, mesh paths absolute
    source: str = "<task>"
    format: str = TASK_FORMAT
    poses: dict[str, np.ndarray] | None = None  # format 2: the parts' assembled poses
    screws: dict[str, Screw] = field(default_factory=dict)  # format 2: threaded parts' helices

    @property
    def assembled(self) -> dict[str, np.ndarray]:
        """name -> (4, 4) pose of the part's mesh frame in the assembly frame."""
        if self.poses is not None:
            return dict(self.poses)
        a, b = (p.name for p in self.parts)
        return {a: np.eye(4), b: np.asarray(self.relative, dtype=np.float64).copy()}

    @property
    def multi(self) -> bool:
        """A format-2 task (planned as a sequence; its plan is ``graspdb-plan/2``)."""
        return self.format == TASK_FORMAT_2

    def part(self, name: str) -> TaskPart:
        for p in self.parts:
            if p.name == name:
                return p
        raise TaskError(f"no part {name!r} in the task; parts: {[p.name for p in self.parts]}")


def load_task(path: str | Path) -> Task:
    """Read a TOML task file; mesh paths are resolved relative to it."""
    path = Path(path)
    data = read_capped(path, TASK_MAX_BYTES, "the task", TaskError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TaskError(
            f"{path}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset {exc.start}); "
            "a task is a TOML file"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        dup = _duplicate_part(text, str(exc))
        if dup:
            raise TaskError(f"{path}: {dup}") from None
        raise TaskError(f"{path}: not valid TOML ({exc})") from None
    return parse_task(data, base_dir=path.resolve().parent, source=str(path))


# Patterns, compiled (and cached by re) on a TOML error only: not by every task read.
_HEADER = r"^\s*\[\s*parts\s*\.\s*(\"([^\"]*)\"|'([^']*)'|[A-Za-z0-9_-]+)\s*\]"
_SECTION = r"^\s*\["
_KEY = r"^\s*(\"([^\"]*)\"|'([^']*)'|[A-Za-z0-9_-]+)\s*[=.]"


def _name(m: re.Match) -> str:
    whole, dq, sq = m.group(1), m.group(2), m.group(3)
    return dq if dq is not None else sq if sq is not None else whole


def _duplicate_part(text: str, error: str) -> str | None:
    """The one-line message for a TOML error that is a part name used twice
    (``[parts.X]`` twice, or ``X = {...}`` twice under ``[parts]``), else None."""
    m = re.search(r"at line (\d+)", error)
    if not m:
        return None
    bad = int(m.group(1))
    lines = text.splitlines()
    seen: dict[str, int] = {}
    in_parts = False
    for no, line in enumerate(lines[:bad], start=1):
        name = None
        h = re.match(_HEADER, line)
        if h:
            name, in_parts = _name(h), False
        elif re.match(_SECTION, line):
            in_parts = re.match(r"^\s*\[\s*parts\s*\]", line) is not None
        elif in_parts:
            k = re.match(_KEY, line)
            name = _name(k) if k else None
        if name is None:
            continue
        if no == bad and name in seen:
            return (
                f"part name {name!r} is used twice (lines {seen[name]} and {no}): every "
                "[parts.NAME] needs its own name"
            )
        seen.setdefault(name, no)
    return None


def _section(data: dict, key: str, where: str) -> dict:
    value = data.get(key)
    if not isinstance(value, dict):
        raise TaskError(f"{where}: missing [{key}] table")
    return value


def parse_task(data: dict, base_dir: Path | None = None, source: str = "<task>") -> Task:
    """Validate a task's structure (a dict from TOML or JSON).

    With ``base_dir`` every part needs ``mesh`` (a path relative to it); without
    it (service requests) every part names a stored part with ``part``.

    Long on purpose: the fields are validated in the order of the format's
    description, so the first error a user gets is the first one in their file.
    """
    if not isinstance(data, dict):
        raise TaskError(f"{source}: a task is a table/object, got {type(data).__name__}")
    fmt = data.get("format")
    if fmt not in TASK_FORMATS:
        raise TaskError(
            f"{source}: unknown task format {fmt!r}; this graspdb reads "
            f"{TASK_FORMAT!r} and {TASK_FORMAT_2!r}"
        )
    multi = fmt == TASK_FORMAT_2
    raw = {k: v for k, v in data.items()}
    robot = data.get("robot", {})
    if not isinstance(robot, dict):
        raise TaskError(f"{source}: [robot] must be a table")
    model = robot.get("model", DEFAULT_ROBOT)
    if not isinstance(model, str):
        raise TaskError(f"{source}: robot.model must be a name, got {model!r}")
    # The plan's copy of the task says which robot the default chose.
    raw["robot"] = dict(robot, model=model)
    base = parse_pose(robot["base"], "robot.base") if "base" in robot else np.eye(4)
    start = None
    if "start" in robot:
        vals = robot["start"]
        if not isinstance(vals, list) or not vals:
            raise TaskError(f"{source}: robot.start must be a list of joint values")
        start = _numbers(vals, len(vals), "robot.start")

    t = _section(data, "table", source)
    try:
        height = float(_numbers([t.get("height")], 1, "table.height")[0])
    except PoseError as exc:
        raise TaskError(str(exc)) from None
    table = Table(
        height,
        _numbers(t.get("center"), 2, "table.center"),
        _numbers(t.get("size"), 2, "table.size"),
    )
    if (table.size <= 0).any():
        raise TaskError(f"{source}: table.size must be positive, got {table.size.tolist()}")

    parts_in = data.get("parts")
    n = len(parts_in) if isinstance(parts_in, dict) else 0
    if not multi and n != 2:
        raise TaskError(f"{source}: a task has exactly two [parts.NAME] tables, got {n}")
    if multi and not 2 <= n <= TASK_MAX_PARTS:
        raise TaskError(
            f"{source}: a {TASK_FORMAT_2} task has 2 to {TASK_MAX_PARTS} [parts.NAME] "
            f"tables, got {n}"
        )
    parts = []
    raw_parts = {}
    poses: dict[str, np.ndarray] = {}
    screws: dict[str, Screw] = {}
    names = ["A", "B"] if set(parts_in) == {"A", "B"} and not multi else list(parts_in)
    for name in names:
        spec = parts_in[name]
        if not isinstance(spec, dict):
            raise TaskError(f"{source}: parts.{name} must be a table")
        initial = parse_pose(spec.get("initial"), f"parts.{name}.initial")
        if multi:
            if "assembled" not in spec:
                raise TaskError(
                    f"{source}: parts.{name}.assembled is missing: every part of a "
                    f"{TASK_FORMAT_2} task needs its pose in the assembly frame"
                )
            poses[name] = parse_pose(spec["assembled"], f"parts.{name}.assembled")
        if "screw" in spec:  # screw joints are format 2 only (check-plan refuses them in 1)
            if not multi:
                raise TaskError(
                    f"{source}: parts.{name}.screw: screw joints need format 2 ({TASK_FORMAT_2})"
                )
            # optional: only a threaded part's task loads the screw joints' module
            from graspdb.parts.screw import parse_screw

            screws[name] = parse_screw(spec["screw"], f"{source}: parts.{name}.screw")
        mesh = stored = None
        if base_dir is not None:
            if not isinstance(spec.get("mesh"), str):
                raise TaskError(f"{source}: parts.{name}.mesh must be a path to a mesh file")
            mesh = (base_dir / spec["mesh"]).resolve()
            if not mesh.is_file():
                raise TaskError(f"{source}: parts.{name}.mesh: no file {mesh}")
        else:
            stored = spec.get("part")
            if not isinstance(stored, str) or not stored:
                raise TaskError(
                    f"{source}: parts.{name}.part must name a stored part (name or sha256)"
                )
        parts.append(TaskPart(name, mesh, initial, stored))
        raw_parts[name] = dict(spec, **({"mesh": str(mesh)} if mesh else {}))
    raw["parts"] = raw_parts

    asm = _section(data, "assembly", source)
    relative = None if multi else parse_pose(asm.get("relative"), "assembly.relative")
    at = _numbers(asm.get("at"), 2, "assembly.at")

    obstacles = []
    obs = data.get("obstacles", [])
    if not isinstance(obs, list):
        raise TaskError(f"{source}: obstacles must be an array of tables [[obstacles]]")
    for i, o in enumerate(obs):
        if not isinstance(o, dict):
            raise TaskError(f"{source}: obstacles[{i}] must be a table")
        size = _numbers(o.get("size"), 3, f"obstacles[{i}].size")
        if (size <= 0).any():
            raise TaskError(f"{source}: obstacles[{i}].size must be positive")
        obstacles.append(Obstacle(size, parse_pose(o.get("pose"), f"obstacles[{i}].pose")))
    return Task(
        model, base, start, table, parts, relative, at, obstacles, raw, source, str(fmt),
        poses if multi else None, screws,
    )  # fmt: skip


def resting_error(
    vertices: np.ndarray, com: np.ndarray, pose: np.ndarray, table: Table
) -> str | None:
    """None if a part at ``pose`` rests stably on the table, else why not (with numbers).

    vertices : (n, 3) part frame;  com : (3,) part frame;  pose : (4, 4) world.
    The rule is the plan checker's (see :func:`graspdb.geometry.support.resting_error`).
    """
    return _resting(vertices, com, pose, table.height, table.lo, table.hi)
