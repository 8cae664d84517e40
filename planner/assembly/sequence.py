"""The assembly level for assemblies of two or more parts (``graspdb-task/2``).

The stored disassembly graph (graspdb.sequences.disassembly) gives, per stance of the assembly on
the table, the sub-assemblies from which removals lead down to a base, and for each
removal its directions and the grasps valid at both ends. A sequence is a path in it,
reversed: put the base down, then add one part at a time. The search:

- stances in the stored order, then the bases of each (a part that rests on the table
  alone), then goal yaws (``yaw_order``: a yaw where some part has no stored grasp within
  the arm's reach at its goal is left out; the others are ranked by a quick IK probe);
- then depth first over the parts' order: from the placed set P, the next part p is one
  whose removal from P + p is accepted and leads to a complete node, best scored first;
  each part is planned by its own dynamic regrasp graph (``PartPlanner``: pick, any
  regrasps, the move to its retracted pose, the insertion along the stored direction,
  the release) with every other part where it is now as an obstacle;
- a part that cannot be planned from P is not tried from P again (for this stance,
  base and yaw), and a placed set from which nothing completes the assembly is not
  entered again: the search backtracks over sequences, directions, yaws, bases and
  stances until a plan is found, the time runs out, or every option has failed.

The widening levels (``planner.assembly.widening``) but the last end after a number of
part plans (``level_budget``: SEQUENCE_LEVEL_PLANS per part), not after a share of the
time: a long sequence that goes well at level 0 on a loaded machine is not cut and
started again wider, so the answer is the machine's only when the query's time limit
itself is reached.

Before all that, a base that already lies at its goal (``planner.assembly.in_place``) stays where
it is, and so do the parts already assembled on it: the search starts from their
sub-assembly (``Build.run_in_place``), then goes on as above if that finds nothing.

Gravity holds by construction: every sub-assembly on the path stands (the graph's nodes
are checked for it), parts are only ever picked from the table, and each part goes
straight from the hand to its final pose. The parts are handled in the graph's canonical
order (geometry, then assembled pose), so the order of the task's parts changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import SearchFailure
from graspdb.parts.task import resting_error
from graspdb.sequences.standing import members
from graspdb.store import CandidateStatus
from graspdb.transforms import rot_z, translation
from planner.assembly.in_place import Start, in_place_starts
from planner.assembly.outcome import (
    Attempt,
    Proof,
    SearchResult,
    Stage,
    complete_found,
    stopped,
)
from planner.assembly.screw_steps import ScrewReport, screw_part
from planner.assembly.sequence_plan import document
from planner.assembly.ungraspable import ungraspable_parts
from planner.assembly.verify import verified
from planner.assembly.widening import note_tried, untried_first, widened
from planner.plans.plan import StepRecorder
from planner.query.context import Context
from planner.query.sequence_problem import SequenceProblem
from planner.query.setup import reset
from planner.regrasp.graph import reachable
from planner.regrasp.part_planner import Cause, Goal, PartFailure, PartPlanner

OK = CandidateStatus.OK


class SequenceCause(StrEnum):
    """Why an assembly (or one way of building it) has no plan, besides a part's own."""

    NO_STANCE = "the assembly does not stand on the table in this stance"
    NO_SEQUENCE = "no disassembly sequence in this stance"
    GOAL_OVERLAP = "its goal overlaps something that is in the way"
    GRAPH_CUT = "the stored disassembly graph was cut short by its build budget"
    SCREW = "a threaded part could not be turned in along its helix"


@dataclass
class SequenceAttempt(Attempt):
    """A found plan: also its sequence (task names, in order), its stance and each
    inserted part's retraction direction (unit, world)."""

    sequence: list[str] = field(default_factory=list)
    stance: int | None = None
    directions: dict = field(default_factory=dict)
    in_place: list[str] = field(default_factory=list)  # parts that never move
    screws: dict = field(default_factory=dict)  # threaded part -> its ScrewReport's dict


# -------------------------------------------------------------------- the search


def stance_label(problem: SequenceProblem, stance) -> str:
    up = np.round(stance.frame[2, :3], 2).tolist()
    return f"stance {stance.idx} (the assembly frame's {up} up)"


def base_frame(problem: SequenceProblem, stance, base: int, yaw: float) -> np.ndarray:
    """(4, 4) the assembly frame in the world with ``base`` at ``at``, turned by ``yaw``."""
    A = stance.frame
    xy = (A @ problem.poses[base])[:2, 3]
    shift = translation(-xy[0], -xy[1], 0.0)
    task = problem.task
    return translation(task.at[0], task.at[1], task.table.height) @ rot_z(yaw) @ shift @ A


def yaw_order(
    ctx: Context, problem: SequenceProblem, stance, base: int, placement: int
) -> tuple[list[float], str | None]:
    """The goal yaws to try, most promising first, and when none is left why. A yaw is
    left out only when some part has no stored grasp at its goal within the arm's reach
    (or its goal overlaps an obstacle); the others are ranked by how many of each part's
    best YAW_PROBES goal grasps one local IK from the start reaches (the worst part)."""
    n = ctx.options.goal_yaws
    ranked, why = [], ""
    for k in range(n):
        yaw = 2 * math.pi * k / n
        F = base_frame(problem, stance, base, yaw)
        scores = []
        for i, name in enumerate(problem.order):
            part = problem.parts[name]
            pose = F @ problem.poses[i]
            if i == base:
                g = np.asarray(part.placements.grasps[placement], dtype=np.int64)
            else:
                g = problem.graph.grasps.get((stance.idx, i), np.zeros(0, np.int64))
            hit = ctx.overlap.hits(part.pieces, pose, [], tol.CONTACT_TOL)
            if hit:
                why = f"{name}'s goal {hit}"
                break
            g = g[reachable(pose @ part.grasps.hand_in_part[g], ctx.robot)]
            if not len(g):
                why = f"{name}: no stored grasp at its goal is within the arm's reach"
                break
            g = g[np.argsort(-part.grasps.quality[g], kind="stable")][: tol.YAW_PROBES]
            H = pose @ part.grasps.hand_in_part[g]
            scores.append(sum(ctx.ik.local(T, ctx.start)[1] for T in H))
        else:
            ranked.append((-min(scores), k, yaw))
    ranked.sort()
    return [y for _, _, y in ranked], (None if ranked else f"at every one of {n} yaws: {why}")


class Build:
    """One (stance, base, yaw): the depth-first search over the order of the parts."""

    def __init__(
        self, ctx, problem: SequenceProblem, stance, base: int, placement: int, yaw, tries=None
    ):
        self.ctx, self.problem, self.stance = ctx, problem, stance
        self.tries = tries if tries is not None else [0]  # part plans tried, in the level
        self.budget = level_budget(ctx, problem)
        self.base, self.placement, self.yaw = base, placement, yaw
        self.F = base_frame(problem, stance, base, yaw)
        self.finals = [self.F @ T for T in problem.poses]
        self.head = f"{stance_label(problem, stance)}, base {problem.order[base]}"
        self.head += f", yaw {math.degrees(yaw):.0f}"
        self.attempts: list[Attempt] = []
        self.failed: set[tuple[int, int]] = set()
        self.dead: set[int] = set()
        self.chain: list[tuple[str, PartPlanner, np.ndarray | None]] = []
        self.screwed: dict[str, ScrewReport] = {}  # threaded parts turned in (issue 26)

    def _attempt(self, name: str, placed: int, outcome: str, cause, stage=Stage.MOTION):
        after = ", ".join(self.problem.order[i] for i in members(placed)) or "nothing"
        a = Attempt(
            f"{self.head}: {name} after {after}",
            stage,
            outcome,
            cause,
            part=name,
            base=self.problem.order[self.base],
            placement=self.placement,
            yaw=self.yaw,
        )
        self.attempts.append(a)
        return a

    def _plan(self, i: int, goal: Goal, placed: int, rec: StepRecorder, shared=None):
        """Plan part i to its goal from the world as it is; the extended recorder, or None
        (the failure recorded)."""
        ctx, problem = self.ctx, self.problem
        name = problem.order[i]
        part = problem.parts[name]
        others = [p for n, p in problem.parts.items() if n != name]
        pp = PartPlanner(ctx, part, goal, others, problem.task.table, shared=shared)
        if shared is None:  # not the base: the world differs from attempt to attempt
            pp.share_free(ctx.free_circles.setdefault(name, {}), [o.name for o in others])
        self.tries[0] += 1
        try:
            out = pp.plan(rec)
        except PartFailure as exc:
            a = self._attempt(name, placed, str(exc), exc.cause)
            a.proof = Proof.LEVEL if exc.proven else None
            return None
        except SearchFailure as exc:
            self._attempt(name, placed, str(exc), Cause.MOTIONS)
            return None
        finally:
            pp.keep_evaluated()
        self.chain.append((name, pp, goal.insert_to))
        return out

    def run(self) -> StepRecorder | None:
        """The plan's steps for this stance, base and yaw, or None."""
        ctx, problem = self.ctx, self.problem
        reset(self.ctx, self.problem)
        b = self.base
        name = problem.order[b]
        part = problem.parts[name]
        final = self.finals[b]
        why = resting_error(part.record.vertices, part.record.com, final, problem.task.table)
        others = [(n, p.pieces, p.initial) for n, p in problem.parts.items() if n != name]
        why = why or ctx.overlap.hits(part.pieces, final, others, tol.CONTACT_TOL)
        if why:
            a = self._attempt(name, 0, f"base goal pose: {why}", Cause.BASE_GOAL, Stage.GOAL)
            a.proof = Proof.LEVEL  # at this yaw
            return None
        grasps = np.asarray(part.placements.grasps[self.placement], dtype=np.int64)
        rec = StepRecorder(ctx.start.copy(), ctx.f_open)
        shared = ctx.shared_circles.setdefault(name, {})
        rec = self._plan(b, Goal(final, grasps), 0, rec, shared=shared)
        if rec is None:
            return None
        return self._next(1 << b, rec)

    def run_in_place(self, start: Start) -> StepRecorder | None:
        """The plan's steps when the parts in ``start.placed`` (the base's included) lie in
        place already (``planner.assembly.in_place``): they stay where they are, the sequence
        goes on from their sub-assembly; or None."""
        self.F = start.F
        self.finals = [
            self.problem.parts[n].initial.copy() if start.placed >> i & 1 else self.F @ T
            for i, (n, T) in enumerate(zip(self.problem.order, self.problem.poses, strict=True))
        ]
        self.head += f" (in place: {', '.join(start.in_place(self.problem))})"
        reset(self.ctx, self.problem)
        return self._next(start.placed, StepRecorder(self.ctx.start.copy(), self.ctx.f_open))

    def _expired(self) -> bool:
        return self.ctx.clock.expired() or capped(self.ctx, self.tries, self.budget)

    def _next(self, placed: int, rec: StepRecorder) -> StepRecorder | None:
        problem, g = self.problem, self.problem.graph
        if placed == g.full:
            return rec
        for e in g.next_parts(self.stance.idx, placed):
            i = e.part
            more = placed | 1 << i
            if more in self.dead or (placed, i) in self.failed:
                continue
            if self._expired():
                return None
            name = problem.order[i]
            hit = self._in_the_way(i, placed)
            if hit:
                self.failed.add((placed, i))
                a = self._attempt(name, placed, f"{name}'s goal {hit}",
                                  SequenceCause.GOAL_OVERLAP, Stage.GOAL)  # fmt: skip
                a.proof = Proof.LEVEL  # a part that lies where it must go, at this yaw
                continue
            out = None
            if e.kind == "screw":  # issue 26: to its thread's start, then turned in
                out, report = screw_part(self, i, e, placed, rec)
                if out is None:
                    self._attempt(name, placed, report, SequenceCause.SCREW)
                else:
                    self.screwed[name] = report
            for r in e.removals if e.kind != "screw" else ():
                final = self.finals[i]
                d = self.F[:3, :3] @ r.direction
                retracted = final.copy()
                retracted[:3, 3] += r.retract_distance * d
                out = self._plan(i, Goal(retracted, r.grasps, final), placed, rec)
                if out is not None or self._expired():
                    break
            if out is None:
                self.failed.add((placed, i))
                continue
            done = self._next(more, out)
            if done is not None:
                return done
            self.chain.pop()
            self.screwed.pop(name, None)
            self.ctx.world.set_part_pose(name, problem.parts[name].initial)
        self.dead.add(placed)
        return None

    def _in_the_way(self, i: int, placed: int) -> str | None:
        """Whether part i's goal overlaps a part that has not been placed (it lies where
        the part must go)."""
        problem = self.problem
        others = [
            (n, problem.parts[n].pieces, problem.parts[n].initial)
            for j, n in enumerate(problem.order)
            if j != i and not placed >> j & 1
        ]
        name = problem.order[i]
        return self.ctx.overlap.hits(problem.parts[name].pieces, self.finals[i], others,
                                     tol.CONTACT_TOL)  # fmt: skip


def offline_attempts(problem: SequenceProblem) -> list[Attempt]:
    """What the build found that no plan can get past: stances in which the assembly
    does not stand, and in the usable ones, when no sequence exists, every removal that
    was refused from a sub-assembly no accepted removal leads on from (its reason says
    which part, blocked by which, in which directions, or what would fall)."""
    g, rows = problem.graph, problem.graph.rows
    out = []
    for st in rows.stances:
        label = stance_label(problem, st)
        if st.status is not OK:
            out.append(Attempt(label, Stage.OFFLINE, problem.label(st.reason),
                               SequenceCause.NO_STANCE, proof=Proof.MODEL))  # fmt: skip
            continue
        if not st.searched:
            continue
        if g.usable(st):
            continue
        dead = {
            (n.stance, n.mask)
            for n in rows.nodes
            if n.stance == st.idx and n.expanded and not n.complete
        }
        for e in rows.edges:
            if e.status is OK or (e.stance, e.parent) not in dead:
                continue
            who = ", ".join(problem.order[i] for i in members(e.parent))
            out.append(
                Attempt(f"{label}: from {who}", Stage.OFFLINE, problem.label(e.reason),
                        SequenceCause.NO_SEQUENCE, part=problem.order[e.part],
                        proof=Proof.MODEL)
            )  # fmt: skip
    cut = graph_cut(problem)
    if cut:  # what the build did not search: nothing it left out is shown impossible
        out.append(Attempt("disassembly graph", Stage.OFFLINE, cut, SequenceCause.GRAPH_CUT))
    return out


def graph_cut(problem: SequenceProblem) -> str | None:
    """What the stored disassembly graph's build budgets left out (None: nothing): usable
    stances left unsearched (DISASSEMBLY_MAX_STANCES, DISASSEMBLY_MAX_CHECKS), searches
    stopped with nodes left to expand (DISASSEMBLY_NODES_PER_PART, _MAX_CHECKS)."""
    rows = problem.graph.rows
    unsearched = [st.idx for st in rows.stances if st.status is OK and not st.searched]
    truncated = [d.get("stance") for d in rows.stats.get("stances", []) if d.get("truncated")]
    bits = []
    if unsearched:
        bits.append(f"stances {unsearched} were not searched")
    if truncated:
        bits.append(f"the search of stances {truncated} stopped at its budget")
    return "; ".join(bits) or None


def search(ctx: Context, problem: SequenceProblem) -> SearchResult:
    """``search_level`` at each widening level until a plan is found or "no plan" is
    shown (planner.assembly.widening), each level but the last up to its budget of part
    plans (``level_budget``)."""
    return widened(ctx, lambda c: search_level(c, problem), by_count=True)


def level_budget(ctx: Context, problem: SequenceProblem) -> int | None:
    """The part plans the query's widening level may try: SEQUENCE_LEVEL_PLANS[level] per
    part; None at the last level (and without widening), which runs to the time limit."""
    level = ctx.options.level
    if not ctx.options.widen or level >= len(tol.SEQUENCE_LEVEL_PLANS):
        return None
    return tol.SEQUENCE_LEVEL_PLANS[level] * len(problem.order)


def capped(ctx: Context, tries: list[int], budget: int | None) -> bool:
    """Whether the part plans tried reach Options.max_candidates or the level's budget."""
    m = ctx.options.max_candidates
    return (m is not None and tries[0] >= m) or (budget is not None and tries[0] >= budget)


def _stopped(ctx, attempts: list[Attempt], tries: list[int], budget: int | None) -> str | None:
    """Why the level stopped without a plan: the time limit, or its budget of part plans
    (then ``widened`` widens)."""
    why = stopped(ctx, attempts)
    if why is None and budget is not None and tries[0] >= budget:
        if not any(a.found for a in attempts):
            why = f"the level's budget of {budget} part plans was reached"
    return why


def search_level(ctx: Context, problem: SequenceProblem) -> SearchResult:
    """Stances x bases x yaws x orders (module doc); the attempts with their reasons."""
    t_setup = ctx.clock.elapsed()
    attempts = offline_attempts(problem)
    stuck = ungraspable_parts(ctx, problem)
    best = ctx.options.best
    tries = [0]  # part plans tried (Options.max_candidates and the level's budget cap them)
    budget = level_budget(ctx, problem)
    placed = _in_place(ctx, problem, stuck, tries)
    attempts += placed
    if stuck:
        # stuck parts are a proof only if the starts that leave them in place all ran:
        # the clock can run out before the first one is tried (then nothing is shown)
        return SearchResult(attempts + stuck, _stopped(ctx, attempts, tries, budget), t_setup)
    if not best and any(a.found for a in attempts):
        return SearchResult(attempts, None, t_setup)
    for st in problem.graph.rows.stances:
        if st.status is not OK or not problem.graph.usable(st):
            continue
        for b, k in problem.graph.bases(st):
            if ctx.clock.expired() or (not best and any(a.found for a in attempts)):
                break
            if capped(ctx, tries, budget):
                break
            yaws, why = yaw_order(ctx, problem, st, b, k)
            yaws = untried_first(ctx, ("stance", st.idx, b, k), yaws)
            if not yaws:
                name = problem.order[b]
                attempts.append(
                    Attempt(f"{stance_label(problem, st)}, base {name}", Stage.GOAL, why,
                            Cause.NO_GRASP_GOAL, base=name, placement=k, proof=Proof.LEVEL)
                )  # fmt: skip
            for yaw in yaws:
                if ctx.clock.expired() or (not best and any(a.found for a in attempts)):
                    break
                if capped(ctx, tries, budget):
                    break
                out = _one(ctx, problem, st, b, k, yaw, tries)
                if not any(a.found for a in out):
                    note_tried(ctx, ("stance", st.idx, b, k), yaw)
                attempts.extend(out)
    stop = _stopped(ctx, attempts, tries, budget)
    return SearchResult(attempts, stop, t_setup, cut=_cut(ctx, attempts, tries))


def _cut(ctx, attempts: list[Attempt], tries) -> str | None:
    """Whether Options.max_candidates stopped the search before a plan was found."""
    m = ctx.options.max_candidates
    if m is not None and tries[0] >= m and not any(a.found for a in attempts):
        return f"max_candidates = {m} part plans reached"
    return None


def _in_place(ctx, problem, stuck: list[Attempt], tries) -> list[Attempt]:
    """The starts with the base in place (``planner.assembly.in_place.in_place_starts``), tried
    before anything else until one is found (all with ``best``); with ``stuck`` (parts
    no grasp lifts where they lie), only those in which the stuck parts stay."""
    stuck_names = {a.part for a in stuck}
    out: list[Attempt] = []
    for start in in_place_starts(problem):
        if ctx.clock.expired() or (not ctx.options.best and any(a.found for a in out)):
            break
        if capped(ctx, tries, level_budget(ctx, problem)):
            break
        if stuck_names <= set(start.in_place(problem)):
            out.extend(
                _one(ctx, problem, start.stance, start.base, start.placement, start.yaw, tries,
                     start)
            )  # fmt: skip
    return out


def _one(ctx, problem, stance, base, placement, yaw, tries, start=None) -> list[Attempt]:
    """One (stance, base, yaw): its failed attempts, and the plan if one was found;
    from ``start`` (a ``planner.assembly.in_place.Start``) when parts lie in place."""
    run = Build(ctx, problem, stance, base, placement, yaw, tries)
    t0 = ctx.clock.elapsed()
    rec = run.run() if start is None else run.run_in_place(start)
    out = list(run.attempts)
    if rec is None:
        return out
    order = [n for n, _, _ in run.chain]
    a = SequenceAttempt(
        f"{run.head}: {', '.join(order)}",
        Stage.DONE,
        "found",
        base=problem.order[base],
        placement=placement,
        yaw=yaw,
        sequence=order,
        stance=stance.idx,
    )
    complete_found(ctx, a, rec, [pp for _, pp, _ in run.chain])
    a.in_place = [] if start is None else start.in_place(problem)
    a.screws = {n: rep.as_dict() for n, rep in run.screwed.items()}
    a.graphs = {n: pp.graph.describe(pp.chosen) for n, pp, _ in run.chain}
    a.graph_sizes = {n: g["size"] for n, g in a.graphs.items()}
    a.finals = {n: run.finals[i] for i, n in enumerate(problem.order)}
    a.seconds = ctx.clock.elapsed() - t0
    for n, pp, ins in run.chain:
        if ins is not None:
            d = pp.goal.pose[:3, 3] - ins[:3, 3]
            a.directions[n] = np.round(d / np.linalg.norm(d), 3).tolist()
    out.append(verified(ctx, a, lambda r: document(ctx, problem, r)))
    return out
