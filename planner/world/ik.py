"""Inverse kinematics to a hand (or any frame) world pose, for one target or a batch.

Damped least squares on pinocchio's LOCAL frame error ``log6(oMf^-1 target)`` with the
``Jlog6``-corrected frame Jacobian (../shared/notes/stack.md), a per-iteration joint
step cap, joints at a limit that the step pushes outwards dropped from the step
(clipping alone makes convergence crawl near the limits), and deterministic random
restarts (a seeded numpy Generator) when an attempt stalls. Optionally every solution
must be collision-free in a `World` (given the finger value).

Both `IK.local` (one target) and `IK.local_many` (N targets) run the descent in C
(``_ik_dls.c``, built by setup.py: ~1.5 us an iteration, where Python around pinocchio
spends ~30 us), on the chain that ``planner/robot/kinematics.py`` reads from the model.
Without the built extension (``IK.compiled`` False) they fall back to the same descent
through pinocchio (`local`) and on (N, ...) numpy arrays in lockstep (`local_many`);
tests/test_ik_dls.py holds the three to the same answers.

"No solution" is an ordinary outcome (the target is unreachable or blocked), so
`IK.solve` returns None for it rather than raising.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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
from planner.robot.arm import Robot
from planner.robot.kinematics import Chain, jlog6, log6
from planner.world.collision import World

try:  # the gufunc behind np.linalg.solve, without its wrapper (4 of its 7 us on a 6 x 6)
    from numpy.linalg._umath_linalg import solve1 as _solve
except ImportError:  # pragma: no cover - a numpy without it
    _solve = np.linalg.solve
try:  # the compiled descent (setup.py builds it); without it, the pinocchio/numpy one
    from planner.world import _ik_dls
except ImportError:  # pragma: no cover - a source tree without build_ext
    _ik_dls = None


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
        self.chain = Chain(robot.model, self.fid)
        self.pos_tol = pos_tol
        self.rot_tol = rot_tol
        self._eye = IK_DAMPING * np.eye(6)
        self.iterations = 0  # total target-iterations run (for benchmarks)
        c = self.chain
        self._packed = np.concatenate(  # the chain as _ik_dls reads it (see its header)
            [
                np.concatenate([c.R0.reshape(-1, 9), c.p0, c.axis], axis=1).ravel(),
                c.tip_R.ravel(),
                c.tip_p,
            ]
        )
        self._limits = np.ascontiguousarray(np.concatenate([robot.lower, robot.upper]))
        self.compiled = _ik_dls is not None  # False: the pinocchio / numpy descents

    def _descend(self, Tb: np.ndarray, Q: np.ndarray, max_iters: int, ok) -> None:
        """The compiled descents of base-frame targets Tb (N, 4, 4) or (4, 4) from Q (N, n)
        [rad]: Q updated in place, ok (N,) uint8 buffer set to 1 where converged."""
        self.iterations += _ik_dls.descend(
            self._packed, self.chain.n, self.chain.last, self._limits, Tb, Q, ok,
            max_iters, IK_STALL_ITERS, self.pos_tol, self.rot_tol, IK_DAMPING,
            IK_STALL_GAIN, IK_STEP_CAP,
        )  # fmt: skip

    def _targets(self, targets: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
        """World poses (N, 4, 4) or (4, 4) -> poses in the robot base frame (N, 4, 4)."""
        T = np.asarray(targets, dtype=np.float64)
        if T.ndim == 2:
            T = T[None]
        if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.isfinite(T).all():
            raise PlanningError(f"IK target must be finite (4, 4) poses, got shape {T.shape}")
        return self.robot.base_inv @ T

    def _step(self, J: np.ndarray, e: np.ndarray) -> np.ndarray:
        """DLS joint steps (k, n) for error Jacobians J (k, 6, n) and errors e (k, 6)."""
        A = J @ J.transpose(0, 2, 1) + self._eye
        return np.einsum("kij,ki->kj", J, np.linalg.solve(A, e[..., None])[..., 0])

    def local_many(
        self, targets: np.ndarray, Q0: np.ndarray, max_iters: int = IK_MAX_ITERS, based=False
    ) -> tuple[np.ndarray, np.ndarray]:
        """`local` for N targets in lockstep: (Q (N, n) [rad], converged (N,)).

        targets : (N, 4, 4) world poses (base-frame poses if ``based``).
        Q0 : (N, n) or (n,) start configurations [rad].
        Each row follows the very iteration `local` runs for it alone (same error, same
        Jacobian, same stopping rules); compiled, a row is exactly that call of `local`.
        """
        Tb = np.asarray(targets, dtype=np.float64) if based else self._targets(targets)
        lo, hi = self.robot.lower, self.robot.upper
        N = len(Tb)
        Q = np.clip(np.broadcast_to(np.asarray(Q0, dtype=np.float64), (N, len(lo))), lo, hi)
        if self.compiled:
            ok = np.zeros(N, dtype=np.uint8)
            self._descend(np.ascontiguousarray(Tb), Q, max_iters, ok)
            return Q, ok.view(bool)
        ok = np.zeros(N, dtype=bool)
        best = np.full(N, np.inf)
        best_it = np.zeros(N, dtype=np.int64)
        act = np.arange(N)
        for it in range(max_iters):
            if not len(act):
                break
            self.iterations += len(act)
            R, p, Jw = self.chain.fk_jacobian(Q[act])
            Rt = R.transpose(0, 2, 1)
            Re = Rt @ Tb[act, :3, :3]  # iMd = oMf^-1 target
            pe = np.einsum("kij,kj->ki", Rt, Tb[act, :3, 3] - p)
            e = log6(Re, pe)
            dp = np.linalg.norm(pe, axis=1)
            dr = np.linalg.norm(e[:, 3:], axis=1)
            done = (dp <= self.pos_tol) & (dr <= self.rot_tol)
            n = dp + 0.1 * dr  # rough combined error [m] for stall detection
            better = n < IK_STALL_GAIN * best[act]
            best[act[better]] = n[better]
            best_it[act[better]] = it
            stalled = ~better & (it - best_it[act] >= IK_STALL_ITERS)
            ok[act[done]] = True
            go = ~(done | stalled)
            act = act[go]
            if not len(act):
                break
            Re, pe, e, Rt, Jw = Re[go], pe[go], e[go], Rt[go], Jw[go]
            J = np.empty_like(Jw)  # LOCAL frame Jacobian
            J[:, :3] = Rt @ Jw[:, :3]
            J[:, 3:] = Rt @ Jw[:, 3:]
            ReT = Re.transpose(0, 2, 1)
            J = jlog6(ReT, -np.einsum("kij,kj->ki", ReT, pe)) @ J  # Jlog6(iMd^-1)
            q = Q[act]
            dq = self._step(J, e)
            out = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
            rows = out.any(axis=1)
            if rows.any():
                dq[rows] = self._step(J[rows] * ~out[rows][:, None, :], e[rows])
            m = np.abs(dq).max(axis=1)
            scale = np.where(m > IK_STEP_CAP, IK_STEP_CAP / np.maximum(m, 1e-300), 1.0)
            Q[act] = np.clip(q + dq * scale[:, None], lo, hi)
        return Q, ok

    def local(
        self, target: np.ndarray | pin.SE3, q0: np.ndarray, max_iters: int = IK_MAX_ITERS
    ) -> tuple[np.ndarray, bool]:
        """One DLS descent from q0 (n,) [rad]: (q (n,), converged).

        target : (4, 4) world pose, or a pin.SE3 already in the base frame.
        Compiled (planner/world/_ik_dls.c) when built: ~1.5 us an iteration and ~10 us a
        call, against ~30 us an iteration through pinocchio (below, the fallback).
        """
        if self.compiled:
            if isinstance(target, pin.SE3):
                Tb = np.ascontiguousarray(target.homogeneous)
            else:
                Tb = np.asarray(target, dtype=np.float64)
                if Tb.shape != (4, 4) or not np.isfinite(Tb).all():
                    raise PlanningError(f"IK target must be a finite (4, 4) pose, got {Tb.shape}")
                Tb = self.robot.base_inv @ Tb
            q = np.array(q0, dtype=np.float64)  # a copy: the kernel writes it
            ok = bytearray(1)
            self._descend(Tb, q, max_iters, ok)
            return q, ok[0] == 1
        if isinstance(target, pin.SE3):
            Tt = target
        else:
            Tb = self._targets(target)[0]
            Tt = pin.SE3(Tb[:3, :3], Tb[:3, 3])
        r = self.robot
        lo, hi = r.lower, r.upper
        bounds = list(zip(lo.tolist(), hi.tolist(), strict=True))
        q = np.minimum(np.maximum(np.asarray(q0, dtype=np.float64), lo), hi)
        eye = self._eye
        best = np.inf
        best_it = 0
        # the loop is written for few numpy calls (each costs ~1 us, the kinematics ~3 us);
        # the 7-vector tests below are plain Python on lists, which is cheaper still
        for it in range(max_iters):
            self.iterations += 1
            M, J = r.frame_jacobian(q, self.fid)
            iMd = M.actInv(Tt)
            e = pin.log6(iMd).vector
            t = iMd.translation
            w = e[3:]
            dp, dr = math.sqrt(t.dot(t)), math.sqrt(w.dot(w))  # .dot: @'s ddot, half its call
            if dp <= self.pos_tol and dr <= self.rot_tol:
                return q, True
            n = dp + 0.1 * dr
            if n < IK_STALL_GAIN * best:
                best, best_it = n, it
            elif it - best_it >= IK_STALL_ITERS:
                break
            Jl = pin.Jlog6(iMd.inverse()) @ J  # d log6 / dq (sign folded into the step)
            dq = Jl.T @ _solve(Jl @ Jl.T + eye, e)
            # a joint at a limit: drop those the step pushes outwards
            if any(v <= a or v >= b for v, (a, b) in zip(q.tolist(), bounds, strict=True)):
                out = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
                if out.any():
                    Jl[:, out] = 0.0
                    dq = Jl.T @ _solve(Jl @ Jl.T + eye, e)
            m = max(map(abs, dq.tolist()))  # = max(dq.max(), -dq.min()), exactly
            if m > IK_STEP_CAP:
                dq *= IK_STEP_CAP / m
            q = q + dq
            np.maximum(q, lo, out=q)
            np.minimum(q, hi, out=q)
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
        """Arm configuration (n,) [rad] putting the frame at world pose `target` (4, 4), or None.

        seed : (n,) start of the first attempt and the configuration solutions are
            compared with (default: the robot's home pose).
        world, finger [m], margin [m] : if a world is given, solutions must be collision-free
            there with the fingers at `finger` (default: fully open) and that margin.
        rng : numpy Generator or int seed for the restarts (same seed, same answer).
        restarts : random restarts after the attempt from the seed.
        candidates : once the attempt from the seed has failed, collect this many valid
            solutions from restarts and return the one nearest the seed (max-norm).
        """
        Tb = self._targets(target)[0]
        Tt = pin.SE3(Tb[:3, :3], Tb[:3, 3])
        r = self.robot
        q0 = r.home if seed is None else np.asarray(seed, dtype=np.float64)
        f = r.finger_open if finger is None else float(finger)

        def valid(q: np.ndarray, ok: bool) -> bool:
            return ok and (world is None or world.is_valid(q, f, margin))

        q, ok = self.local(Tt, q0)
        if valid(q, ok):
            return q
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        found: list[np.ndarray] = []
        for _ in range(restarts):
            q, ok = self.local(Tt, r.random_q(gen))
            q = r.unwrap(q, q0)  # continuous joints: the same pose, nearest the seed
            if valid(q, ok):
                found.append(q)
                if len(found) >= candidates:
                    break
        if not found:
            return None
        return min(found, key=lambda s: float(np.abs(s - q0).max()))

    def error(self, q: np.ndarray, target: np.ndarray) -> tuple[float, float]:
        """(position error [m], rotation error [rad]) of the frame at q (n,) vs world target."""
        M = self.robot.fk_base(np.asarray(q, dtype=np.float64), self.fid)
        Tb = self._targets(target)[0]
        iMd = M.actInv(pin.SE3(Tb[:3, :3], Tb[:3, 3]))
        return float(np.linalg.norm(iMd.translation)), float(np.linalg.norm(pin.log3(iMd.rotation)))
