"""The motion level for one part: its dynamic regrasp graph, and the motions along a path.

A ``PartPlanner`` builds the part's circles (initial pose, placements x yaws, goal),
evaluates them lazily (IK, collisions, the fingers closing) as shortest paths reach them,
and plans the motions of a fully evaluated path hold by hold. A motion that fails takes
its node out of the graph (``RegraspGraph.remove``); one that only ran out of time is
deferred and tried again with a doubled budget once nothing else is left. When the
graph runs out of paths, ``PartFailure`` says why, with a ``Cause``. It is composed of
two objects, each given what it reads: the circles and their evaluation, ``PartCircles``
(``planner.regrasp.part_circles``), and the motions along a path, ``PartMotions``
(``planner.regrasp.part_motions``), sharing the part's ``HandGrasps`` and the finger checks;
the graph is the planner's and is handed to them where they need it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from graspdb.errors import SearchFailure
from graspdb.parts.task import Table
from planner.plans.plan import StepRecorder
from planner.query.context import Context
from planner.query.problem import PartData
from planner.regrasp.graph import (
    Circle,
    Layer,
    MotionFailed,
    RegraspGraph,
    path_holds,
)
from planner.regrasp.part_circles import Failed, PartCircles
from planner.regrasp.part_motions import Fingers, HandGrasps, PartMotions

_EVAL_RANK = {Layer.GOAL: 0, Layer.MIDDLE: 1, Layer.INIT: 2}  # most constrained first


class Cause(StrEnum):
    """Why a part (or a candidate) has no plan: the first thing a user needs to know."""

    NO_GRASP_INITIAL = "no collision-free, reachable grasp at its initial pose"
    NO_GRASP_GOAL = "no collision-free, reachable grasp at its goal"
    NO_REGRASP_PATH = "no chain of placements joins its initial grasps to its goal grasps"
    MOTIONS = "every path's motions failed"
    TIMED_OUT = "motions ran out of time (not a proof)"
    TIME_LIMIT = "the query's time limit was reached (not a proof)"
    BASE_GOAL = "the base's goal pose is unusable"
    OFFLINE = "rejected when the pair was built"
    VERIFY = "the found plan fails in simulation (physics replay, not a proof)"


# the causes a part's graph can prove (the others rest on motions, or ran out of time)
_PROOFS = (Cause.NO_GRASP_INITIAL, Cause.NO_GRASP_GOAL, Cause.NO_REGRASP_PATH)


class PartFailure(SearchFailure):
    """A part's regrasp graph ran out of paths. ``part``: its task name; ``cause``.
    ``proven``: no path exists in the graph the options allow (no cap cut a circle
    short, every failure proven, no motion failed or ran out of time)."""

    def __init__(self, message: str, part: str, cause: Cause, proven: bool = False):
        super().__init__(message)
        self.part = part
        self.cause = cause
        self.proven = proven


@dataclass
class Goal:
    """What a part's bottom layer is and how its plan ends.

    pose : (4, 4) the goal circle's part pose (final pose, or retracted pose)
    grasps : candidate grasp indices;  insert_to : (4, 4) assembled pose or None
    """

    pose: np.ndarray
    grasps: np.ndarray
    insert_to: np.ndarray | None = None


class PartPlanner:
    """The regrasp graph of one part and the motions along its paths.

    ctx : the query's context;  part : the part;  goal : its goal
    others : the other parts (they stay where they are while this one moves)
    table : the task's table;  shared : see ``PartCircles``
    circles : its ``PartCircles``;  motions : its ``PartMotions``
    """

    def __init__(
        self,
        ctx: Context,
        part: PartData,
        goal: Goal,
        others: list[PartData],
        table: Table,
        shared: dict[str, Circle] | None = None,
    ):
        self.ctx, self.part, self.goal, self.others, self.table = ctx, part, goal, others, table
        grasps = HandGrasps.of(part, ctx.gripper)
        fingers = Fingers(ctx.world, ctx.gripper)
        self.quality, self.f_pre = grasps.quality, grasps.f_pre
        self.circles = PartCircles(ctx, part, goal, others, table, grasps, fingers, shared)
        self.motions = PartMotions(ctx, part, goal, grasps, fingers)
        self.graph: RegraspGraph | None = None
        self.failures: list[str] = []
        self.chosen: list[tuple[str, int]] | None = None
        self.hopeless_proven = False  # what the last ``hopeless`` that held rested on

    @property
    def narrow(self) -> float | None:
        """How narrow the hand was left where a grasp failed (``PartMotions.narrow``)."""
        return self.motions.narrow

    def share_free(self, free: dict, movers: list[str]) -> None:
        """Share ``free`` (``PartCircles.share_free``) with the other attempts."""
        self.circles.share_free(free, movers)

    def graspable_where_it_lies(self) -> Circle:
        """The part's initial circle evaluated until one grasp is valid or none is left
        (in the world as it is: the caller moves the other parts away to ask whether the
        part can be grasped at all where it lies)."""
        init = self.circles.build()[0]
        self.graph = RegraspGraph([init], self.quality, self.ctx.options.per_circle)
        while not init.valid and self.circles.evaluate(self.graph, init, 1) and not init.exhausted:
            pass
        return init

    def keep_evaluated(self) -> None:
        """Hand the evaluated initial and placement circles to later attempts."""
        shared = self.circles.shared
        if shared is not None and self.graph is not None:
            for c in self.graph.circles.values():
                if c.evaluated and c.layer is not Layer.GOAL:
                    shared[c.key] = c

    def hopeless(self, free: dict | None, movers: list[str]) -> bool:
        """Whether earlier attempts already proved that this part has no path, wherever
        the parts in ``movers`` are: in a graph whose circles offer every candidate not
        known to fail with those parts out of the way (``free``, see ``share_free``; the
        goal, which changes with every attempt, offers all of its candidates), not even
        an optimistic path exists. The parts that moved can only take grasps away, so
        that is a proof, and it needs no motion of theirs: the search asks it before
        planning the base."""
        if not free or not movers:
            return False
        out = []
        o = self.ctx.options
        failures = []
        for c in self.circles.build():
            known = free.get(c.key, {}) if c.layer is not Layer.GOAL else {}
            failed = {g: f for g, f in known.items() if isinstance(f, Failed)}
            failures += failed.values()
            n_valid = len(known) - len(failed)
            # a circle's grasps are tried options.tries times a query at most, and it
            # keeps per_circle valid ones, as the base's circles (shared between
            # attempts) do
            exhausted = len(known) >= o.tries or n_valid >= o.per_circle
            out.append(
                Circle(
                    c.key,
                    c.layer,
                    c.pose,
                    c.candidates,
                    c.placement,
                    c.yaw,
                    evaluated=True,
                    valid={g: q for g, q in known.items() if g not in failed},
                    order=np.asarray(c.candidates, dtype=np.int64),
                    checked=set(failed),
                    exhausted=exhausted,
                    capped=exhausted and len(known) < len(c.candidates),
                )
            )
        graph = RegraspGraph(out, self.quality, o.per_circle)
        if graph.shortest(optimistic=True) is not None:
            return False
        # a proof over the stored model only when no cap cut a circle short and every
        # failure it rests on is proven
        self.hopeless_proven = not any(c.capped for c in out) and all(f.proven for f in failures)
        return True

    def wide_enough(self, grasps: np.ndarray, then: PartPlanner) -> np.ndarray | None:
        """Of this part's ``grasps`` (for its last hold), those whose release leaves the
        hand open at least as wide as one of the grasps ``then`` (the part planned next)
        found valid where it lies wants, when ``then`` failed because the hand was too
        narrow (``narrow``); None when that is not why, or nothing changes."""
        init = then.graph.circles.get("init") if then.graph is not None else None
        if then.narrow is None or init is None or not init.valid:
            return None
        o = self.ctx.gripper.finger_of
        need = min(o(float(then.f_pre[g])) for g in init.valid)
        g = np.asarray(grasps, dtype=np.int64)
        keep = g[np.array([o(float(self.f_pre[k])) >= need - 1e-9 for k in g], dtype=bool)]
        return keep if 0 < len(keep) < len(g) else None

    def hopeless_failure(self, movers: list[str]) -> PartFailure:
        return PartFailure(
            f"{self.part.name}: {Cause.NO_REGRASP_PATH}: not even with "
            f"{', '.join(movers)} out of the way (what earlier attempts found)",
            self.part.name,
            Cause.NO_REGRASP_PATH,
            proven=self.hopeless_proven,
        )

    # ---------------------------------------------------------------- search

    def plan(self, rec: StepRecorder) -> StepRecorder:
        """Plan this part from the world's current state; returns the extended recorder.

        Raises PartFailure (with its cause) when the graph runs out of paths.
        """
        ctx, circles = self.ctx, self.circles
        if self.hopeless(circles.free, circles.movers):
            raise self.hopeless_failure(circles.movers)
        self.graph = RegraspGraph(circles.build(), self.quality, ctx.options.per_circle)
        turn = [0, 0]  # evaluations of more end grasps, of new placements (taking turns)
        while True:
            if ctx.clock.expired():
                raise self._failure("time limit reached")
            path = self.graph.shortest()
            if path is None:
                # Lazy to the end, and only where it can matter: the cheapest path through
                # grasps not tried yet says which to try; none proves there is no path.
                hope = self.graph.shortest(optimistic=True)
                if hope is not None and circles.try_untried(self.graph, hope):
                    continue
                # Motions that only timed out get another chance with twice the time.
                if self.graph.deferred and ctx.clock.remaining() > 0:
                    self.graph.restore_deferred()
                    ctx.rrt_budget *= 2
                    continue
                raise self._failure("no path in the regrasp graph")
            on_path = list(dict.fromkeys(self.graph.circles[k] for k, _ in path))
            pending = [c for c in on_path if not c.evaluated]
            if any(c.layer is Layer.MIDDLE for c in pending):
                # A path through a new placement: take turns with the initial pose and the
                # goal offering more grasps, as a direct path would need no placement.
                cs = self.graph.circles
                ends = [c for c in (cs["goal"], cs["init"]) if c.evaluated and not c.exhausted]
                if ends and turn[0] <= turn[1] and circles.evaluate(self.graph, ends[0]):
                    turn[0] += 1
                    continue
                turn[1] += 1
            pending = [c for c in on_path if not c.evaluated]
            if pending:
                circles.evaluate(self.graph, min(pending, key=lambda c: _EVAL_RANK[c.layer]))
                continue
            if len(path_holds(path)) > 1:
                # A path with regrasps: before paying for its motions, let the circles
                # that decide whether fewer regrasps would do (this path's, the initial
                # pose's and the goal's) offer all their grasps, then search again.
                cs = self.graph.circles
                wider = dict.fromkeys([cs["init"], cs["goal"]] + [cs[k] for k, _ in path])
                if any([circles.evaluate(self.graph, c) for c in wider if not c.exhausted]):
                    continue
            try:
                out = self.motions.execute(rec, path, self.graph.circles)
            except MotionFailed as exc:
                self.failures.append(str(exc))
                if exc.timed_out:
                    self.graph.defer(exc.node, str(exc))
                else:
                    for node in (exc.node, *exc.also):
                        self.graph.remove(node, str(exc))
                continue
            self.chosen = path
            return out

    def _failure(self, head: str) -> PartFailure:
        """The PartFailure for an exhausted graph: the cause first, then the details."""
        cs = self.graph.circles
        init, goal = cs["init"], cs["goal"]
        mids = [c for c in cs.values() if c.layer is Layer.MIDDLE]
        touched = {k for k, _, _ in self.graph.pruned} | {k for k, _ in self.graph.deferred}

        def none_valid(c: Circle) -> bool:  # no grasp at all, not: all lost to motions
            exhausted = c.evaluated and c.exhausted and not c.valid and c.key not in touched
            return not len(c.candidates) or exhausted

        bits = []
        if self.ctx.clock.expired():
            cause = Cause.TIME_LIMIT
        elif none_valid(init):
            cause = Cause.NO_GRASP_INITIAL
            bits.append(f"initial pose: {init.reason or 'no stored grasp is usable there'}")
        elif none_valid(goal):
            cause = Cause.NO_GRASP_GOAL
            bits.append(
                f"goal: {goal.reason or 'no stored grasp clears the table there within reach'}"
            )
        elif (
            init.valid
            and goal.valid
            and not (set(init.valid) & set(goal.valid))
            and not (self.failures)
        ):
            cause = Cause.NO_REGRASP_PATH
            n_ok = sum(bool(c.valid) for c in mids if c.evaluated)
            bits.append(
                f"no grasp common to the initial pose and the goal; "
                f"{n_ok} of {len(mids)} intermediate placements usable"
            )
        elif self.graph.deferred:
            cause = Cause.TIMED_OUT
        else:
            cause = Cause.MOTIONS if self.failures else Cause.NO_REGRASP_PATH
        if self.failures:
            bits.append(f"{len(self.failures)} motions failed, last: {self.failures[-1]}")
        detail = "; ".join([head, *bits])
        proven = cause in _PROOFS and not self.failures and not self.graph.deferred
        proven = proven and not any(self._cut(c) for c in cs.values())
        return PartFailure(f"{self.part.name}: {cause}: {detail}", self.part.name, cause, proven)

    def _cut(self, c: Circle) -> bool:
        """Whether a cap, or a failure without a proof, left circle c short of everything
        it could offer (an unevaluated circle offers its first per_circle candidates)."""
        if not c.evaluated:
            return len(c.candidates) > self.ctx.options.per_circle
        return c.capped or c.unproven > 0
