"""Measuring a running simulation: body poses, deviations at a part's centre of mass and
the gripper's contact forces on a part."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from planner.sim.scene import Scene, SimPart


def body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
    """(4, 4) the body's frame (its URDF link or mesh frame) in the world."""
    T = np.eye(4)
    T[:3, :3] = data.xmat[body].reshape(3, 3)
    T[:3, 3] = data.xpos[body]
    return T


def deviation(A: np.ndarray, B: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(distance [m] of ``point`` (3,), given in the frame, between poses A and B (4, 4);
    the angle [rad] of the rotation from A to B)."""
    pa = A[:3, :3] @ point + A[:3, 3]
    pb = B[:3, :3] @ point + B[:3, 3]
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return float(np.linalg.norm(pa - pb)), float(math.acos(min(1.0, max(-1.0, c))))


def finger_forces(
    scene: Scene, data: mujoco.MjData, part: SimPart, closing: np.ndarray
) -> tuple[float, float]:
    """Normal forces [N] of the gripper's contacts with ``part``, summed on the -closing
    (p0) and +closing (p1) side of the hand; ``closing`` (3,) the closing axis in the
    hand frame."""
    H = body_pose(data, scene.ee_body)
    axis = H[:3, :3] @ closing
    centre = H[:3, 3]
    sides = [0.0, 0.0]
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if not (
            (g1 in scene.gripper_geoms and g2 in part.geoms)
            or (g2 in scene.gripper_geoms and g1 in part.geoms)
        ):
            continue
        mujoco.mj_contactForce(scene.model, data, i, f6)
        side = 1 if float((c.pos - centre) @ axis) > 0 else 0
        sides[side] += abs(float(f6[0]))
    return sides[0], sides[1]
