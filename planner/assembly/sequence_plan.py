"""The ``graspdb-plan/2`` plan of a format-2 task, and its summary for people.

``document`` writes, through the writer both formats share
(``planner.assembly.document.write_plan``): every part with its final pose, ``base_part``,
the steps (timed), and in ``search`` the sequence, the stance, the stored disassembly graph,
every attempt with its reason and the distinct causes. The query itself (resolve, set up,
search, write) is ``planner.assembly.entry.plan``.
"""

from __future__ import annotations

import math

import numpy as np

from planner.assembly.document import write_plan
from planner.assembly.outcome import Attempt, SearchResult
from planner.plans.plan import PLAN_FORMAT_2, PlanStatus, infeasible_summary
from planner.query.context import Context
from planner.query.sequence_problem import SequenceProblem


def _graph_info(problem: SequenceProblem) -> dict:
    rows, rec = problem.graph.rows, problem.record
    return dict(
        key=rec.key,
        stances=[
            dict(
                stance=s.idx,
                up=np.round(s.frame[2, :3], 4).tolist(),
                status=str(s.status),
                reason=problem.label(s.reason),
                searched=s.searched,
                sequence=problem.graph.usable(s),
                bases=[problem.order[j] for j, _ in s.bases],
            )
            for s in rows.stances
        ],
        nodes=len(rows.nodes),
        removals=len(rows.edges),
        rejected=sum(str(e.status) != "ok" for e in rows.edges),
        stats=rec.stats,
    )


def document(ctx: Context, problem: SequenceProblem, result: SearchResult) -> dict:
    """The ``graspdb-plan/2`` plan (found or infeasible) with the search's account."""

    def chosen(best: Attempt) -> dict:
        stance = next(s for s in problem.graph.rows.stances if s.idx == best.stance)
        out = dict(
            label=best.label,
            stance=best.stance,
            stance_up=np.round(stance.frame[2, :3], 4).tolist(),
            base=best.base,
            placement=best.placement,
            yaw_deg=round(math.degrees(best.yaw), 1),
            sequence=best.sequence,
            directions=best.directions,
        )
        if best.in_place:
            out["in_place"] = best.in_place
        extra = dict(chosen=out, sequence=best.sequence)
        if best.screws:  # issue 26: each threaded part's holds, regrasps and turns
            extra["screw"] = best.screws
        return extra

    return write_plan(
        ctx, problem, result, plan_format=PLAN_FORMAT_2, chosen=chosen,
        account=dict(disassembly=_graph_info(problem)),
    )  # fmt: skip


def summary(doc: dict) -> str:
    """A few lines for people: the sequence, the stance, regrasps, motions, time; or why
    there is no plan."""
    s = doc.get("search", {})
    secs = s.get("seconds", {}).get("total")
    took = f" in {secs:.2f} s" if isinstance(secs, int | float) else ""
    if doc["status"] != PlanStatus.FOUND:
        head = f"infeasible{took}: no sequence, stance or candidate led to a plan"
        return infeasible_summary(s, head)
    steps = doc.get("steps", [])
    moves = sum(st["type"] == "move" for st in steps)
    ch = s.get("chosen", {})
    regrasps = s.get("regrasps", {})
    tried = sum(c.get("stage") != "offline" for c in s.get("candidates", []))
    lines = [
        f"found{took}: sequence {' -> '.join(ch.get('sequence', [])) or '(nothing moves)'}"
        + (f", in place: {', '.join(ch['in_place'])}" if ch.get("in_place") else ""),
        f"  base {doc['base_part']} (placement {ch.get('placement')}, yaw "
        f"{ch.get('yaw_deg')} deg), assembly frame's {ch.get('stance_up')} up",
        "  regrasps: " + ", ".join(f"{k} {v}" for k, v in regrasps.items()),
        f"  {len(steps)} steps, {moves} motions; {tried} part plans tried",
    ]
    ex = s.get("execution")
    if ex:
        lines.append(
            f"  execution: {ex['duration_s']:.2f} s ({moves} timed moves, dt {ex['dt']:g} s, "
            f"{ex['stops']} stops at waypoints)"
        )
    return "\n".join(lines)


__all__ = ["document", "summary"]
