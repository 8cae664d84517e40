"""Arm motions: joint-space RRTConnect (OMPL) and straight-line Cartesian moves.

Every path returned is a (n, 7) array of waypoints that the robot executes by linear
interpolation in joint space, and every returned path has passed `check_path` at
CHECK_STEP (0.01 rad, the plan checker's resolution) with margin 0 -- the same
densification as ../shared/tools/check_plan.py. A motion that cannot be made raises
`MotionError` (a `PlanningError`) saying what failed.

RRTConnect plans with the world's planning margin (tolerances.PLANNING_MARGIN), so
that shortcuts checked at OMPL's coarser resolution keep clear of obstacles; the
straight moves near contact (approach, grasp, insertion) use margin 0. An end
configuration that is itself closer than the margin to something (a part just lifted off
the table, about to be placed) gets margin 0 only within END_MARGIN_RADIUS of it (joint
max-norm); the rest of the path keeps the margin.
"""

from __future__ import annotations

import collections
import functools
import math
import time

import numpy as np
import pinocchio as pin
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from graspdb.errors import MotionError, MotionTimeout, PlanningError
from graspdb.tolerances import (
    CARTESIAN_MARGIN,
    CARTESIAN_STEP,
    CHECK_STEP,
    END_MARGIN_RADIUS,
    LINE_TOL,
    MAX_JOINT_JUMP,
    OMPL_RESOLUTION,
    PLANNING_MARGIN,
    REPLANS,
    SIMPLIFY_ROUNDS,
    SUBDIVIDE,
)
from planner.world.batch_check import checker_of
from planner.world.collision import World
from planner.world.ik import IK

ou.setLogLevel(ou.LOG_WARN)


# ---------------------------------------------------------------- path checks


def densify(path: np.ndarray, step: float = CHECK_STEP) -> np.ndarray:
    """Configurations (m, 7) [rad] along a piecewise-linear joint path (n, 7).

    Each segment is cut into ceil(max |dq| / step) equal parts, as the plan checker
    does; the first waypoint is included, every later one once.
    """
    P = np.asarray(path, dtype=np.float64)
    if P.ndim != 2 or len(P) == 0:
        raise PlanningError(f"a path must be a non-empty (n, 7) array, got shape {P.shape}")
    out = [P[:1]]
    for a, b in zip(P[:-1], P[1:], strict=True):
        d = b - a
        n = max(1, math.ceil(float(np.abs(d).max()) / step - 1e-9))
        out.append(a + d * (np.arange(1, n + 1)[:, None] / n))
    return np.vstack(out)


def first_invalid_segment(
    world: World, path: np.ndarray, finger: float, step: float = CHECK_STEP, margin: float = 0.0
) -> int | None:
    """Index i of the first segment path[i] -> path[i+1] with a colliding or out-of-limit
    configuration (checked at `step` [rad]), 0 for a bad first waypoint, None if all good.

    The configurations are those of `densify`, checked as one batch (`World.first_invalid`:
    the same answer as one at a time)."""
    P = np.asarray(path, dtype=np.float64)
    r = world.robot
    if not r.within_limits(P[0], 1e-9):
        return 0
    inside = (P[1:] >= r.lower - 1e-9).all(axis=1) & (P[1:] <= r.upper + 1e-9).all(axis=1)
    out = np.flatnonzero(~inside)
    last = int(out[0]) if len(out) else len(P) - 1  # segments before this one to check
    counts = [
        max(1, math.ceil(float(np.abs(b - a).max()) / step - 1e-9))
        for a, b in zip(P[: last + 1][:-1], P[1 : last + 1], strict=True)
    ]
    Q = densify(P[: last + 1], step)
    bad = world.first_invalid(Q, finger, margin)
    if bad is None:
        return None if not len(out) else last
    # configuration k > 0 lies on the segment whose cumulative count first reaches k
    return 0 if bad == 0 else int(np.searchsorted(np.cumsum(counts), bad))


def check_path(
    world: World, path: np.ndarray, finger: float, step: float = CHECK_STEP, margin: float = 0.0
) -> bool:
    """True if every configuration along `path` (n, 7) [rad], at `step` [rad], is valid."""
    return first_invalid_segment(world, path, finger, step, margin) is None


def _describe(world: World, q: np.ndarray, finger: float, margin: float) -> str:
    pairs = world.collisions(q, finger, margin)
    return ", ".join(f"{a} vs {b}" for a, b in pairs) or "no pair (joint limits?)"


def _first_bad_config(
    world: World, a: np.ndarray, b: np.ndarray, finger: float, margin: float
) -> np.ndarray:
    for q in densify(np.stack([a, b])):
        if not world.is_valid(q, finger, margin):
            return q
    return b


# ---------------------------------------------------------------- RRTConnect


class JointPlanner:
    """RRTConnect in the arm's joint space, validity = `world.is_valid` with a margin.

    world : World (its current parts, held part and obstacles)
    margin : planning safety distance [m] (default tolerances.PLANNING_MARGIN)
    resolution : OMPL's motion-check step [rad] (L2 norm in joint space)
    """

    def __init__(
        self,
        world: World,
        margin: float = PLANNING_MARGIN,
        resolution: float = OMPL_RESOLUTION,
    ) -> None:
        self.world = world
        self.margin = float(margin)
        self.resolution = float(resolution)
        self.stats: dict[str, float] = {}

    def _setup(
        self, finger: float, margin: float, tight: list[np.ndarray]
    ) -> tuple[og.SimpleSetup, ob.StateSpace]:
        r = self.world.robot
        space = ob.RealVectorStateSpace(r.n)
        bounds = ob.RealVectorBounds(r.n)
        for i in range(r.n):
            bounds.setLow(i, float(r.lower[i]))  # (bounds.low[i] = x silently does nothing)
            bounds.setHigh(i, float(r.upper[i]))
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        world, n = self.world, r.n
        q = np.empty(n)
        counter = [0]

        # batched: the compiled sphere pass first, coal where it proves nothing
        check = checker_of(world).valid if world.batched else world.is_valid

        def valid(s: ob.State) -> bool:
            for i in range(n):
                q[i] = s[i]
            counter[0] += 1
            return check(q, finger, _margin_at(q, margin, tight))

        ss.setStateValidityChecker(valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.resolution / space.getMaximumExtent())
        self._motion = _BatchMotion(si, space, world, finger, margin, tight, counter)
        ss.setPlanner(og.RRTConnect(si))
        self._counter = counter
        return ss, space

    def _state(self, space: ob.StateSpace, q: np.ndarray) -> ob.State:
        s = space.allocState()
        for i, v in enumerate(q):
            s[i] = float(v)
        return s

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        finger: float,
        seed: int = 0,
        time_budget: float = 2.0,
        simplify: bool = True,
    ) -> np.ndarray:
        """Collision-free joint path (n, 7) [rad] from q_start to q_goal, fingers at `finger` [m].

        seed : OMPL's RNG seed: the same seed gives the same path (while the search ends
            before the time budget, which only bounds failing searches).
        time_budget : [s] for all attempts together.
        Raises MotionError if the start or goal is in collision or no path was found.
        """
        w = self.world
        r = w.robot
        qs = np.asarray(q_start, dtype=np.float64)
        qg = np.asarray(q_goal, dtype=np.float64)
        for name, q in (("start", qs), ("goal", qg)):
            if q.shape != (r.n,) or not r.within_limits(q, 1e-9):
                raise MotionError(f"joint path: {name} configuration outside the joint limits")
            if not w.is_valid(q, finger, 0.0):
                raise MotionError(
                    f"joint path: {name} configuration in collision "
                    f"({_describe(w, q, finger, 0.0)})"
                )
        # An end configuration closer than the margin (just lifted, about to place) keeps
        # no margin near itself only (the fine check below is at margin 0 anyway).
        margin = self.margin
        tight = [q for q in (qs, qg) if not w.is_valid(q, finger, margin)]
        t_end = time.perf_counter() + time_budget
        self.stats = dict(attempts=0, solve_ms=0.0, simplify_ms=0.0, check_ms=0.0, checks=0)
        # the straight segment first: free, and RRTConnect would return it anyway
        direct = np.stack([qs, qg])
        coarse = densify(direct, OMPL_RESOLUTION)
        free = w.first_invalid(coarse, finger, _margins_at(coarse, margin, tight)) is None
        if free and check_path(w, direct, finger):
            return direct
        for attempt in range(REPLANS + 1):
            remaining = t_end - time.perf_counter()
            if remaining <= 0:
                break
            path = self._attempt(qs, qg, finger, margin, tight, seed + attempt, remaining, simplify)
            if path is not None:
                return path
        near = " (margin 0 near a tight end)" if tight else ""
        raise MotionTimeout(
            f"joint path: RRTConnect found no collision-free path in {time_budget:.2f} s "
            f"({self.stats['attempts']} attempts, margin {margin * 1e3:.0f} mm{near})"
        )

    def _attempt(
        self,
        qs: np.ndarray,
        qg: np.ndarray,
        finger: float,
        margin: float,
        tight: list[np.ndarray],
        seed: int,
        budget: float,
        simplify: bool,
    ) -> np.ndarray | None:
        # OMPL seeds each RNG from a global generator when the RNG is created: reseed it,
        # then create the planner, sampler and simplifier so they draw the same seeds
        # (OMPL logs an error when reseeding after the first RNG exists; reseeding still
        # resets the generator, which is what we need: tests/test_motion.py checks it)
        level = ou.getLogLevel()
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed) + 1)  # OMPL treats seed 0 as "pick one"
        ou.setLogLevel(level)
        ss, space = self._setup(finger, margin, tight)
        if self.world.batched:
            ss.getSpaceInformation().setMotionValidator(self._motion)
        ss.setStartAndGoalStates(self._state(space, qs), self._state(space, qg))
        self.stats["attempts"] += 1
        t0 = time.perf_counter()
        solved = ss.solve(budget)
        t1 = time.perf_counter()
        self.stats["solve_ms"] += (t1 - t0) * 1e3
        if not solved or not ss.haveExactSolutionPath():
            return None
        path = ss.getSolutionPath()
        raw = _path_array(path, space.getDimension())
        if simplify:
            ps = og.PathSimplifier(ss.getSpaceInformation())
            # fixed rounds of the deterministic simplifiers (simplify(maxTime) depends on
            # the clock; simplifyMax runs to convergence and costs several times more)
            for _ in range(SIMPLIFY_ROUNDS):
                changed = ps.reduceVertices(path)
                changed = ps.partialShortcutPath(path) or changed
                if not changed:
                    break
            ps.collapseCloseVertices(path)
        t2 = time.perf_counter()
        self.stats["simplify_ms"] += (t2 - t1) * 1e3
        out = _path_array(path, space.getDimension())
        out[0], out[-1] = qs, qg  # exact ends (OMPL copies them, but be explicit)
        raw[0], raw[-1] = qs, qg
        for cand in (out, raw) if simplify else (raw,):
            if check_path(self.world, cand, finger):
                self.stats["check_ms"] += (time.perf_counter() - t2) * 1e3
                self.stats["waypoints"] = len(cand)
                return cand
        self.stats["check_ms"] += (time.perf_counter() - t2) * 1e3
        return None


def _margin_at(q: np.ndarray, margin: float, tight: list[np.ndarray]) -> float:
    """The planning margin at q: 0 within END_MARGIN_RADIUS (max-norm) of a tight end."""
    for e in tight:
        if float(np.abs(q - e).max()) < END_MARGIN_RADIUS:
            return 0.0
    return margin


def _margins_at(Q: np.ndarray, margin: float, tight: list[np.ndarray]) -> np.ndarray:
    """(B,) `_margin_at` of each row of Q (B, 7) [rad]."""
    m = np.full(len(Q), margin)
    for e in tight:
        m[np.abs(Q - e).max(axis=1) < END_MARGIN_RADIUS] = 0.0
    return m


@functools.cache
def _motion_order(nd: int) -> np.ndarray:
    """(nd,) int64: the order OMPL's DiscreteMotionValidator checks a motion's states
    1 .. nd in, as indices 0 .. nd-1: state nd (the motion's end) first, then the middle
    of 1 .. nd-1, then the middles of the halves, breadth first."""
    out, queue = [nd - 1], collections.deque([(1, nd - 1)] if nd > 1 else [])
    while queue:
        a, b = queue.popleft()
        mid = (a + b) // 2
        out.append(mid - 1)
        if a < mid:
            queue.append((a, mid - 1))
        if b > mid:
            queue.append((mid + 1, b))
    return np.array(out, dtype=np.int64)


class _BatchMotion(ob.MotionValidator):
    """OMPL's discrete motion check, a motion's states checked as one batch.

    The same states and answer as OMPL's DiscreteMotionValidator: the motion s1 -> s2 is
    cut into ``space.validSegmentCount(s1, s2)`` segments, its states interpolated as
    RealVectorStateSpace does (a + (b - a) t), s2 itself checked (s1 is valid by OMPL's
    contract); each state at the planner's margin (`_margin_at`). They go to the
    batched check in OMPL's order (`_motion_order`: most motions an RRT tries collide,
    and that order finds it in a few states), which proves states free with the compiled
    sphere pass until one it cannot prove, checks that one with coal, and goes on
    (`BatchChecker.all_valid`)."""

    def __init__(self, si, space, world, finger, margin, tight, counter) -> None:
        super().__init__(si)
        self.space, self.world, self.finger = space, world, finger
        self.margin, self.tight, self.counter = margin, tight, counter
        self.n = world.robot.n
        self.batch = checker_of(world)

    def _states(self, s1, s2) -> np.ndarray:
        n = self.n
        a = np.array([s1[i] for i in range(n)])
        b = np.array([s2[i] for i in range(n)])
        nd = int(self.space.validSegmentCount(s1, s2))
        Q = np.empty((nd, n))
        Q[:-1] = a + (b - a) * (np.arange(1, nd)[:, None] / nd)
        Q[-1] = b
        return Q

    def checkMotion(self, s1, s2, *last) -> bool:  # noqa: N802 (OMPL's name)
        if last:  # the overload reporting the last valid state: states in order
            return self._check_last(s1, s2, last[0])
        Q = self._states(s1, s2)
        self.counter[0] += len(Q)
        m = _margins_at(Q, self.margin, self.tight) if self.tight else self.margin
        return self.batch.all_valid(Q, self.finger, m, _motion_order(len(Q)))

    def _check_last(self, s1, s2, lv) -> bool:
        Q = self._states(s1, s2)
        self.counter[0] += len(Q)
        bad = self.world.first_invalid(Q, self.finger, _margins_at(Q, self.margin, self.tight))
        if bad is None:
            return True
        lv.second = bad / len(Q)
        if lv.first is not None:
            self.space.interpolate(s1, s2, lv.second, lv.first)
        return False


def _path_array(path: og.PathGeometric, n: int) -> np.ndarray:
    return np.array([[s[i] for i in range(n)] for s in path.getStates()], dtype=np.float64)


def plan_joint_path(
    world: World,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    finger: float,
    seed: int = 0,
    time_budget: float = 2.0,
    margin: float = PLANNING_MARGIN,
) -> np.ndarray:
    """Convenience wrapper of `JointPlanner(world, margin).plan(...)`; path (n, 7) [rad]."""
    return JointPlanner(world, margin).plan(q_start, q_goal, finger, seed, time_budget)


# ---------------------------------------------------------------- Cartesian moves


def _slerp(R0: np.ndarray, R1: np.ndarray, s: float) -> np.ndarray:
    return R0 @ pin.exp3(s * pin.log3(R0.T @ R1))


def cartesian(
    world: World,
    q0: np.ndarray,
    finger: float,
    target: np.ndarray,
    margin: float = CARTESIAN_MARGIN,
    step: float = CARTESIAN_STEP,
    ik: IK | None = None,
) -> np.ndarray:
    """Move the hand from its pose at q0 (7,) [rad] to world pose `target` (4, 4) along a
    straight line (orientation slerped); waypoints (n, 7) [rad], starting at q0.

    The hand frame is the robot's ee link. Waypoints are IK solutions
    CARTESIAN_STEP [m] apart, each seeded by the previous one; consecutive waypoints
    differ by at most MAX_JOINT_JUMP [rad], each is within LINE_TOL of the line, and
    the segments are checked at CHECK_STEP with `margin` [m].
    Raises MotionError naming the failure (IK, joint jump, line deviation, collision).
    """
    w = world
    r = w.robot
    ik = ik or IK(r)
    q0 = np.asarray(q0, dtype=np.float64)
    T0 = r.fk(q0)
    T1 = np.asarray(target, dtype=np.float64)
    p0, p1 = T0[:3, 3], T1[:3, 3]
    length = float(np.linalg.norm(p1 - p0))
    turn = float(np.linalg.norm(_rot_log(T0[:3, :3].T @ T1[:3, :3])))
    # rotation counts as 0.1 m per rad for the spacing (5 mm <-> 0.05 rad)
    n = max(1, math.ceil(max(length, 0.1 * turn) / step - 1e-9))
    path = [q0]
    q = q0
    s, ds = 0.0, 1.0 / n
    min_ds = ds / SUBDIVIDE
    while s < 1.0 - 1e-12:
        s_next = min(1.0, s + ds)
        T = np.eye(4)
        T[:3, :3] = _slerp(T0[:3, :3], T1[:3, :3], s_next)
        T[:3, 3] = p0 + s_next * (p1 - p0)
        qn, ok = ik.local(T, q)
        jump = float(np.abs(qn - q).max())
        if not ok or jump > MAX_JOINT_JUMP:
            # A fast but continuous stretch (near a singularity) passes with shorter
            # steps; an IK branch flip stays a jump however short the step.
            if ds > min_ds * (1 + 1e-9):
                ds /= 2
                continue
            where = f"{s_next * length * 1e3:.1f} of {length * 1e3:.1f} mm"
            if not ok:
                dp, dr = ik.error(qn, T)
                raise MotionError(
                    f"straight move: IK does not follow the line at {where} "
                    f"(error {dp * 1e3:.2f} mm / {dr:.4f} rad; joint limit or singularity)"
                )
            j = int(np.abs(qn - q).argmax())
            raise MotionError(
                f"straight move: joint {r.spec.arm_joints[j]} jumps {jump:.3f} rad "
                f"(max {MAX_JOINT_JUMP}) at {where}"
            )
        path.append(qn)
        q, s = qn, s_next
        ds = min(1.0 / n, ds * 2)  # back towards the nominal spacing
    P = np.array(path)
    dev = line_deviation(r, P, p0, p1)
    if dev > LINE_TOL:
        raise MotionError(f"straight move: a waypoint is {dev * 1e3:.2f} mm off the line")
    bad = first_invalid_segment(w, P, finger, CHECK_STEP, margin)
    if bad is not None:
        qb = _first_bad_config(w, P[bad], P[min(bad + 1, len(P) - 1)], finger, margin)
        a, b = (
            float(np.linalg.norm(r.fk(P[k])[:3, 3] - p0)) for k in (bad, min(bad + 1, len(P) - 1))
        )
        raise MotionError(
            f"straight move collides at {a * 1e3:.0f}-{b * 1e3:.0f} mm "
            f"of {length * 1e3:.1f} mm: {_describe(w, qb, finger, margin)}"
        )
    return P


def straight(
    world: World,
    q0: np.ndarray,
    finger: float,
    delta_xyz: np.ndarray,
    margin: float = CARTESIAN_MARGIN,
    step: float = CARTESIAN_STEP,
    ik: IK | None = None,
) -> np.ndarray:
    """Translate the hand by `delta_xyz` (3,) [m] (world frame), keeping its orientation.

    Waypoints (n, 7) [rad] starting at q0; see `cartesian` for the guarantees and errors.
    """
    T = world.robot.fk(np.asarray(q0, dtype=np.float64))
    T[:3, 3] += np.asarray(delta_xyz, dtype=np.float64).reshape(3)
    return cartesian(world, q0, finger, T, margin, step, ik)


def _rot_log(R: np.ndarray) -> np.ndarray:
    return pin.log3(R)


def line_deviation(robot, path: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> float:
    """Largest distance [m] of the hand origin from segment p0-p1 at the waypoints of
    `path` (n, 7) and at the joint-space midpoints between them."""
    P = np.asarray(path, dtype=np.float64)
    Q = np.vstack([P, (P[:-1] + P[1:]) / 2]) if len(P) > 1 else P
    pts = np.array([robot.fk(q)[:3, 3] for q in Q])
    d = p1 - p0
    L2 = float(d @ d)
    t = np.clip((pts - p0) @ d / L2, 0.0, 1.0) if L2 > 0 else np.zeros(len(pts))
    return float(np.linalg.norm(pts - (p0 + t[:, None] * d), axis=1).max())
