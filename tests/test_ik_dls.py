"""planner/world/_ik_dls.c: the compiled IK descent against a plain numpy reference (here) and
against the pinocchio descent of `IK.local`, on random targets and starts of both arms,
starts at the joint limits included; deterministic; refuses mismatched buffers."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.tolerances import (
    IK_DAMPING,
    IK_MAX_ITERS,
    IK_STALL_GAIN,
    IK_STALL_ITERS,
    IK_STEP_CAP,
)
from planner.robot.arm import Robot
from planner.robot.kinematics import jlog6, log6
from planner.robot.robots import robot_spec
from planner.world import _ik_dls  # not built: python setup.py build_ext --inplace
from planner.world.ik import IK


def _dls(Jl: np.ndarray, e: np.ndarray) -> np.ndarray:
    return Jl.T @ np.linalg.solve(Jl @ Jl.T + IK_DAMPING * np.eye(6), e)


def reference(ik: IK, Tb: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, bool, int]:
    """The descent of IK.local in plain numpy: (q, converged, iterations)."""
    lo, hi = ik.robot.lower, ik.robot.upper
    q = np.clip(q0, lo, hi)
    best, best_it = np.inf, 0
    for it in range(IK_MAX_ITERS):
        R, p, Jw = ik.chain.fk_jacobian(q[None])
        R, p, Jw = R[0], p[0], Jw[0]
        Re, pe = R.T @ Tb[:3, :3], R.T @ (Tb[:3, 3] - p)
        e = log6(Re[None], pe[None])[0]
        dp, dr = np.linalg.norm(pe), np.linalg.norm(e[3:])
        if dp <= ik.pos_tol and dr <= ik.rot_tol:
            return q, True, it + 1
        n = dp + 0.1 * dr
        if n < IK_STALL_GAIN * best:
            best, best_it = n, it
        elif it - best_it >= IK_STALL_ITERS:
            return q, False, it + 1
        J = np.vstack([R.T @ Jw[:3], R.T @ Jw[3:]])  # LOCAL frame Jacobian
        Jl = jlog6(Re.T[None], (-Re.T @ pe)[None])[0] @ J

        dq = _dls(Jl, e)
        out = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
        if out.any():
            dq = _dls(Jl * ~out, e)
        m = np.abs(dq).max()
        if m > IK_STEP_CAP:
            dq = dq * (IK_STEP_CAP / m)
        q = np.clip(q + dq, lo, hi)
    return q, False, IK_MAX_ITERS


@pytest.fixture(scope="module", params=["panda", "gen3_robotiq_2f85"])
def case(request):
    """An IK of each arm (the Gen3 has continuous joints, +-2 turns), 60 reachable
    targets in its base frame and starts: random, and 20 with a joint at a limit."""
    robot = Robot(robot_spec(request.param))
    rng = np.random.default_rng(11)
    Tb = np.array([robot.fk(q) for q in robot.random_q(rng, 60)])  # base = world here
    S = robot.random_q(rng, 60)
    k = rng.integers(0, robot.model.nq, 20)
    S[np.arange(20), k] = np.where(rng.random(20) < 0.5, robot.lower[k], robot.upper[k])
    return IK(robot), Tb, S


def test_matches_the_numpy_reference(case):
    ik, Tb, S = case
    assert ik.compiled
    ik.iterations = 0
    Q, ok = ik.local_many(Tb, S)
    iters = ik.iterations
    ref = [reference(ik, T, s) for T, s in zip(Tb, S, strict=True)]
    assert [r[1] for r in ref] == ok.tolist()
    assert sum(r[2] for r in ref) == iters  # the same iterations, target by target
    assert max(np.abs(r[0] - q).max() for r, q in zip(ref, Q, strict=True)) < 1e-6
    assert 0 < ok.sum() < len(ok)  # random starts: some converge, some stall
    for q, good, T in zip(Q, ok, Tb, strict=True):
        assert ik.robot.within_limits(q, tol=0.0)
        if good:
            dp, dr = ik.error(q, ik.robot.base @ T)
            assert dp <= ik.pos_tol and dr <= ik.rot_tol


def test_matches_the_pinocchio_descent(case):
    ik, Tb, S = case
    Q, ok = ik.local_many(Tb, S)
    ik.compiled = False  # the fallbacks: pinocchio one by one, numpy in lockstep
    try:
        ref = [ik.local(ik.robot.base @ T, s) for T, s in zip(Tb, S, strict=True)]
        Qn, okn = ik.local_many(Tb, S, based=True)
    finally:
        ik.compiled = True
    assert [r[1] for r in ref] == ok.tolist() == okn.tolist()
    assert max(np.abs(r[0] - q).max() for r, q in zip(ref, Q, strict=True)) < 1e-6
    assert np.abs(Qn - Q).max() < 1e-6


def test_one_target_is_a_row_of_the_batch_and_deterministic(case):
    ik, Tb, S = case
    Q, ok = ik.local_many(Tb, S)
    for i in range(0, len(Tb), 7):
        q, k = ik.local(ik.robot.base @ Tb[i], S[i])
        assert k == ok[i] and np.array_equal(q, Q[i])
    Q2, ok2 = ik.local_many(Tb, S)
    assert np.array_equal(Q, Q2) and np.array_equal(ok, ok2)


def test_refuses_buffers_that_do_not_match(case):
    ik, Tb, S = case
    Q = np.ascontiguousarray(S[:2])
    args = (ik._packed, ik.chain.n, ik.chain.last, ik._limits, Tb[:3], Q, np.zeros(2, np.uint8))
    with pytest.raises(ValueError, match="buffer sizes"):
        _ik_dls.descend(*args, 10, 10, 1e-4, 1e-3, 1e-4, 0.7, 0.5)
    with pytest.raises(ValueError, match="joints"):
        _ik_dls.descend(ik._packed, 40, 3, *args[3:], 10, 10, 1e-4, 1e-3, 1e-4, 0.7, 0.5)
