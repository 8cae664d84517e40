"""The assembly level: base choices x candidates x goal yaws, with backtracking.

For each stored candidate (base placement, insertion direction), in the stored order,
and each goal yaw (``yaw_order``), the base part is planned from its initial pose to
its goal, then the other part to its retracted pose, inserted along the candidate's
direction, released (``attempt``). Each part is planned on its own dynamic regrasp
graph (``planner.regrasp.part_planner``). The first plan found is returned (or, with ``best``,
the cheapest of all); with none, every candidate tried is reported with the reason it
failed and its cause.

A base that already lies at its goal (``planner.assembly.in_place``: at ``assembly.at`` in a
stable placement, any yaw) is tried first and not moved: the candidates of its placement
at the yaw it lies at (``attempt_in_place``), only the other part planned, or nothing if
that one is assembled on it already. Then the loop above, as if nothing were in place.

A query is three steps (``planner.assembly.entry.plan``): ``planner.query.setup.setup`` (the
robot, the world and the checks of the task), ``search`` here (the candidate loop,
``candidate_loop``) and ``document`` (the plan, by ``planner.assembly.document.write_plan``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import SearchFailure
from graspdb.parts.task import resting_error
from graspdb.store import CandidateRow, CandidateStatus
from planner.assembly.document import write_plan
from planner.assembly.goal_yaws import goal_poses, in_place_goal_poses, yaw_order
from planner.assembly.in_place import assembled_base, in_place_candidates
from planner.assembly.outcome import (
    Attempt,
    Proof,
    SearchResult,
    Stage,
    complete_found,
    stopped,
)
from planner.assembly.ungraspable import ungraspable_parts
from planner.assembly.verify import verified
from planner.assembly.widening import note_tried, untried_first, widened
from planner.plans.plan import PLAN_FORMAT, StepRecorder
from planner.query.context import Context
from planner.query.problem import Problem
from planner.query.setup import reset
from planner.regrasp.part_planner import Cause, Goal, PartFailure, PartPlanner

# -------------------------------------------------------------------- one attempt


def attempt(
    ctx: Context,
    problem: Problem,
    cand: CandidateRow,
    yaw: float,
    label: str,
    base_grasps: np.ndarray | None = None,
) -> Attempt:
    """One (candidate, yaw): plan the base, then the other part. A search failure becomes
    the attempt's outcome; any other error is raised. ``base_grasps``: the base's goal
    grasps to use (default: the candidate's)."""
    task = problem.task
    base_name, other_name = _roles(problem, cand)
    base, other = problem.parts[base_name], problem.parts[other_name]
    reset(ctx, problem)
    t0 = ctx.clock.elapsed()
    out = Attempt(
        label,
        Stage.GOAL,
        "",
        base=base_name,
        placement=cand.placement_idx,
        yaw=yaw,
        direction=cand.direction,
    )
    base_final, other_final, retracted = goal_poses(task, cand, yaw)
    why = resting_error(base.record.vertices, base.record.com, base_final, task.table)
    why = why or ctx.overlap.hits(
        base.pieces, base_final, [(other.name, other.pieces, other.initial)], tol.CONTACT_TOL
    )
    if why:
        out.outcome, out.cause, out.part = f"base goal pose: {why}", Cause.BASE_GOAL, base_name
        out.proof = Proof.LEVEL  # at this yaw
        return out
    rec = StepRecorder(ctx.start.copy(), ctx.f_open)
    planners = [
        PartPlanner(
            ctx,
            base,
            Goal(base_final, cand.base_grasps if base_grasps is None else base_grasps),
            [other],
            task.table,
            shared=ctx.shared_circles.setdefault(base_name, {}),
        ),
        PartPlanner(
            ctx, other, Goal(retracted, cand.other_grasps, other_final), [base], task.table
        ),
    ]
    free = ctx.free_circles.setdefault(other_name, {})
    try:
        if planners[1].hopeless(free, [base_name]):  # known before the base moves
            raise planners[1].hopeless_failure([base_name])
        for k, pp in enumerate(planners):
            if k:  # planned with the base moved: share what it finds with the base away
                pp.share_free(free, [base_name])
            try:
                rec = pp.plan(rec)
            finally:
                pp.keep_evaluated()
                if pp.graph is not None:
                    out.graphs[pp.part.name] = pp.graph.describe(pp.chosen)
    except PartFailure as exc:
        out.stage, out.outcome, out.cause, out.part = Stage.MOTION, str(exc), exc.cause, exc.part
        out.proof = Proof.LEVEL if exc.proven else None
    except SearchFailure as exc:  # a motion outside the graphs' bookkeeping
        out.stage, out.outcome, out.cause = Stage.MOTION, str(exc), Cause.MOTIONS
    out.seconds = ctx.clock.elapsed() - t0
    out.graph_sizes = {k: g["size"] for k, g in out.graphs.items()}
    if out.stage is Stage.MOTION:
        out.graphs = {}
        out.narrower = _wider_base(ctx, planners, out, base_grasps)
        return out
    complete_found(ctx, out, rec, planners)
    out.finals = {base_name: base_final, other_name: other_final}
    out.seconds = ctx.clock.elapsed() - t0
    return out


def _wider_base(
    ctx: Context, planners: list[PartPlanner], out: Attempt, tried: np.ndarray | None
) -> np.ndarray | None:
    """When the other part failed because the base's last release left the hand too
    narrow for it (the hand opens only at releases, and this one could not open further
    where it was: a finger inside a sleeve): the base's goal grasps that open wide enough
    (to try the attempt again with), else None."""
    if tried is not None or out.part != planners[1].part.name:
        return None
    return planners[0].wide_enough(planners[0].goal.grasps, planners[1])


def attempt_widened(ctx: Context, problem: Problem, cand, yaw: float, label: str) -> Attempt:
    """``attempt``, and once more with only the base's goal grasps that leave the hand
    wide enough for the other part, when it failed for that (``_wider_base``)."""
    out = attempt(ctx, problem, cand, yaw, label)
    keep = out.narrower
    if keep is None or ctx.clock.expired():
        return out
    again = attempt(ctx, problem, cand, yaw, label, base_grasps=keep)
    again.seconds += out.seconds
    return again if again.found or again.proof is not None else out


def attempt_in_place(
    ctx: Context, problem: Problem, cand: CandidateRow, yaw: float, label: str
) -> Attempt:
    """One candidate whose base already lies at its goal at ``yaw`` (planner.assembly.in_place):
    the base does not move (no grasp, no steps; its final is its initial pose), the other
    part is planned to it."""
    task = problem.task
    base_name, other_name = _roles(problem, cand)
    base, other = problem.parts[base_name], problem.parts[other_name]
    reset(ctx, problem)
    t0 = ctx.clock.elapsed()
    out = Attempt(
        label, Stage.GOAL, "", base=base_name, placement=cand.placement_idx, yaw=yaw,
        direction=cand.direction,
    )  # fmt: skip
    base_final, other_final, retracted = in_place_goal_poses(task, cand, base.initial)
    rec = StepRecorder(ctx.start.copy(), ctx.f_open)
    pp = PartPlanner(
        ctx, other, Goal(retracted, cand.other_grasps, other_final), [base], task.table
    )
    free = ctx.free_circles.setdefault(other_name, {})
    pp.share_free(free, [base_name])  # the base is where it lies: one of "anywhere"
    try:
        rec = pp.plan(rec)
    except PartFailure as exc:
        out.stage, out.outcome, out.cause, out.part = Stage.MOTION, str(exc), exc.cause, exc.part
    except SearchFailure as exc:
        out.stage, out.outcome, out.cause = Stage.MOTION, str(exc), Cause.MOTIONS
    finally:
        pp.keep_evaluated()
        if pp.graph is not None:
            out.graphs[other_name] = pp.graph.describe(pp.chosen)
    out.graph_sizes = {k: g["size"] for k, g in out.graphs.items()}
    if out.stage is Stage.MOTION:
        out.graphs = {}
        out.seconds = ctx.clock.elapsed() - t0
        return out
    complete_found(ctx, out, rec, [pp])
    out.finals = {base_name: base_final, other_name: other_final}
    out.seconds = ctx.clock.elapsed() - t0
    return out


def in_place_attempts(
    ctx: Context, problem: Problem, stuck: list[Attempt]
) -> tuple[list[Attempt], int]:
    """The candidates whose base lies in place, tried first (``attempt_in_place``) until
    one is found (all with ``best``); with ``stuck`` (parts no grasp lifts where they
    lie), only those that never grasp a stuck part. Returns the attempts and how many
    (candidate, yaw) were tried."""
    stuck_names = {a.part for a in stuck}
    out: list[Attempt] = []
    for idx, cand, yaw in in_place_candidates(problem):
        if ctx.clock.expired() or (not ctx.options.best and any(a.found for a in out)):
            break
        if _roles(problem, cand)[1] in stuck_names:
            continue
        label = f"{_label(problem, cand, idx, yaw)} (base in place)"
        found = attempt_in_place(ctx, problem, cand, yaw, label)
        out.append(verified(ctx, found, lambda r: document(ctx, problem, r)))
    return out, len(out)


def already_assembled(ctx: Context, problem: Problem) -> Attempt | None:
    """The found attempt in which nothing moves, when the parts already lie assembled
    with the base at ``assembly.at`` (``planner.assembly.in_place.assembled_base``), else None.
    Its one step is a move that stays where the arm is: check-plan wants a found plan's
    steps non-empty."""
    base_name = assembled_base(problem)
    if base_name is None:
        return None
    other_name = next(n for n in problem.names if n != base_name)
    T = problem.parts[base_name].initial
    out = Attempt(
        f"base {base_name} at assembly.at with {other_name} assembled on it: nothing moves",
        Stage.DONE, "found", base=base_name, yaw=math.atan2(T[1, 0], T[0, 0]),
    )  # fmt: skip
    out.steps = [StepRecorder(ctx.start.copy(), ctx.f_open).still()]
    out.cost = (0.0, 0.0)
    out.finals = {n: problem.parts[n].initial.copy() for n in problem.names}
    return out


def in_place_names(problem: Problem, best: Attempt) -> list[str]:
    """The parts a found plan leaves where they lie (it never grasps them)."""
    moved = {s["part"] for s in best.steps if s["type"] == "grasp"}
    return [n for n in problem.names if n not in moved]


def _roles(problem: Problem, cand: CandidateRow) -> tuple[str, str]:
    a, b = problem.names
    return (a, b) if cand.base == "A" else (b, a)


def _label(problem: Problem, cand: CandidateRow, idx: int, yaw: float | None) -> str:
    base = _roles(problem, cand)[0]
    d = np.round(cand.direction, 2).tolist()
    yaw_s = "" if yaw is None else f" yaw {math.degrees(yaw):.0f}"
    return f"candidate {idx}: base {base} placement {cand.placement_idx}{yaw_s} insert {d}"


# -------------------------------------------------------------------- the loop


def candidate_loop(
    candidates: Iterable[tuple[int, CandidateRow]],
    yaws_for: Callable[[int, CandidateRow], tuple[list[float], object]],
    try_one: Callable[[int, CandidateRow, float], Attempt],
    *,
    best: bool,
    expired: Callable[[], bool],
    max_attempts: int | None = None,
    rejected: Callable[[int, CandidateRow, object], Attempt],
) -> list[Attempt]:
    """Backtracking over candidates and their goal yaws, in order.

    Stops at the first plan found (or, with ``best``, tries everything), when
    ``expired()``, or after ``max_attempts`` (candidate, yaw) attempts. A candidate
    with no yaw left becomes ``rejected(idx, cand, why)`` (``why``: what ``yaws_for`` said).
    """
    out: list[Attempt] = []
    n = 0
    for idx, cand in candidates:
        if expired() or (not best and any(a.found for a in out)):
            break
        yaws, why = yaws_for(idx, cand)
        if not yaws:
            out.append(rejected(idx, cand, why))
            continue
        for yaw in yaws:
            if expired() or (not best and any(a.found for a in out)):
                break
            if max_attempts is not None and n >= max_attempts:
                return out
            n += 1
            out.append(try_one(idx, cand, yaw))
    return out


def search(ctx: Context, problem: Problem) -> SearchResult:
    """``search_level`` at each widening level until a plan is found or "no plan" is
    shown (planner.assembly.widening)."""
    return widened(ctx, lambda c: search_level(c, problem))


def search_level(ctx: Context, problem: Problem) -> SearchResult:
    """Every stored candidate in order (the rejected ones reported as they were stored),
    after the check that every part can be grasped where it lies."""
    t_setup = ctx.clock.elapsed()
    attempts = [
        Attempt(_label(problem, c, i, None), Stage.OFFLINE, c.reason, Cause.OFFLINE,
                proof=Proof.MODEL)
        for i, c in enumerate(problem.candidates)
        if c.status is not CandidateStatus.OK
    ]  # fmt: skip
    done = already_assembled(ctx, problem)
    if done is not None:
        return SearchResult(attempts + [done], None, t_setup)
    stuck = ungraspable_parts(ctx, problem)
    placed, n_placed = in_place_attempts(ctx, problem, stuck)
    attempts += placed
    if stuck:
        # stuck parts are a proof only if the starts that leave them in place all ran:
        # the clock can run out before the first one is tried (then nothing is shown)
        return SearchResult(attempts + stuck, stopped(ctx, attempts), t_setup)
    if any(a.found for a in attempts) and not ctx.options.best:
        return SearchResult(attempts, None, t_setup)

    def yaws_for(idx, cand):
        base, other = (problem.parts[n] for n in _roles(problem, cand))
        yaws, why = yaw_order(ctx, problem.task, cand, base, other)
        return untried_first(ctx, ("candidate", idx), yaws), why

    def try_one(idx, cand, yaw):
        out = verified(
            ctx,
            attempt_widened(ctx, problem, cand, yaw, _label(problem, cand, idx, yaw)),
            lambda r: document(ctx, problem, r),
        )
        if not out.found:
            note_tried(ctx, ("candidate", idx), yaw)
        return out

    def rejected(idx, cand, why):
        part, text = why
        return Attempt(
            _label(problem, cand, idx, None),
            Stage.GOAL,
            f"{part}: {Cause.NO_GRASP_GOAL}: {text}",
            Cause.NO_GRASP_GOAL,
            part=part,
            base=_roles(problem, cand)[0],
            placement=cand.placement_idx,
            direction=cand.direction,
            proof=Proof.LEVEL,  # a reach bound at each of the level's goal yaws
        )

    accepted = [(i, c) for i, c in enumerate(problem.candidates) if c.status is CandidateStatus.OK]
    m = ctx.options.max_candidates
    attempts += candidate_loop(
        accepted,
        yaws_for,
        try_one,
        best=ctx.options.best,
        expired=ctx.clock.expired,
        max_attempts=None if m is None else max(0, m - n_placed),
        rejected=rejected,
    )
    return SearchResult(attempts, stopped(ctx, attempts), t_setup, cut=_cut(ctx, attempts))


def _cut(ctx: Context, attempts: list[Attempt]) -> str | None:
    """Whether Options.max_candidates stopped the search before a plan was found."""
    m = ctx.options.max_candidates
    online = sum(a.yaw is not None for a in attempts)
    if m is None or online < m or any(a.found for a in attempts):
        return None
    return f"max_candidates = {m} attempts reached"


# -------------------------------------------------------------------- the document


def document(ctx: Context, problem: Problem, result: SearchResult) -> dict:
    """The ``graspdb-plan/1`` plan (found or infeasible) with the search's account."""

    def chosen(best: Attempt) -> dict:
        out = dict(
            label=best.label,
            placement=best.placement,
            yaw_deg=round(math.degrees(best.yaw), 1),
            direction=None if best.direction is None else np.round(best.direction, 3).tolist(),
        )
        kept = in_place_names(problem, best)
        if kept:
            out["in_place"] = kept
        return dict(chosen=out)

    return write_plan(ctx, problem, result, plan_format=PLAN_FORMAT, chosen=chosen)


__all__ = ["Attempt", "Stage", "candidate_loop", "document", "search"]
