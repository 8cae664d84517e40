"""Vectorised forward kinematics and Jacobians of a serial revolute arm, many q at once.

Pinocchio answers one configuration per call, and at 1-3 us of work per call the
Python around it costs more than the kinematics. IK over a whole batch of grasps
(``IK.local_many``) needs the hand pose and Jacobian of N configurations per
iteration; here they are a handful of numpy operations on (N, ...) arrays.

The chain is read from the pinocchio model (joint placements and axes), so it is
exactly the model pinocchio uses; ``Chain`` refuses a model that is not a serial
chain of 1-DoF revolute joints (the arms we plan for: a continuous joint is made
revolute when the URDF is loaded). tests/test_kinematics.py checks it against
pinocchio on random configurations.

Poses are in the robot's BASE frame (pinocchio's world). Jacobians are
"world-aligned": rows 0-2 the linear velocity of the frame origin, rows 3-5 the
angular velocity, both in the base frame.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from graspdb.errors import PlanningError

_AXES = {"RX": (1.0, 0.0, 0.0), "RY": (0.0, 1.0, 0.0), "RZ": (0.0, 0.0, 1.0)}


def _skew(a: np.ndarray) -> np.ndarray:
    """[a]x (3, 3) of a (3,)."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _joint_axis(joint: pin.JointModel) -> np.ndarray:
    name = joint.shortname()
    for key, axis in _AXES.items():
        if name == f"JointModel{key}":
            return np.array(axis)
    if name == "JointModelRevoluteUnaligned":
        a = np.asarray(joint.axis, dtype=np.float64)
        return a / np.linalg.norm(a)
    raise PlanningError(f"kinematics: joint type {name} is not a 1-DoF revolute joint")


class Chain:
    """The kinematic chain from the base to frame ``fid`` of a pinocchio ``model``.

    n : number of joints (= model.nq; every joint is revolute)
    """

    def __init__(self, model: pin.Model, fid: int) -> None:
        if model.nq != model.nv or model.njoints != model.nq + 1:
            raise PlanningError("kinematics: the model is not a chain of 1-DoF joints")
        for i in range(1, model.njoints):
            if model.parents[i] != i - 1:
                raise PlanningError(f"kinematics: joint {model.names[i]} is not in a serial chain")
        self.n = model.nq
        frame = model.frames[fid]
        self.last = int(frame.parentJoint)  # joints after the frame's parent do not move it
        place = [model.jointPlacements[i] for i in range(1, model.njoints)]
        self.R0 = np.array([p.rotation for p in place])  # (n, 3, 3) joint in parent joint
        self.p0 = np.array([p.translation for p in place])  # (n, 3) [m]
        axes = np.array([_joint_axis(model.joints[i]) for i in range(1, model.njoints)])
        self.axis = axes  # (n, 3) in the joint's own frame
        self.K = np.array([_skew(a) for a in axes])  # (n, 3, 3)
        self.K2 = self.K @ self.K
        self.tip_R = np.array(frame.placement.rotation)  # (3, 3) frame in its parent joint
        self.tip_p = np.array(frame.placement.translation)  # (3,) [m]

    def fk_jacobian(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame pose and Jacobian at each row of Q (N, n) [rad].

        Returns R (N, 3, 3), p (N, 3) [m] in the base frame and J (N, 6, n) world-aligned.
        """
        Q = np.asarray(Q, dtype=np.float64)
        N = len(Q)
        R = np.broadcast_to(np.eye(3), (N, 3, 3))
        p = np.zeros((N, 3))
        s, c = np.sin(Q), np.cos(Q)
        origins = np.zeros((N, self.last, 3))
        zs = np.zeros((N, self.last, 3))
        for j in range(self.last):
            p = p + R @ self.p0[j]
            R = R @ self.R0[j]
            origins[:, j] = p
            zs[:, j] = R @ self.axis[j]
            # Rodrigues: rotation by q about the joint axis
            sj, cj = s[:, j, None, None], c[:, j, None, None]
            R = R @ (np.eye(3) + sj * self.K[j] + (1.0 - cj) * self.K2[j])
        p = p + R @ self.tip_p
        R = R @ self.tip_R
        J = np.zeros((N, 6, self.n))
        J[:, :3, : self.last] = np.cross(zs, p[:, None, :] - origins).transpose(0, 2, 1)
        J[:, 3:, : self.last] = zs.transpose(0, 2, 1)
        return R, p, J


def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) [rad] of rotation matrices R (N, 3, 3) (the inverse of exp3).

    Angles near pi, where the skew part vanishes, go through pinocchio one by one.
    """
    R = np.asarray(R, dtype=np.float64)
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1
    )
    sin = np.sin(theta)
    small = theta < 1e-6
    k = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * np.where(small, 1.0, sin)))
    w = k[:, None] * vee
    for i in np.flatnonzero(theta > np.pi - 1e-4):
        w[i] = pin.log3(R[i])
    return w


def _skew_rows(w: np.ndarray) -> np.ndarray:
    """[w]x (N, 3, 3) of each row of w (N, 3)."""
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return K


_TAYLOR = 1e-3  # [rad] below this angle the series replace the closed forms (cancellation)


def jlog3(w: np.ndarray) -> np.ndarray:
    """Jacobians (N, 3, 3) of log3 at rotation vectors w (N, 3) [rad] (pinocchio's Jlog3)."""
    w = np.asarray(w, dtype=np.float64)
    t = np.linalg.norm(w, axis=1)
    K = _skew_rows(w)
    small = t < _TAYLOR
    ts = np.where(small, 1.0, t)
    c2 = np.where(small, 1.0 / 12.0, 1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    return np.eye(3) + 0.5 * K + c2[:, None, None] * (K @ K)


def _betas(t: np.ndarray) -> tuple[np.ndarray, ...]:
    """(alpha, beta, beta' / theta) of the SE3 log at angles t (N,), as pinocchio has them."""
    small = t < _TAYLOR
    t2 = t * t
    ts = np.where(small, 1.0, t)
    st, ct = np.sin(ts), np.cos(ts)
    inv = 1.0 / (2.0 * (1.0 - ct))
    alpha = np.where(small, 1.0 - t2 / 12.0 - t2 * t2 / 720.0, ts * st * inv)
    beta = np.where(small, 1.0 / 12.0 + t2 / 720.0, 1.0 / ts**2 - st / ts * inv)
    bdot = np.where(small, 1.0 / 360.0, -2.0 / ts**4 + (1.0 + st / ts) / ts**2 * inv)
    return alpha, beta, bdot


def log6(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Twists (N, 6) = (v, w) of rigid transforms (R (N, 3, 3), p (N, 3) [m]) (pinocchio's
    log6)."""
    w = log3(R)
    alpha, beta, _ = _betas(np.linalg.norm(w, axis=1))
    wp = np.einsum("ij,ij->i", w, p)
    v = alpha[:, None] * p - 0.5 * np.cross(w, p) + (beta * wp)[:, None] * w
    return np.concatenate([v, w], axis=1)


def jlog6(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Jacobians (N, 6, 6) of log6 at transforms (R (N, 3, 3), p (N, 3) [m]) (pinocchio's
    Jlog6)."""
    w = log3(R)
    t = np.linalg.norm(w, axis=1)
    A = jlog3(w)
    _, beta, bdot = _betas(t)
    wp = np.einsum("ij,ij->i", w, p)
    v = (bdot * wp)[:, None] * w - (t * t * bdot + 2.0 * beta)[:, None] * p
    C = v[:, :, None] * w[:, None, :] + beta[:, None, None] * w[:, :, None] * p[:, None, :]
    C += (wp * beta)[:, None, None] * np.eye(3) + _skew_rows(0.5 * p)
    J = np.zeros((len(w), 6, 6))
    J[:, :3, :3] = A
    J[:, 3:, 3:] = A
    J[:, :3, 3:] = C @ A
    return J
