"""The built-in robots: their data files (``planner/robot/robot_data/NAME.toml``) and a cache of
loaded models.

A robot is data. Its file names the installed package that ships the URDF and SRDF,
the arm joints, the hand link, the finger joints, the gripper record and the limits the
URDF lacks (see ``panda.toml``). Adding a robot is adding a file.
"""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path

import numpy as np

from graspdb.errors import TaskError, choices
from graspdb.grippers.gripper import package_share
from planner.robot.arm import Robot, RobotSpec

ROBOT_DATA = Path(__file__).with_name("robot_data")
_REQUIRED = "name package urdf srdf arm_joints ee_link finger_joints gripper home".split()
_CACHE_SIZE = 8  # loaded models kept per process (a service worker serves many queries)


def robot_names() -> list[str]:
    """The model names a task's ``robot.model`` may give."""
    return sorted(p.stem for p in ROBOT_DATA.glob("*.toml"))


@functools.cache
def robot_spec(model: str) -> RobotSpec:
    """The RobotSpec of a built-in model; TaskError lists the known ones."""
    path = ROBOT_DATA / f"{model}.toml"
    if not isinstance(model, str) or not path.is_file():
        raise TaskError(f"unknown robot.model {model!r}; known models: {choices(robot_names())}")
    d = tomllib.loads(path.read_text())
    missing = [k for k in _REQUIRED if k not in d]
    if missing:
        raise TaskError(f"robot data {path.name} lacks {', '.join(missing)}")
    share = package_share(d["package"], d.get("share", "cmeel.prefix/share"))
    limits = d.get("limits", {})
    return RobotSpec(
        name=d["name"],
        urdf=str(share / d["urdf"]),
        srdf=str(share / d["srdf"]),
        package_dirs=(str(share),),
        arm_joints=tuple(d["arm_joints"]),
        finger_joints=tuple(d["finger_joints"]),
        ee_link=d["ee_link"],
        tcp_frame=d.get("tcp_frame", d["ee_link"]),
        gripper=d["gripper"],
        home=tuple(float(v) for v in d["home"]),
        acceleration=_tuple(limits.get("acceleration")),
        jerk=_tuple(limits.get("jerk")),
        finger_open=None if "finger_open" not in d else float(d["finger_open"]),
    )


def _tuple(values) -> tuple[float, ...] | None:
    return None if values is None else tuple(float(v) for v in values)


_ROBOTS: dict[tuple, Robot] = {}


def robot_for(spec: RobotSpec, base: np.ndarray) -> Robot:
    """The robot model for a spec and base pose, loaded once per process."""
    key = (spec, tuple(np.round(np.asarray(base, dtype=float), 12).ravel()))
    if key not in _ROBOTS:
        if len(_ROBOTS) >= _CACHE_SIZE:
            _ROBOTS.pop(next(iter(_ROBOTS)))
        _ROBOTS[key] = Robot(spec, base=base)
    return _ROBOTS[key]
