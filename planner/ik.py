"""Inverse kinematics to a hand (or any frame) world pose.

Damped least squares on ``log6(oMf^-1 * target)`` with the ``Jlog6``-corrected LOCAL
frame Jacobian (../shared/notes/stack.md), a per-iteration joint step cap, clipping
to the joint limits, and deterministic random restarts (a seeded numpy Generator)
when an attempt stalls. Optionally every solution must be collision-free in a
`World` (given the finger value); among valid solutions the one nearest the seed
configuration is preferred.

"No solution" is an ordinary outcome (the target is unreachable or blocked), so
`IK.solve` returns None for it rather than raising.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from graspdb.errors import PlanningError
from graspdb.tolerances import (
    IK_DAMPING,
    IK_MAX_ITERS,
    IK_POS_TOL,
    IK_RANDOM_RESTARTS,
    IK_ROT_TOL,
    IK_STALL_GAIN,
    IK_STALL_ITERS,
    IK_STEP_CAP,
)
from planner.robot import Robot
from planner.world import World


def _err(M: pin.SE3, target: pin.SE3) -> tuple[pin.SE3, np.ndarray, float, float]:
    """(oMf^-1 target, log6 (6,), position error [m], rotation error [rad])."""
    iMd = M.actInv(target)
    e = pin.log6(iMd).vector
    return iMd, e, float(np.linalg.norm(iMd.translation)), float(np.linalg.norm(e[3:]))


class IK:
    """IK solver for one frame of `robot` (default: the ee link, the hand frame).

    pos_tol [m], rot_tol [rad] : convergence tolerances (tolerances.IK_POS_TOL / IK_ROT_TOL)
    """

    def __init__(
        self,
        robot: Robot,
        frame: str | None = None,
        pos_tol: float = IK_POS_TOL,
        rot_tol: float = IK_ROT_TOL,
    ) -> None:
        self.robot = robot
        self.fid = robot.ee_frame if frame is None else robot.frame_id(frame)
        self.pos_tol = pos_tol
        self.rot_tol = rot_tol
        self._eye = IK_DAMPING * np.eye(6)
        self.iterations = 0  # total DLS iterations run (for benchmarks)

    def _target(self, target: np.ndarray) -> pin.SE3:
        T = np.asarray(target, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise PlanningError(f"IK target must be a finite (4, 4) pose, got shape {T.shape}")
        Tb = self.robot.base_inv @ T  # pinocchio works in the base frame
        return pin.SE3(Tb[:3, :3], Tb[:3, 3])

    def local(
        self, target: np.ndarray | pin.SE3, q0: np.ndarray, max_iters: int = IK_MAX_ITERS
    ) -> tuple[np.ndarray, bool]:
        """One DLS descent from q0 (7,) [rad]: (q (7,), converged).

        target : (4, 4) world pose, or a pin.SE3 already in the base frame.
        """
        Tt = target if isinstance(target, pin.SE3) else self._target(target)
        r = self.robot
        lo, hi = r.lower, r.upper
        q = np.clip(np.asarray(q0, dtype=np.float64), lo, hi)
        best = np.inf
        best_it = 0
        for it in range(max_iters):
            M, J = r.frame_jacobian(q, self.fid)
            iMd, e, dp, dr = _err(M, Tt)
            if dp <= self.pos_tol and dr <= self.rot_tol:
                self.iterations += it
                return q, True
            n = dp + 0.1 * dr  # rough combined error [m] for stall detection
            if n < IK_STALL_GAIN * best:
                best, best_it = n, it
            elif it - best_it >= IK_STALL_ITERS:
                break
            Jl = pin.Jlog6(iMd.inverse()) @ J  # d log6 / dq (sign folded into the step)
            dq = Jl.T @ np.linalg.solve(Jl @ Jl.T + self._eye, e)
            # joints at a limit that the step pushes outwards: drop them and re-solve
            # (clipping alone makes convergence crawl near the limits)
            out = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
            if out.any():
                Jl[:, out] = 0.0
                dq = Jl.T @ np.linalg.solve(Jl @ Jl.T + self._eye, e)
            m = np.abs(dq).max()
            if m > IK_STEP_CAP:
                dq *= IK_STEP_CAP / m
            q = np.clip(q + dq, lo, hi)
        self.iterations += max_iters
        return q, False

    def solve(
        self,
        target: np.ndarray,
        seed: np.ndarray | None = None,
        world: World | None = None,
        finger: float | None = None,
        margin: float = 0.0,
        rng: np.random.Generator | int | None = 0,
        restarts: int = IK_RANDOM_RESTARTS,
        candidates: int = 3,
    ) -> np.ndarray | None:
        """Arm configuration (7,) [rad] putting the frame at world pose `target` (4, 4), or None.

        seed : (7,) start of the first attempt and the configuration solutions are
            compared with (default: the robot's home pose).
        world, finger [m], margin [m] : if a world is given, solutions must be collision-free
            there with the fingers at `finger` (default: fully open) and that margin.
        rng : numpy Generator or int seed for the restarts (same seed, same answer).
        restarts : random restarts after the attempt from the seed.
        candidates : once the attempt from the seed has failed, collect this many valid
            solutions from restarts and return the one nearest the seed (max-norm).
        """
        Tt = self._target(target)
        r = self.robot
        q0 = r.home if seed is None else np.asarray(seed, dtype=np.float64)
        f = r.finger_open if finger is None else float(finger)
        q, ok = self.local(Tt, q0)
        if ok and (world is None or world.is_valid(q, f, margin)):
            return q
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        found: list[np.ndarray] = []
        for _ in range(restarts):
            q, ok = self.local(Tt, r.random_q(gen))
            q = r.unwrap(q, q0)  # continuous joints: the same pose, nearest the seed
            if ok and (world is None or world.is_valid(q, f, margin)):
                found.append(q)
                if len(found) >= candidates:
                    break
        if not found:
            return None
        return min(found, key=lambda s: float(np.abs(s - q0).max()))

    def error(self, q: np.ndarray, target: np.ndarray) -> tuple[float, float]:
        """(position error [m], rotation error [rad]) of the frame at q (7,) vs world target."""
        M = self.robot.fk_base(np.asarray(q, dtype=np.float64), self.fid)
        _, _, dp, dr = _err(M, self._target(target))
        return dp, dr
