"""What one planning query shares: its options, clock, statistics, and the solvers bound
to its robot and world (IK, RRTConnect, straight moves), with the bookkeeping that
turns a failed motion into a reason."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
import pinocchio as pin

from graspdb import tolerances as tol
from graspdb.errors import MotionError, PlanningError
from graspdb.grippers.gripper import Gripper
from planner.regrasp.graph import MotionFailed
from planner.robot.arm import Robot
from planner.timing.trajectory import check_dt
from planner.world.collision import Overlap, World
from planner.world.ik import IK
from planner.world.motion import JointPlanner


@dataclass
class Options:
    """How to search (every default is a constant of graspdb/tolerances.py)."""

    seed: int = 0
    time_limit: float = tol.PLAN_TIME_LIMIT  # [s] for the whole query
    best: bool = False  # keep searching all candidates, return the cheapest plan
    rotations: int = tol.PLACEMENT_ROTATIONS  # middle-layer yaws per placement
    goal_yaws: int = tol.GOAL_YAWS
    per_circle: int = tol.PER_CIRCLE
    max_candidates: int | None = None  # stop after this many (candidate, yaw) attempts
    dt: float = tol.TRAJECTORY_DT  # [s] sampling period of the moves' trajectories
    widen: bool = True  # before "not found", widen the search (planner.assembly.widening)
    # a found plan's document -> planner.assembly.verify.Verdict (graspdb plan --simulate): a
    # rejected plan is not answered, the search goes on (planner.assembly.verify)
    verify: Callable[[dict], object] | None = field(default=None, repr=False, compare=False)
    # set per widening level (planner.assembly.widening.level_options), not by users:
    tries_per_circle: int | None = None  # IK attempts per circle (None: 3 x per_circle)
    ik_restarts: int = tol.IK_RESTARTS  # IK restarts per grasp at a circle
    spots: int = 0  # extra xy spots for the intermediate placements
    prove: bool = False  # an IK failure looks for a proof (the hand itself collides)
    level: int = 0  # the widening level these options are

    def __post_init__(self) -> None:
        check_dt(self.dt)  # a bad dt is refused before anything is planned
        if self.dt < tol.TRAJECTORY_MIN_DT:  # a plan read may be finer; one made may not
            raise PlanningError(
                f"dt must be in [{tol.TRAJECTORY_MIN_DT:g}, {tol.TRAJECTORY_MAX_DT:g}] s to "
                f"plan with (finer asks millions of samples a move), got {self.dt!r}"
            )
        if self.seed < 0:
            raise PlanningError(f"seed must be a non-negative integer, got {self.seed}")
        if not self.time_limit > 0:
            raise PlanningError(f"time limit must be positive, got {self.time_limit}")
        for name in ("rotations", "goal_yaws", "per_circle"):
            if getattr(self, name) < 1:
                raise PlanningError(f"{name} must be at least 1, got {getattr(self, name)}")

    @property
    def tries(self) -> int:
        """IK attempts per circle at most."""
        if self.tries_per_circle is not None:
            return self.tries_per_circle
        return tol.TRIES_PER_CIRCLE * self.per_circle // tol.PER_CIRCLE


class Clock:
    """A deadline shared by everything in one query."""

    def __init__(self, limit: float):
        self.t0 = time.perf_counter()
        self.limit = float(limit)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def remaining(self) -> float:
        return self.limit - self.elapsed()

    def expired(self) -> bool:
        return self.remaining() <= 0


@dataclass
class Seconds:
    """Where a query's time went [s]."""

    ik: float = 0.0
    rrt: float = 0.0
    cartesian: float = 0.0
    graph: float = 0.0


@dataclass
class SearchStats:
    """Counters of one query (reported in the plan's ``search``)."""

    ik_calls: int = 0
    rrt_calls: int = 0
    rrt_failures: int = 0
    rrt_timeouts: int = 0
    cartesian_calls: int = 0
    seconds: Seconds = field(default_factory=Seconds)

    def counts(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k != "seconds"}


@dataclass
class Context:
    """Everything one query shares: robot, world, solvers, clock, seeds, statistics.

    gripper : the record the stored grasps were made for (read from the database).
    f_open : the finger joints' value with the hand open.
    rrt_budget : [s] the current budget of one RRTConnect call; doubled each time the
        timed-out motions are retried.
    """

    robot: Robot
    world: World
    ik: IK
    joint: JointPlanner
    clock: Clock
    options: Options
    start: np.ndarray
    f_open: float
    overlap: Overlap
    gripper: Gripper
    rng: np.random.Generator
    stats: SearchStats = field(default_factory=SearchStats)
    rrt_seed: int = 0
    rrt_budget: float = tol.RRT_BUDGET
    # per part name: circles the base part's graphs evaluated (see PartPlanner.shared)
    shared_circles: dict = field(default_factory=dict)
    # per part name: its grasps' configurations with the base out of the way, per circle
    # (see PartPlanner._grasp_solution)
    free_circles: dict = field(default_factory=dict)
    # (part name, pose bytes) -> its grasps whose open hand clears the table there and are
    # in reach (PartPlanner._usable: the same initial pose in every attempt)
    usable: dict = field(default_factory=dict)
    # (attempt key, yaw) tried at an earlier widening level without a plan: the next
    # level tries its other yaws first (planner.assembly.widening.untried_first)
    tried_yaws: set = field(default_factory=set)
    # Options.verify's verdicts, in order (the plan's search.simulation), and by steps' hash
    verdicts: list = field(default_factory=list)
    verdicts_seen: dict = field(default_factory=dict)
    # (the links rigid with the hand and the fingers, every robot frame): hand_blocked
    _hand_links: tuple[set, set] | None = None

    def next_seed(self) -> int:
        self.rrt_seed += 1
        return self.options.seed * 100003 + self.rrt_seed

    def rrt(self, q0, q1, finger, what: str, node) -> np.ndarray:
        """RRTConnect from q0 to q1; MotionFailed (timed_out when only time ran out)."""
        budget = min(self.rrt_budget, self.clock.remaining())
        if budget <= 0:
            raise MotionFailed(f"{what}: time limit reached", node, timed_out=True)
        t = time.perf_counter()
        self.stats.rrt_calls += 1
        seed = self.next_seed()
        try:
            return self.joint.plan(q0, q1, finger, seed=seed, time_budget=budget)
        except MotionError as exc:
            self.stats.rrt_failures += 1
            # RRTConnect proves nothing when it stops: only a start or goal in collision
            # (or out of limits) is a real failure, everything else ran out of time.
            timed_out = getattr(exc, "timed_out", False)
            self.stats.rrt_timeouts += timed_out
            raise MotionFailed(f"{what}: {exc}", node, timed_out=timed_out) from None
        finally:
            self.stats.seconds.rrt += time.perf_counter() - t

    def line(self, fn, *args, what: str, node) -> np.ndarray:
        """A straight move (``motion.straight`` or ``motion.cartesian``); MotionFailed."""
        t = time.perf_counter()
        self.stats.cartesian_calls += 1
        try:
            return fn(self.world, *args, ik=self.ik)
        except MotionError as exc:
            raise MotionFailed(f"{what}: {exc}", node) from None
        finally:
            self.stats.seconds.cartesian += time.perf_counter() - t

    def grasp_ik(self, T, seed, finger) -> tuple[np.ndarray | None, bool]:
        """Collision-free IK for a grasp's hand pose ``T`` (4, 4) with the fingers at
        ``finger``, with the options' restarts: (configuration or None, proven).

        ``proven``: the failure holds for every arm configuration, because the links
        rigid with the hand (and the fingers) collide at a solution (they are where
        ``T`` puts them whatever the arm does), or because IK_RESTARTS_MAX restarts
        failed. Without ``options.prove`` this is ``solve_ik`` (level 0: the same
        solver calls, so the same plans), and a failure is never proven."""
        o = self.options
        if not o.prove:
            return self.solve_ik(T, seed, finger, restarts=o.ik_restarts), False
        t = time.perf_counter()
        self.stats.ik_calls += 1
        robot, world = self.robot, self.world
        try:
            Tb = robot.base_inv @ np.asarray(T, dtype=np.float64)
            Tt = pin.SE3(Tb[:3, :3], Tb[:3, 3])
            for k in range(o.ik_restarts + 1):
                q0 = seed if k == 0 else robot.random_q(self.rng)
                q, ok = self.ik.local(Tt, q0)
                if not ok:
                    continue
                q = q if k == 0 else robot.unwrap(q, seed)
                if world.is_valid(q, finger, 0.0):
                    return q, False
                if self.hand_blocked(q, finger):
                    return None, True
            return None, o.ik_restarts >= tol.IK_RESTARTS_MAX
        finally:
            self.stats.seconds.ik += time.perf_counter() - t

    def hand_blocked(self, q: np.ndarray, finger: float) -> bool:
        """Whether a link rigid with the hand, or a finger, collides with something that
        is not the robot at q: where the hand pose and the finger value put it."""
        if self._hand_links is None:
            m = self.robot.full_model
            joint = m.frames[m.getFrameId(self.robot.spec.ee_link)].parentJoint
            below = set(m.subtrees[joint])  # the hand's joint and the fingers' below it
            hand = {
                m.frames[g.parentFrame].name
                for g in self.robot.full_collision_model.geometryObjects
                if g.parentJoint in below
            }
            self._hand_links = (hand, {f.name for f in m.frames})
        hand, robot_links = self._hand_links
        for a, b in self.world.collisions(q, finger, 0.0):
            for x, y in ((a, b), (b, a)):
                if x in hand and y not in robot_links:
                    return True
        return False

    def solve_ik(self, T, seed, finger, restarts=tol.IK_RESTARTS) -> np.ndarray | None:
        """Collision-free IK at margin 0 with the fingers at ``finger``, or None."""
        t = time.perf_counter()
        self.stats.ik_calls += 1
        q = self.ik.solve(
            T,
            seed=seed,
            world=self.world,
            finger=finger,
            margin=0.0,
            rng=self.rng,
            restarts=restarts,
            candidates=1,
        )
        self.stats.seconds.ik += time.perf_counter() - t
        return q
