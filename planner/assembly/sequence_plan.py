"""The ``graspdb-plan/2`` plan of a format-2 task, and its summary for people.

``plan_sequence_task`` is the format-2 twin of ``planner.assembly.search.plan_task``: resolve the
task (``planner.query.sequence_problem.load_sequence_problem``), set up the query (the same
``search.setup``), search (``planner.assembly.sequence.search``) and write the plan: every part
with its final pose, ``base_part``, the steps (timed), and in ``search`` the sequence,
the stance, every attempt with its reason and the distinct causes.
"""

from __future__ import annotations

import math

import numpy as np

from graspdb.parts.task import Task
from graspdb.store import Database
from planner.assembly.outcome import SearchResult, found_account, robot_info, search_account
from planner.assembly.sequence import search, stance_label
from planner.assembly.verify import record
from planner.plans.plan import PLAN_FORMAT_2, PlanStatus, infeasible_summary, plan_document
from planner.query.context import Context, Options
from planner.query.sequence_problem import SequenceProblem, load_sequence_problem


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
    """The plan (found or infeasible) with the search's account."""
    task = problem.task
    search_info = search_account(ctx, result)
    record(ctx, search_info)
    search_info["disassembly"] = _graph_info(problem)
    parts_out = {
        tp.name: dict(
            mesh=str(problem.parts[tp.name].mesh_path),
            sha256=problem.parts[tp.name].file_sha256,
            initial=problem.parts[tp.name].initial,
        )
        for tp in task.parts
    }
    best = result.best
    common = dict(task_raw=task.raw, robot=robot_info(ctx, task), parts=parts_out,
                  start=ctx.start, plan_format=PLAN_FORMAT_2)  # fmt: skip
    if best is None:
        if result.stopped:
            search_info["stopped"] = result.stopped
        return plan_document(
            status=PlanStatus.INFEASIBLE, steps=None, base_part=None, search=search_info,
            **common,
        )  # fmt: skip
    stance = next(s for s in problem.graph.rows.stances if s.idx == best.stance)
    search_info["chosen"] = dict(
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
        search_info["chosen"]["in_place"] = best.in_place
    search_info["sequence"] = best.sequence
    if best.screws:  # issue 26: each threaded part's holds, regrasps and turns
        search_info["screw"] = best.screws
    found_account(ctx, problem.parts, best, search_info, parts_out)
    return plan_document(
        status=PlanStatus.FOUND, steps=best.steps, base_part=best.base, search=search_info,
        **common,
    )  # fmt: skip


def plan_sequence_problem(problem: SequenceProblem, options: Options | None = None) -> dict:
    """Plan a resolved format-2 problem; returns the plan document (found or infeasible)."""
    from planner.assembly.search import setup

    ctx = setup(problem, options or Options())
    return document(ctx, problem, search(ctx, problem))


def plan_sequence_task(db: Database, task: Task, options: Options | None = None) -> dict:
    """Resolve a format-2 task against the database and plan it."""
    return plan_sequence_problem(load_sequence_problem(db, task), options)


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


__all__ = ["plan_sequence_problem", "plan_sequence_task", "stance_label", "summary"]
