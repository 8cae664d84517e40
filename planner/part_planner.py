"""The motion level for one part: its dynamic regrasp graph, and the motions along a path.

A ``PartPlanner`` builds the part's circles (initial pose, placements x yaws, goal),
evaluates them lazily (IK, collisions, the fingers closing) as shortest paths reach them,
and plans the motions of a fully evaluated path hold by hold. A motion that fails takes
its node out of the graph (``RegraspGraph.remove``); one that only ran out of time is
deferred and tried again with a doubled budget once nothing else is left. When the
graph runs out of paths, ``PartFailure`` says why, with a ``Cause``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import SearchFailure
from graspdb.hand import hand_min_z, open_finger
from graspdb.task import Table, resting_error
from graspdb.transforms import rot_z, translation
from graspdb.transforms import translation as _txyz
from planner.context import Context
from planner.part_motions import PartMotions
from planner.plan import StepRecorder
from planner.problem import PartData
from planner.regrasp import (
    Circle,
    Layer,
    MotionFailed,
    RegraspGraph,
    path_holds,
    prioritise,
    reachable,
)

_EVAL_RANK = {Layer.GOAL: 0, Layer.MIDDLE: 1, Layer.INIT: 2}  # most constrained first
FAR = _txyz(0.0, 0.0, -100.0)  # [m] a pose no robot link reaches: "out of the way"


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


class PartFailure(SearchFailure):
    """A part's regrasp graph ran out of paths. ``part``: its task name; ``cause``."""

    def __init__(self, message: str, part: str, cause: Cause):
        super().__init__(message)
        self.part = part
        self.cause = cause


@dataclass
class Goal:
    """What a part's bottom layer is and how its plan ends.

    pose : (4, 4) the goal circle's part pose (final pose, or retracted pose)
    grasps : candidate grasp indices;  insert_to : (4, 4) assembled pose or None
    """

    pose: np.ndarray
    grasps: np.ndarray
    insert_to: np.ndarray | None = None


class PartPlanner(PartMotions):
    """The regrasp graph of one part and the motions along its paths.

    ctx : the query's context;  part : the part;  goal : its goal
    others : the other parts (they stay where they are while this one moves)
    table : the task's table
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
        # Circles evaluated by earlier attempts in the same world (the base part is planned
        # first, with every part where it lies, in every attempt): its initial pose and
        # placements are evaluated once per query, not once per candidate and yaw.
        self.shared = shared
        # For a part planned after others moved (see _grasp_solution): per circle key,
        # grasp -> its configuration with the parts in ``movers`` out of the way.
        self.free: dict[str, dict[int, np.ndarray | None]] | None = None
        self.movers: list[str] = []
        self._mover_poses: dict[str, np.ndarray] = {}
        g = part.grasps
        self.quality = g.quality
        self.hand_in_part = g.hand_in_part
        self.finger = ctx.gripper.joint_value(g.width / 2)  # closed on the part
        # the opening each grasp was built with: the hand approaches and lets go with it
        self.f_pre = ctx.gripper.joint_value(open_finger(g.width, ctx.gripper, g.clearance))
        self.graph: RegraspGraph | None = None
        self.failures: list[str] = []
        self.chosen: list[tuple[str, int]] | None = None
        self._first_hold_steps = -1  # steps recorded before this part's first hold (execute)

    # ---------------------------------------------------------------- circles

    def _usable(self, pose: np.ndarray, cands: np.ndarray) -> np.ndarray:
        """The grasps at ``pose`` whose open hand clears the table and that are in reach."""
        if not len(cands):
            return cands
        key = (self.part.name, pose.tobytes(), cands.tobytes())
        hit = self.ctx.usable.get(key)
        if hit is not None:
            return hit
        H = pose @ self.hand_in_part[cands]
        g = self.part.grasps
        opening = open_finger(g.width[cands], self.ctx.gripper, g.clearance[cands])
        z = hand_min_z(self.ctx.gripper, H, opening)
        ok = (z >= self.table.height + tol.TABLE_CLEARANCE) & reachable(H, self.ctx.robot)
        self.ctx.usable[key] = cands[ok]
        return cands[ok]

    def circles(self) -> list[Circle]:
        """The graph's circles. Each offers its grasps best first, but those that could
        join it to the other end come first: the initial pose's that are also goal grasps,
        the goal's that are also initial grasps, a placement's that are either (taking
        turns). Only the first ``per_circle`` of a circle are nodes until it is evaluated,
        so a graph of the best grasps alone could miss every connection (a peg whose best
        grasps are at its middle, inserted holding its top)."""
        ctx, part = self.ctx, self.part
        all_g = np.arange(len(part.grasps), dtype=np.int64)
        init_pose = ctx.world.part_pose(part.name)
        init = self._usable(init_pose, all_g)
        gc = np.asarray(self.goal.grasps, dtype=np.int64)  # filtered offline for this goal
        gc = gc[reachable(self.goal.pose @ self.hand_in_part[gc], ctx.robot)]
        ends = [set(init.tolist()), set(gc.tolist())]
        out = [Circle("init", Layer.INIT, init_pose, prioritise(init, self.quality, ends[1]))]
        x0, y0 = init_pose[0, 3], init_pose[1, 3]
        R = ctx.options.rotations
        for p in range(len(part.placements)):
            # Optimistic until evaluated: the grasps that clear the table in this placement
            # (stored; yaw does not change that). Stability on this table and overlaps are
            # checked when the search first reaches the circle.
            cands = prioritise(part.placements.grasps[p], self.quality, ends)
            for k in range(R):
                yaw = 2 * math.pi * k / R
                pose = translation(x0, y0, self.table.height) @ rot_z(yaw)
                pose = pose @ part.placements.part_in_table[p]
                out.append(Circle(f"p{p}y{k}", Layer.MIDDLE, pose, cands, p, yaw))
        goal = prioritise(gc, self.quality, ends[0])
        out.append(Circle("goal", Layer.GOAL, self.goal.pose, goal))
        if self.shared is not None:
            for i, c in enumerate(out):
                old = self.shared.get(c.key)
                if c.layer is not Layer.GOAL and old is not None and old.evaluated:
                    out[i] = old
        return out

    def share_free(self, free: dict, movers: list[str]) -> None:
        """Share ``free`` (see _grasp_solution) for the circles other than the goal, whose
        world differs only by where the parts in ``movers`` are."""
        self.free, self.movers = free, list(movers)
        self._mover_poses = {n: self.ctx.world.part_pose(n) for n in movers}

    def graspable_where_it_lies(self) -> Circle:
        """The part's initial circle evaluated until one grasp is valid or none is left
        (in the world as it is: the caller moves the other parts away to ask whether the
        part can be grasped at all where it lies)."""
        init = self.circles()[0]
        self.graph = RegraspGraph([init], self.quality, self.ctx.options.per_circle)
        while not init.valid and self.evaluate(init, batch=1) and not init.exhausted:
            pass
        return init

    def keep_evaluated(self) -> None:
        """Hand the evaluated initial and placement circles to later attempts."""
        if self.shared is not None and self.graph is not None:
            for c in self.graph.circles.values():
                if c.evaluated and c.layer is not Layer.GOAL:
                    self.shared[c.key] = c

    def evaluate(self, c: Circle, batch: int = tol.EVAL_BATCH) -> bool:
        """IK (collision-free, hand open, the part in place) and the closing fingers for
        the circle's next grasps, until ``batch`` more are valid. Returns whether anything
        was tried."""
        ctx, part, graph = self.ctx, self.part, self.graph
        t = time.perf_counter()
        if c.order is None:
            if c.layer is Layer.MIDDLE and self._unusable(c):
                c.order, c.exhausted = np.zeros(0, np.int64), True
                graph.set_valid(c)
                return False
            preferred = [
                set(o.valid)
                for o in graph.circles.values()
                if o.evaluated and o is not c and o.valid
            ]
            cands = c.candidates
            if c.layer is Layer.MIDDLE:
                cands = cands[reachable(c.pose @ self.hand_in_part[cands], ctx.robot)]
            c.order = prioritise(cands, self.quality, preferred)
        here = ctx.world.part_pose(part.name)
        ctx.world.set_part_pose(part.name, c.pose)
        seed = next(reversed(c.valid.values())) if c.valid else ctx.start
        target = len(c.valid) + batch
        start = c.cursor
        blocked = np.zeros(0, dtype=bool)  # wrist in the table, for order[start:]
        try:
            while c.cursor < len(c.order) and len(c.valid) < target and not ctx.clock.expired():
                if len(c.valid) >= ctx.options.per_circle or c.tried >= tol.TRIES_PER_CIRCLE:
                    break
                i = c.cursor
                if i - start >= len(blocked):  # no configuration can be valid: skip the IK
                    chunk = c.order[i : i + tol.EVAL_BATCH * 2]
                    hit = ctx.world.wrist_in_table(c.pose @ self.hand_in_part[chunk])
                    blocked = np.concatenate([blocked, hit])
                g = int(c.order[i])
                c.cursor += 1
                if blocked[i - start]:
                    self._no_wrist(c, [g])
                    continue
                if g in c.checked:
                    continue
                c.tried += 1
                q = self._grasp_solution(c, g, seed)
                if q is not None:
                    c.valid[g] = q
                    seed = q
        finally:
            ctx.world.set_part_pose(part.name, here)
        c.exhausted = (
            c.cursor >= len(c.order)
            or len(c.valid) >= ctx.options.per_circle
            or c.tried >= tol.TRIES_PER_CIRCLE
        )
        if not c.valid and not c.reason:
            c.reason = (
                f"none of {c.tried} grasps tried has a collision-free IK solution with the "
                "fingers closing freely"
                if c.tried
                else "no stored grasp clears the table there within the arm's reach"
            )
        graph.set_valid(c)
        ctx.stats.seconds.graph += time.perf_counter() - t
        return c.cursor > start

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
        for c in self.circles():
            known = free.get(c.key, {}) if c.layer is not Layer.GOAL else {}
            out.append(
                Circle(
                    c.key,
                    c.layer,
                    c.pose,
                    c.candidates,
                    c.placement,
                    c.yaw,
                    evaluated=True,
                    valid={g: q for g, q in known.items() if q is not None},
                    order=np.asarray(c.candidates, dtype=np.int64),
                    checked={g for g, q in known.items() if q is None},
                    # a circle's grasps are tried TRIES_PER_CIRCLE times a query at most,
                    # and it keeps per_circle valid ones, as the base's circles (shared
                    # between attempts) do
                    exhausted=len(known) >= tol.TRIES_PER_CIRCLE
                    or sum(q is not None for q in known.values()) >= self.ctx.options.per_circle,
                )
            )
        graph = RegraspGraph(out, self.quality, self.ctx.options.per_circle)
        return graph.shortest(optimistic=True) is None

    def hopeless_failure(self, movers: list[str]) -> PartFailure:
        return PartFailure(
            f"{self.part.name}: {Cause.NO_REGRASP_PATH}: not even with "
            f"{', '.join(movers)} out of the way (what earlier attempts found)",
            self.part.name,
            Cause.NO_REGRASP_PATH,
        )

    def _no_wrist(self, c: Circle, grasps) -> None:
        """Remember grasps whose wrist would be in the table at circle c: they fail
        wherever the other parts are (see ``_hopeless``)."""
        if self.free is not None and c.layer is not Layer.GOAL:
            known = self.free.setdefault(c.key, {})
            for g in grasps:
                known.setdefault(int(g), None)

    def _try_untried(self, path: list[tuple[str, int]]) -> bool:
        """Try grasps that the evaluated circles on ``path`` (an optimistic one) have not
        tried yet, out of their order: the path's own, then those that could join the
        circle to another (in their order), EVAL_BATCH a circle at most. Grasps whose
        wrist would be in the table count as tried without IK. Returns whether any
        grasp was tried."""
        ctx, graph, any_tried = self.ctx, self.graph, False
        for c in dict.fromkeys(graph.circles[k] for k, _ in path):
            if not c.evaluated or not c.untried():
                continue
            if not c.wrist_checked:  # once per circle, vectorised
                rest = c.order[c.cursor :]
                hit = ctx.world.wrist_in_table(c.pose @ self.hand_in_part[rest])
                c.checked.update(int(g) for g in rest[hit])
                self._no_wrist(c, rest[hit])
                c.wrist_checked = True
            left = c.untried()
            on_path = [g for k, g in path if k == c.key and g in left]
            elsewhere = set().union(
                *(graph.nodes_of(o.key) for o in graph.circles.values() if o is not c),
                *(o.untried() for o in graph.circles.values() if o is not c and o.evaluated),
            )
            joins = [int(g) for g in c.order[c.cursor :] if g in left and g in elsewhere]
            todo = list(dict.fromkeys(on_path + joins))[: max(len(on_path), tol.EVAL_BATCH)]
            if not todo:
                continue
            here = ctx.world.part_pose(self.part.name)
            ctx.world.set_part_pose(self.part.name, c.pose)
            seed = next(reversed(c.valid.values())) if c.valid else ctx.start
            try:
                for g in todo:
                    c.checked.add(g)
                    c.tried += 1
                    q = self._grasp_solution(c, g, seed)
                    if q is not None:
                        c.valid[g] = q
            finally:
                ctx.world.set_part_pose(self.part.name, here)
            any_tried = True
            c.exhausted = c.exhausted or (
                len(c.valid) >= ctx.options.per_circle or c.tried >= tol.TRIES_PER_CIRCLE
            )
            graph.set_valid(c)
        return any_tried

    def _grasp_solution(self, c: Circle, g: int, seed: np.ndarray) -> np.ndarray | None:
        """A collision-free configuration for grasp ``g`` at circle ``c`` with the fingers
        closing freely, or None (the part is at the circle's pose in the world).

        With ``free`` (the other parts' attempts share it), the answer without the parts
        in ``movers`` (moved out of the way) is computed once per circle and grasp: a grasp
        that fails then fails with them anywhere; one that works is checked where they
        are now, and solved again only if they are in its way."""
        ctx, f_pre, fg = self.ctx, float(self.f_pre[g]), float(self.finger[g])
        T = c.pose @ self.hand_in_part[g]
        if self.free is None or c.layer is Layer.GOAL:  # the goal differs every attempt
            q = ctx.solve_ik(T, seed, f_pre)
            return q if q is not None and self._closing_free(q, f_pre, fg) else None
        cache = self.free.setdefault(c.key, {})
        if g not in cache:
            w = ctx.world
            for name in self.movers:
                w.set_part_pose(name, FAR)
            try:
                q = ctx.solve_ik(T, seed, f_pre)
                cache[g] = q if q is not None and self._closing_free(q, f_pre, fg) else None
            finally:
                for name in self.movers:
                    w.set_part_pose(name, self._mover_poses[name])
        q = cache[g]
        if q is None:
            return None
        if ctx.world.is_valid(q, f_pre, 0.0) and self._closing_free(q, f_pre, fg):
            return q
        q = ctx.solve_ik(T, seed, f_pre)  # the parts that moved are in its way: try again
        return q if q is not None and self._closing_free(q, f_pre, fg) else None

    # ---------------------------------------------------------------- search

    def plan(self, rec: StepRecorder) -> StepRecorder:
        """Plan this part from the world's current state; returns the extended recorder.

        Raises PartFailure (with its cause) when the graph runs out of paths.
        """
        ctx = self.ctx
        if self.hopeless(self.free, self.movers):
            raise self.hopeless_failure(self.movers)
        self.graph = RegraspGraph(self.circles(), self.quality, ctx.options.per_circle)
        turn = [0, 0]  # evaluations of more end grasps, of new placements (taking turns)
        while True:
            if ctx.clock.expired():
                raise self._failure("time limit reached")
            path = self.graph.shortest()
            if path is None:
                # Lazy to the end, and only where it can matter: the cheapest path through
                # grasps not tried yet says which to try; none proves there is no path.
                hope = self.graph.shortest(optimistic=True)
                if hope is not None and self._try_untried(hope):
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
                if ends and turn[0] <= turn[1] and self.evaluate(ends[0]):
                    turn[0] += 1
                    continue
                turn[1] += 1
            pending = [c for c in on_path if not c.evaluated]
            if pending:
                self.evaluate(min(pending, key=lambda c: _EVAL_RANK[c.layer]))
                continue
            if len(path_holds(path)) > 1:
                # A path with regrasps: before paying for its motions, let the circles
                # that decide whether fewer regrasps would do (this path's, the initial
                # pose's and the goal's) offer all their grasps, then search again.
                cs = self.graph.circles
                wider = dict.fromkeys([cs["init"], cs["goal"]] + [cs[k] for k, _ in path])
                if any([self.evaluate(c) for c in wider if not c.exhausted]):
                    continue
            try:
                out = self.execute(rec, path)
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
        return PartFailure(f"{self.part.name}: {cause}: {detail}", self.part.name, cause)

    def _unusable(self, c: Circle) -> bool:
        """A middle circle whose placement does not rest on this table or overlaps
        something; sets its reason."""
        ctx, part = self.ctx, self.part
        why = resting_error(part.record.vertices, part.record.com, c.pose, self.table)
        if not why:
            others = [(o.name, o.pieces, ctx.world.part_pose(o.name)) for o in self.others]
            why = ctx.overlap.hits(part.pieces, c.pose, others, tol.CONTACT_TOL)
        c.reason = why or ""
        return bool(why)
