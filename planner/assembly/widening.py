"""The search widens before it answers "not found", and says whether "no plan" is shown.

A search (either format's) runs at widening levels (``level_options``): level 0 is the
options as given (the caps of graspdb/tolerances.py: the paper's tasks are planned as
fast as ever and get the same plans); each next level doubles the grasps and IK tries
kept per circle and the goal yaws, grows the IK restarts, proves its IK failures where it
can (``Context.grasp_ik``) and adds intermediate placements at spots elsewhere on the
reachable table; the last level has no per-circle cap, twice the middle layer's yaws
and IK_RESTARTS_MAX restarts. ``widened`` runs them in turn, with fresh circles (a
level's circles differ), until a plan is found, "no plan" is shown, the time limit is
reached, or the levels are done. A level tries the goal yaws the levels before it did
not try first (``untried_first``). Each level but the last runs on its share of the time
left (``tol.WIDEN_LEVEL_SHARE``): a level whose candidates all fail slowly does not
spend the whole limit before the wider ones run. With ``by_count`` (the N-part search)
the levels run on the query's clock and ``once`` ends a level by a count of its own
work (``tol.SEQUENCE_LEVEL_PLANS``), setting ``stopped``: the same on every machine.

Complete ("no plan" holds over the stored model: every stored grasp and placement,
the last level's yaw grid) means every failed attempt carries a proof (``Proof``):
``MODEL`` (the build rejected it, no grasp can lift a part where it lies) at any level,
``LEVEL`` (a reach bound at its goal yaws, a regrasp graph with no path and no cap or
unproven failure in it) at the last level; and no limit cut the search.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from graspdb import tolerances as tol
from planner.assembly.outcome import Proof, SearchResult
from planner.query.context import Clock, Context, Options
from planner.regrasp.part_planner import Cause


def level_options(base: Options, level: int) -> Options:
    """The options of widening ``level`` (0: ``base`` itself)."""
    if level == 0:
        return base
    last = level == tol.WIDEN_LEVELS - 1
    grow = 1 << level
    return dataclasses.replace(
        base,
        per_circle=tol.UNCAPPED if last else base.per_circle * grow,
        tries_per_circle=tol.UNCAPPED if last else base.tries * grow,
        goal_yaws=base.goal_yaws * grow,
        rotations=base.rotations * (2 if last else 1),
        ik_restarts=max(base.ik_restarts, tol.WIDEN_IK_RESTARTS[level]),
        spots=tol.WIDEN_SPOTS[level],
        prove=True,
        level=level,
    )


def describe(o: Options) -> dict:
    """A level's caps, for the plan's ``search.widening``."""

    def cap(n: int) -> int | None:
        return None if n >= tol.UNCAPPED else n

    return dict(
        level=o.level,
        grasps_per_circle=cap(o.per_circle),
        ik_tries_per_circle=cap(o.tries),
        goal_yaws=o.goal_yaws,
        rotations=o.rotations,
        ik_restarts=o.ik_restarts,
        spots=o.spots,
    )


def _caps_text(o: Options) -> str:
    d = describe(o)
    grasps = (
        "every grasp"
        if d["grasps_per_circle"] is None
        else (f"{d['grasps_per_circle']} grasps and {d['ik_tries_per_circle']} IK tries")
    )
    return (
        f"widening level {o.level} of {tol.WIDEN_LEVELS - 1}: {grasps} per circle, "
        f"{o.goal_yaws} goal yaws, {o.rotations} placement yaws, {o.ik_restarts} IK "
        f"restarts, {1 + o.spots} xy spots for placements"
    )


def complete(result: SearchResult, last: bool) -> bool:
    """Whether the failed attempts show that no plan exists (module doc)."""
    if result.stopped or result.cut or result.best is not None:
        return False
    ok = (Proof.MODEL, Proof.LEVEL) if last else (Proof.MODEL,)
    return all(a.proof in ok for a in result.attempts if not a.found)


def widened(
    ctx: Context, once: Callable[[Context], SearchResult], by_count: bool = False
) -> SearchResult:
    """Run ``once`` (one search at ``ctx.options``) level after level (module doc); the
    last result, with ``complete``, the levels run and, when not complete, what cut it.
    by_count : the levels are not given time shares; ``once`` stops a level itself."""
    base, clock = ctx.options, ctx.clock
    n = tol.WIDEN_LEVELS if base.widen else 1
    runs = []
    try:
        for level in range(n):
            ctx.options = level_options(base, level)
            if level:  # a level's circles differ (yaws, spots, caps): evaluate them anew
                ctx.shared_circles, ctx.free_circles = {}, {}
            t0 = ctx.clock.elapsed()
            last = level == n - 1
            ctx.clock = clock if last or by_count else _level_clock(clock, level)
            try:
                result = once(ctx)
            finally:
                ctx.clock = clock
            result.complete = complete(result, last and base.widen)
            # the level's share ran out, not the query's time: widen (not a proof)
            spent = result.stopped is not None and not last and not clock.expired()
            if spent:
                result.stopped = None
            outcome = (
                "found"
                if result.best is not None
                else ("shown" if result.complete else "not found")
            )
            share = "budget of part plans" if by_count else "time share"
            outcome += f" (the level's {share} ran out)" if spent else ""
            runs.append(
                dict(describe(ctx.options), outcome=outcome,
                     attempts=len(result.attempts),
                     seconds=round(ctx.clock.elapsed() - t0, 3))
            )  # fmt: skip
            if result.best is not None or result.complete or result.stopped or result.cut:
                break
        if result.best is None and not result.complete:
            result.limits = _limits(ctx, result, base.widen)
    finally:
        ctx.options = base
    result.widening = runs if base.widen else []
    return result


def untried_first(ctx: Context, key, yaws: list[float]) -> list[float]:
    """``yaws`` (ranked) with those an earlier level tried for ``key`` (a candidate, a
    stance and base) without a plan moved to the end, in their order: a yaw whose
    motions failed slowly at one level (every goal grasp's retreat through a
    singularity) does not take the next level's share before its new yaws are tried."""
    done = [y for y in yaws if (key, round(y, 9)) in ctx.tried_yaws]
    return [y for y in yaws if (key, round(y, 9)) not in ctx.tried_yaws] + done


def note_tried(ctx: Context, key, yaw: float) -> None:
    """Remember that ``key`` was tried at ``yaw`` without a plan (``untried_first``)."""
    ctx.tried_yaws.add((key, round(yaw, 9)))


def _level_clock(clock: Clock, level: int) -> Clock:
    """The deadline of a level before the last: its share of the query's time left
    (tol.WIDEN_LEVEL_SHARE), on the query's clock."""
    out = Clock(clock.limit)
    out.t0 = clock.t0
    out.limit = clock.elapsed() + clock.remaining() * tol.WIDEN_LEVEL_SHARE[level]
    return out


def _limits(ctx: Context, result: SearchResult, widen: bool) -> list[str]:
    """What kept an answer from being complete, for the plan's causes."""
    o, out = ctx.options, []
    if result.stopped:
        out.append(f"{result.stopped} at {_caps_text(o)}")
    if result.cut:
        out.append(f"{result.cut} at {_caps_text(o)}")
    capped = bool(out)
    rejected = sum(a.cause is Cause.VERIFY for a in result.attempts)
    if rejected:  # found plans that Options.verify (the physics replay) rejected
        out.append(f"{rejected} found plans failed in simulation (graspdb plan --simulate)")
    if not capped:
        unproven = sum(
            a.proof is None and a.cause is not Cause.VERIFY for a in result.attempts if not a.found
        )
        if not widen:
            out.append(f"the search was not widened beyond {_caps_text(o)}")
        if unproven:
            out.append(
                f"{unproven} attempts failed without a proof (a motion failed or timed "
                f"out, a grasp's IK failed without a bound) at {_caps_text(o)}"
            )
    return out
