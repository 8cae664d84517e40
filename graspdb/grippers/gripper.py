"""Grippers as data: the records (see :mod:`graspdb.grippers.gripper_record`) and their data files.

Each gripper is a TOML file in ``graspdb/grippers/gripper_data/`` naming the installed package
with its URDF, the hand link and the finger joint; :func:`load_gripper` builds the
record from that URDF. Two kinds: ``parallel`` (fingers sliding along the hand's y
axis: :mod:`graspdb.grippers.parallel`, the Franka Hand) and ``linkage`` (one joint and its
``<mimic>`` joints moving the fingers along arcs: :mod:`graspdb.grippers.linkage`, the Robotiq
2F-85). A third gripper of either kind is a third file, not new code.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING

from graspdb.errors import BuildError, NotFoundError, choices
from graspdb.grippers.gripper_record import LEFT, PALM, RIGHT, Gripper, box_corners
from graspdb.grippers.parallel import ParallelGripper, parallel_from_urdf
from graspdb.grippers.urdf import package_share, robot_share_dir
from graspdb.transforms import rpy_matrix

if TYPE_CHECKING:  # imported on first use (__getattr__ below)
    from graspdb.grippers.linkage import LinkageGripper

__all__ = [
    "LEFT",
    "PALM",
    "RIGHT",
    "Gripper",
    "LinkageGripper",
    "ParallelGripper",
    "box_corners",
    "gripper_from_urdf",
    "gripper_names",
    "load_gripper",
    "package_share",
    "panda_hand",
    "robot_share_dir",
    "rpy_matrix",
]

GRIPPER_DATA = Path(__file__).with_name("gripper_data")  # one TOML file per gripper
DEFAULT_GRIPPER = "panda_hand"  # what `graspdb build MESH...` builds for without --gripper
_REQUIRED = {
    "parallel": ("name", "package", "urdf", "hand_link", "finger_joint"),
    "linkage": ("name", "package", "urdf", "hand_link", "finger_joint", "closing_axis", "pads"),
}

gripper_from_urdf = parallel_from_urdf  # the parallel kind's builder, by its old name


def gripper_names() -> list[str]:
    """The names of the grippers described in ``graspdb/grippers/gripper_data``."""
    return sorted(p.stem for p in GRIPPER_DATA.glob("*.toml"))


@functools.lru_cache(maxsize=8)
def load_gripper(name: str) -> Gripper:
    """The gripper ``name`` built from its data file (graspdb/grippers/gripper_data/NAME.toml).

    The file names its kind, the installed package with the URDF, the hand link and the
    finger joint (see :func:`parallel_from_urdf`, :func:`linkage_from_urdf`).
    NotFoundError lists the known grippers.
    """
    import tomllib

    path = GRIPPER_DATA / f"{name}.toml"
    if not isinstance(name, str) or not path.is_file():
        raise NotFoundError(f"unknown gripper {name!r}; known grippers: {choices(gripper_names())}")
    spec = tomllib.loads(path.read_text())
    kind = spec.get("kind", "parallel")
    if kind not in _REQUIRED:
        raise BuildError(f"gripper data {path.name}: unknown kind {kind!r}")
    missing = [k for k in _REQUIRED[kind] if k not in spec]
    if missing:
        raise BuildError(f"gripper data {path.name} lacks {', '.join(missing)}")
    share = package_share(spec["package"], spec.get("share", "cmeel.prefix/share"))
    common = dict(name=spec["name"], hand_link=spec["hand_link"], share_dir=share)
    if kind == "parallel":
        return parallel_from_urdf(share / spec["urdf"], finger_joint=spec["finger_joint"], **common)
    # the linkage kind's modules (the 2F-85): not loaded where only the Franka Hand is used
    from graspdb.grippers.linkage_urdf import linkage_from_urdf

    return linkage_from_urdf(
        share / spec["urdf"],
        finger_joint=spec["finger_joint"],
        closing_axis=spec["closing_axis"],
        pads=spec["pads"],
        **common,
    )


def __getattr__(name: str):
    if name == "LinkageGripper":  # the linkage kind, imported on first use (see load_gripper)
        from graspdb.grippers.linkage import LinkageGripper

        return LinkageGripper
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def panda_hand(urdf_path: str | os.PathLike | None = None) -> ParallelGripper:
    """The Franka Panda hand (``gripper_data/panda_hand.toml``), or built from another copy
    of ``panda.urdf`` at ``urdf_path``.

    jaw 0 .. 0.08 m, pad centre at z = 0.0584 + 0.04525 = 0.10365 m in ``panda_hand``.
    """
    if urdf_path is None:
        return load_gripper("panda_hand")
    return parallel_from_urdf(
        Path(urdf_path),
        name="panda_hand",
        hand_link="panda_hand",
        finger_joint="panda_finger_joint1",
        share_dir=robot_share_dir(),
    )
