"""Building and evaluating one part's circles: the lazy half of the regrasp graph.

``PartCircles`` makes the part's circles (the initial pose, every stored placement at each
yaw at the part's initial xy, the goal) with the grasps each can offer, and evaluates a
circle when the search (``planner.regrasp.part_planner``) reaches it: IK (collision-free, the
hand open, the part in place) and the fingers closing freely, best grasps first and those
that could join other circles before them, in batches. It is given what it reads (the
query's context, the part, its goal, the other parts, the table, the part's
``HandGrasps``, the finger checks, the circles shared between attempts) and the graph it
evaluates for; it keeps its own state: what ``share_free`` gives it, the last chain costs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from graspdb import tolerances as tol
from graspdb.grippers.hand import hand_min_z, open_finger
from graspdb.parts.task import Table, resting_error
from graspdb.transforms import rot_z, translation
from planner.query.context import Context
from planner.query.problem import PartData
from planner.regrasp.graph import (
    Circle,
    Layer,
    RegraspGraph,
    by_chain,
    chain_costs,
    prioritise,
    reachable,
)
from planner.regrasp.part_motions import Fingers, HandGrasps

FAR = translation(0.0, 0.0, -100.0)  # [m] a pose no robot link reaches: "out of the way"


@dataclass(frozen=True)
class Failed:
    """A grasp with no configuration at a circle (an entry of ``PartCircles.free``).

    restarts : the IK restarts it failed after;  proven : it fails for every arm
    configuration (a bound: the wrist in the table, the hand itself collides), or after
    IK_RESTARTS_MAX restarts. Only a proven failure is final: one found with fewer
    restarts than a later query asks for is solved again (``grasp_solution``)."""

    restarts: float
    proven: bool

    def holds_for(self, restarts: int) -> bool:
        return self.proven or self.restarts >= restarts


WRIST = Failed(math.inf, True)  # the wrist would be in the table: a bound


def spot_grid(table, shoulder: np.ndarray, reach: float, near: np.ndarray) -> np.ndarray:
    """(k, 2) [m] xy spots for intermediate placements: a WIDEN_SPOT_PITCH grid on the
    table (WIDEN_SPOT_EDGE inside its edges) within WIDEN_SPOT_REACH of the arm's reach
    of the shoulder and WIDEN_SPOT_MIN_SHOULDER from it (horizontally), nearest ``near``
    (2,) first (ties by x, y); the spot at ``near`` itself is left out."""
    lo = np.asarray(table.center) - np.asarray(table.size) / 2 + tol.WIDEN_SPOT_EDGE
    hi = np.asarray(table.center) + np.asarray(table.size) / 2 - tol.WIDEN_SPOT_EDGE
    if (hi < lo).any():
        return np.zeros((0, 2))
    xs = np.arange(lo[0], hi[0] + 1e-9, tol.WIDEN_SPOT_PITCH)
    ys = np.arange(lo[1], hi[1] + 1e-9, tol.WIDEN_SPOT_PITCH)
    P = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    r = np.linalg.norm(P - shoulder[:2], axis=1)
    P = P[(r >= tol.WIDEN_SPOT_MIN_SHOULDER) & (r <= tol.WIDEN_SPOT_REACH * reach)]
    d = np.linalg.norm(P - near, axis=1)
    P, d = P[d > tol.WIDEN_SPOT_PITCH / 2], d[d > tol.WIDEN_SPOT_PITCH / 2]
    return P[np.lexsort((P[:, 1], P[:, 0], np.round(d, 9)))]


class PartCircles:
    """The circles of one part's regrasp graph and their evaluation.

    ctx : the query's context;  part : the part;  goal : its goal
    (``planner.regrasp.part_planner.Goal``);  others : the other parts (where the world has
    them);  table : the task's table;  grasps : the part's ``HandGrasps``;  fingers : the
    finger checks;  shared : circles evaluated by earlier attempts in the same world, by key
    """

    def __init__(
        self,
        ctx: Context,
        part: PartData,
        goal,
        others: list[PartData],
        table: Table,
        grasps: HandGrasps,
        fingers: Fingers,
        shared: dict[str, Circle] | None = None,
    ):
        self.ctx, self.part, self.goal, self.others, self.table = ctx, part, goal, others, table
        self.quality, self.hand_in_part = grasps.quality, grasps.hand_in_part
        self.finger, self.f_pre = grasps.finger, grasps.f_pre
        self.fingers = fingers
        # Circles evaluated by earlier attempts in the same world (the base part is planned
        # first, with every part where it lies, in every attempt): its initial pose and
        # placements are evaluated once per query, not once per candidate and yaw.
        self.shared = shared
        # For a part planned after others moved (see grasp_solution): per circle key,
        # grasp -> its configuration with the parts in ``movers`` out of the way.
        self.free: dict[str, dict[int, np.ndarray | Failed]] | None = None
        self.movers: list[str] = []
        self._mover_poses: dict[str, np.ndarray] = {}
        self._chain: tuple[np.ndarray, np.ndarray] | None = None  # set by ``build``

    def share_free(self, free: dict, movers: list[str]) -> None:
        """Share ``free`` (see grasp_solution) for the circles other than the goal, whose
        world differs only by where the parts in ``movers`` are."""
        self.free, self.movers = free, list(movers)
        self._mover_poses = {n: self.ctx.world.part_pose(n) for n in movers}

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

    def build(self) -> list[Circle]:
        """The graph's circles. Each offers its grasps best first, but those that could
        join it to the other end come first: the initial pose's that are also goal grasps,
        the goal's that are also initial grasps, a placement's that are either (taking
        turns). Before all of them, the grasps on the chains with the fewest regrasps over
        the stored model (``chain_costs``: every offered grasp taken as valid). Only the
        first ``per_circle`` of a circle are nodes until it is evaluated, so a graph of
        the best grasps alone could miss every connection (a peg whose best grasps are
        at its middle, inserted holding its top; a peg upside down, turned over through
        a placement on its side by two of its few grasps off the middle of a face)."""
        ctx, part = self.ctx, self.part
        all_g = np.arange(len(part.grasps), dtype=np.int64)
        init_pose = ctx.world.part_pose(part.name)
        init = self._usable(init_pose, all_g)
        gc = np.asarray(self.goal.grasps, dtype=np.int64)  # filtered offline for this goal
        gc = gc[reachable(self.goal.pose @ self.hand_in_part[gc], ctx.robot)]
        ends = [set(init.tolist()), set(gc.tolist())]
        self._chain = chain_costs(init, gc, part.placements.grasps, len(part.grasps))
        order = self._by_chain(Layer.INIT, None, prioritise(init, self.quality, ends[1]))
        out = [Circle("init", Layer.INIT, init_pose, order)]
        x0, y0 = init_pose[0, 3], init_pose[1, 3]
        R = ctx.options.rotations
        # the initial xy, then (when the search widens) spots elsewhere on the table
        spots = [("", x0, y0)]
        if ctx.options.spots:
            r = ctx.robot
            shoulder = r.base[:3, :3] @ r.shoulder_in_base + r.base[:3, 3]
            grid = spot_grid(self.table, shoulder, r.reach, np.array([x0, y0]))
            spots += [(f"s{j}", x, y) for j, (x, y) in enumerate(grid[: ctx.options.spots])]
        for p in range(len(part.placements)):
            # Optimistic until evaluated: the grasps that clear the table in this placement
            # (stored; yaw does not change that). Stability on this table and overlaps are
            # checked when the search first reaches the circle.
            cands = prioritise(part.placements.grasps[p], self.quality, ends)
            cands = self._by_chain(Layer.MIDDLE, p, cands)
            for tag, x, y in spots:
                for k in range(R):
                    yaw = 2 * math.pi * k / R
                    pose = translation(x, y, self.table.height) @ rot_z(yaw)
                    pose = pose @ part.placements.part_in_table[p]
                    out.append(Circle(f"{tag}p{p}y{k}", Layer.MIDDLE, pose, cands, p, yaw))
        goal = self._by_chain(Layer.GOAL, None, prioritise(gc, self.quality, ends[0]))
        out.append(Circle("goal", Layer.GOAL, self.goal.pose, goal))
        if self.shared is not None:
            for i, c in enumerate(out):
                old = self.shared.get(c.key)
                if c.layer is not Layer.GOAL and old is not None and old.evaluated:
                    out[i] = old
        return out

    def _by_chain(self, layer: Layer, placement: int | None, order: np.ndarray) -> np.ndarray:
        """``order`` with the grasps on the fewest-regrasp chains through this circle
        first (``chain_costs`` of the last ``circles``; the given order otherwise)."""
        chain = self._chain
        if chain is None or not len(order):
            return order
        from_init, to_goal = chain
        if layer is Layer.INIT:
            return by_chain(order, to_goal)
        if layer is Layer.GOAL:
            return by_chain(order, from_init)
        here = np.asarray(self.part.placements.grasps[placement], dtype=np.int64)
        if not len(here):
            return order
        # taken up here after from_init[g] regrasps, or put down here holding g
        cost = np.minimum(from_init + 1 + to_goal[here].min(), from_init[here].min() + 1 + to_goal)
        return by_chain(order, cost)

    def evaluate(self, graph: RegraspGraph, c: Circle, batch: int = tol.EVAL_BATCH) -> bool:
        """IK (collision-free, hand open, the part in place) and the closing fingers for
        the circle's next grasps, until ``batch`` more are valid (``graph``: the one c is
        in). Returns whether anything was tried."""
        ctx, part = self.ctx, self.part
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
            c.order = self._by_chain(
                c.layer, c.placement, prioritise(cands, self.quality, preferred)
            )
        here = ctx.world.part_pose(part.name)
        ctx.world.set_part_pose(part.name, c.pose)
        seed = next(reversed(c.valid.values())) if c.valid else ctx.start
        target = len(c.valid) + batch
        start = c.cursor
        blocked = np.zeros(0, dtype=bool)  # wrist in the table, for order[start:]
        try:
            while c.cursor < len(c.order) and len(c.valid) < target and not ctx.clock.expired():
                if len(c.valid) >= ctx.options.per_circle or c.tried >= ctx.options.tries:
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
                q = self.grasp_solution(c, g, seed)
                if q is not None:
                    c.valid[g] = q
                    seed = q
        finally:
            ctx.world.set_part_pose(part.name, here)
        capped = len(c.valid) >= ctx.options.per_circle or c.tried >= ctx.options.tries
        c.exhausted = c.cursor >= len(c.order) or capped
        c.capped = c.cursor < len(c.order) and capped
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

    def _no_wrist(self, c: Circle, grasps) -> None:
        """Remember grasps whose wrist would be in the table at circle c: they fail
        wherever the other parts are (see ``PartPlanner.hopeless``)."""
        if self.free is not None and c.layer is not Layer.GOAL:
            known = self.free.setdefault(c.key, {})
            for g in grasps:
                known[int(g)] = WRIST

    def try_untried(self, graph: RegraspGraph, path: list[tuple[str, int]]) -> bool:
        """Try grasps that the evaluated circles on ``path`` (an optimistic one) have not
        tried yet, out of their order: the path's own, then those that could join the
        circle to another (in their order), EVAL_BATCH a circle at most. Grasps whose
        wrist would be in the table count as tried without IK. Returns whether any
        grasp was tried."""
        ctx, any_tried = self.ctx, False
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
                    q = self.grasp_solution(c, g, seed)
                    if q is not None:
                        c.valid[g] = q
            finally:
                ctx.world.set_part_pose(self.part.name, here)
            any_tried = True
            capped = len(c.valid) >= ctx.options.per_circle or c.tried >= ctx.options.tries
            c.capped = c.capped or (capped and bool(c.untried()))
            c.exhausted = c.exhausted or capped
            graph.set_valid(c)
        return any_tried

    def grasp_solution(self, c: Circle, g: int, seed: np.ndarray) -> np.ndarray | None:
        """A collision-free configuration for grasp ``g`` at circle ``c`` with the fingers
        closing freely, or None (the part is at the circle's pose in the world). A failure
        that is not proven (``Failed``) counts in ``c.unproven``.

        With ``free`` (the other parts' attempts share it), the answer without the parts
        in ``movers`` (moved out of the way) is computed once per circle and grasp: a grasp
        that fails then fails with them anywhere (if the failure holds for as many IK
        restarts as asked now: a failure after fewer is solved again); one that works is
        checked where they are now, and solved again only if they are in its way."""
        ctx, f_pre, fg = self.ctx, float(self.f_pre[g]), float(self.finger[g])
        T = c.pose @ self.hand_in_part[g]
        if self.free is None or c.layer is Layer.GOAL:  # the goal differs every attempt
            q, fail = self._solve(T, seed, f_pre, fg)
            c.unproven += fail is not None and not fail.proven
            return q
        cache = self.free.setdefault(c.key, {})
        hit = cache.get(g)
        if hit is None or (isinstance(hit, Failed) and not hit.holds_for(ctx.options.ik_restarts)):
            w = ctx.world
            for name in self.movers:
                w.set_part_pose(name, FAR)
            try:
                q, fail = self._solve(T, seed, f_pre, fg)
                cache[g] = q if q is not None else fail
            finally:
                for name in self.movers:
                    w.set_part_pose(name, self._mover_poses[name])
        hit = cache[g]
        if isinstance(hit, Failed):
            c.unproven += not hit.proven
            return None
        if ctx.world.is_valid(hit, f_pre, 0.0) and self.fingers.closing_free(hit, f_pre, fg):
            return hit
        q, fail = self._solve(T, seed, f_pre, fg)  # the parts that moved are in its way
        c.unproven += fail is not None and not fail.proven
        return q

    def _solve(self, T, seed, f_pre: float, fg: float) -> tuple[np.ndarray | None, Failed | None]:
        """IK at hand pose T (4, 4) with the hand open at f_pre, the fingers closing freely
        to just short of fg: (configuration, None), or (None, how it failed)."""
        ctx = self.ctx
        q, proven = ctx.grasp_ik(T, seed, f_pre)
        if q is None:
            return None, Failed(ctx.options.ik_restarts, proven)
        hit = self.fingers.stroke_collision(q, f_pre, self.fingers.near_contact(fg))
        if hit is None:
            return q, None
        # the fingers hit something: a proof when it is not the arm (the hand pose and
        # the finger value put them there whatever the arm does)
        return None, Failed(ctx.options.ik_restarts, ctx.options.prove and ctx.hand_blocked(q, hit))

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
