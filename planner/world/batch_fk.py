"""Joint frames of the robot's FULL model (arm + fingers) for many configurations at once.

planner/robot/kinematics.py's `Chain` covers the arm's serial chain; the collision world
also moves the finger links (prismatic on the Panda, a tree of mimic revolute joints on
the Robotiq 2F-85), so this walks pinocchio's whole joint tree: joint j's frame is its
parent's frame times its placement times its motion (a rotation or a translation along
its axis), as pinocchio computes ``data.oMi``. tests/test_batch_check.py checks it
against pinocchio on random configurations of both robots.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from graspdb.errors import PlanningError

_REL_KEPT = 8  # finger values whose shared joints' frames are kept (see TreeFK.shared)
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_kind(joint: pin.JointModel) -> tuple[str, np.ndarray]:
    """("R" revolute or "P" prismatic, unit axis (3,) in the joint frame)."""
    name = joint.shortname()
    for kind, long in (("R", "Revolute"), ("P", "Prismatic")):
        if name in (f"JointModel{kind}X", f"JointModel{kind}Y", f"JointModel{kind}Z"):
            return kind, np.array(_AXES[name[-1]])
        if name == f"JointModel{long}Unaligned":
            a = np.asarray(joint.extract().axis, dtype=np.float64)
            return kind, a / np.linalg.norm(a)
    raise PlanningError(f"batched kinematics: joint type {name} is not a 1-DoF joint")


class TreeFK:
    """Frames of every joint of a pinocchio model whose joints are 1-DoF (revolute or
    prismatic), for a batch of configurations.

    J : model.njoints (joint 0 is the universe, the robot's base frame)
    """

    def __init__(self, model: pin.Model) -> None:
        if model.nq != model.nv:
            raise PlanningError("batched kinematics: the model has joints of several variables")
        self.J = model.njoints
        self.parent = [int(model.parents[j]) for j in range(self.J)]
        self.iq = [int(model.idx_qs[j]) for j in range(self.J)]
        place = [model.jointPlacements[j] for j in range(self.J)]
        self.M0 = np.array([p.homogeneous for p in place])  # (J, 4, 4) joint in parent joint
        kinds = [("F", np.zeros(3))] + [_joint_kind(model.joints[j]) for j in range(1, self.J)]
        self.kind = [k for k, _ in kinds]
        self.axis = np.array([a for _, a in kinds])  # (J, 3)
        self.z = [k == "R" and bool((a == (0.0, 0.0, 1.0)).all()) for k, a in kinds]
        K = np.zeros((self.J, 3, 3))
        a = self.axis
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = a[:, 2], -a[:, 1], a[:, 0]
        self.K, self.K2 = K, K @ K
        self._fixed: list[int] = []  # see `shared`

    def shared(self, cols: np.ndarray) -> None:
        """Declare the q columns `cols` equal in every row of a batch (the finger joints:
        one finger value a batch): the joints they move are then placed relative to their
        nearest ancestor moved by another column, once per value (`__call__`)."""
        cols = set(int(c) for c in cols)
        fixed = [j for j in range(1, self.J) if self.iq[j] in cols]
        anchor = {}
        for j in fixed:
            a = self.parent[j]
            while a in anchor or (a > 0 and self.iq[a] in cols):
                a = anchor.get(a, self.parent[a])
            anchor[j] = a
        below = {j for j in range(1, self.J) if self.parent[j] in fixed or j in fixed}
        if any(j not in fixed for j in below):
            fixed = []  # a joint of its own below a shared one: no shortcut
        self._fixed = fixed
        self._anchor = np.array([anchor[j] for j in fixed], dtype=int)
        self._cols = np.array(sorted(cols), dtype=int)
        self._rel: dict[bytes, np.ndarray] = {}

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Joint frames at configurations X (B, nq) [rad | m]: H (B, J, 3, 4), each the
        rotation (columns 0-2) and origin [m] (column 3) in the base frame (joint 0: the
        identity)."""
        X = np.asarray(X, dtype=np.float64)
        fixed = self._fixed
        if not fixed or len(X) < 2:
            return self._frames(X, range(1, self.J))
        key = X[0, self._cols].tobytes()
        rel = self._rel.get(key)
        if rel is None:  # (k, 4, 4) each shared joint's frame in its anchor's
            H1 = self._frames(X[:1], range(1, self.J))[0]
            H4 = np.zeros((self.J, 4, 4))
            H4[:, :3], H4[:, 3, 3] = H1, 1.0
            rel = np.linalg.inv(H4[self._anchor]) @ H4[fixed]
            if len(self._rel) >= _REL_KEPT:  # a query alternates between a few openings
                self._rel.pop(next(iter(self._rel)))
            self._rel[key] = rel
        moving = [j for j in range(1, self.J) if j not in set(fixed)]
        H = self._frames(X, moving)
        H[:, fixed] = H[:, self._anchor] @ rel
        return H

    def _frames(self, X: np.ndarray, joints) -> np.ndarray:
        B = len(X)
        H = np.empty((B, self.J, 3, 4))
        H[:, 0] = np.eye(3, 4)
        S, C = np.sin(X), np.cos(X)
        for j in joints:
            # the joint frame at q = 0: one (3 B, 4) x (4, 4) product for the batch
            A = (H[:, self.parent[j]].reshape(-1, 4) @ self.M0[j]).reshape(B, 3, 4)
            i = self.iq[j]
            if self.kind[j] == "P":
                A[:, :, 3] += (A[:, :, :3] @ self.axis[j]) * X[:, i, None]
            elif self.z[j]:  # about z: mix columns 0 and 1
                x, y = A[:, :, 0], A[:, :, 1]
                c, s = C[:, i, None], S[:, i, None]
                H[:, j, :, 0] = x * c + y * s
                H[:, j, :, 1] = y * c - x * s
                H[:, j, :, 2:] = A[:, :, 2:]
                continue
            else:  # Rodrigues: rotation by q about the axis
                s, c = S[:, i, None, None], C[:, i, None, None]
                A[:, :, :3] = A[:, :, :3] @ (np.eye(3) + s * self.K[j] + (1.0 - c) * self.K2[j])
            H[:, j] = A
        return H
