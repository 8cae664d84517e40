"""Measuring a running simulation: body poses, deviations at a part's centre of mass and
the gripper's contact forces on a part."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from planner.sim.scene import Scene, SimPart


def body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
    """(4, 4) the body's frame (its URDF link or mesh frame) in the world."""
    T = np.empty((4, 4))
    T[:3, :3] = data.xmat[body].reshape(3, 3)
    T[:3, 3] = data.xpos[body]
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def deviation(A: np.ndarray, B: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(distance [m] of ``point`` (3,), given in the frame, between poses A and B (4, 4);
    the angle [rad] of the rotation from A to B)."""
    RA, RB = A[:3, :3], B[:3, :3]
    dp = (RA - RB) @ point + (A[:3, 3] - B[:3, 3])
    c = (float(np.einsum("ij,ij->", RA, RB)) - 1.0) / 2.0  # trace(RA^T RB)
    return float(math.sqrt(dp @ dp)), float(math.acos(min(1.0, max(-1.0, c))))


def finger_forces(
    scene: Scene, data: mujoco.MjData, part: SimPart, closing: np.ndarray
) -> tuple[float, float]:
    """Normal forces [N] of the gripper's contacts with ``part``, summed on the -closing
    (p0) and +closing (p1) side of the hand; ``closing`` (3,) the closing axis in the
    hand frame. (With elliptic cones a contact's first constraint row is its normal
    force, what mj_contactForce returns first.)"""
    if data.ncon == 0:
        return 0.0, 0.0
    con = data.contact
    g = con.geom  # (ncon, 2)
    grip, mine = scene.gripper_mask, part.geom_mask
    sel = ((grip[g[:, 0]] & mine[g[:, 1]]) | (grip[g[:, 1]] & mine[g[:, 0]])) & (
        con.efc_address >= 0
    )
    if not sel.any():
        return 0.0, 0.0
    axis = data.xmat[scene.ee_body].reshape(3, 3) @ closing
    f = np.abs(data.efc_force[con.efc_address[sel]])
    side = (con.pos[sel] - data.xpos[scene.ee_body]) @ axis > 0
    return float(f[~side].sum()), float(f[side].sum())
