"""The plan document of a search, for either task format: the search's account (attempts,
causes, seconds, counters, verdicts), the parts as the task names them, and for a found plan
what it adds (regrasps, graphs, the timed trajectory, each part's final pose). What differs
between the formats (the chosen attempt's description, the format-2 disassembly graph) is
given by the caller: ``planner.assembly.search.document`` and
``planner.assembly.sequence_plan.document``."""

from __future__ import annotations

from collections.abc import Callable

from planner.assembly.outcome import (
    Attempt,
    SearchResult,
    found_account,
    robot_info,
    search_account,
)
from planner.assembly.verify import record
from planner.plans.plan import PlanStatus, plan_document
from planner.query.context import Context


def write_plan(
    ctx: Context,
    problem,
    result: SearchResult,
    *,
    plan_format: str,
    chosen: Callable[[Attempt], dict],
    account: dict | None = None,
) -> dict:
    """The plan (found or infeasible) of ``result``.

    problem : the query's ``Problem`` or ``SequenceProblem`` (its task and parts);
    chosen : the found attempt -> what ``search.chosen`` says of it (and any keys after it);
    account : what the format adds to ``search`` after the common account (before chosen).
    """
    task = problem.task
    search_info = search_account(ctx, result)
    record(ctx, search_info)
    search_info.update(account or {})
    parts_out = {
        tp.name: dict(
            mesh=str(problem.parts[tp.name].mesh_path),
            sha256=problem.parts[tp.name].file_sha256,
            initial=problem.parts[tp.name].initial,
        )
        for tp in task.parts
    }
    common = dict(task_raw=_task_section(task, parts_out), robot=robot_info(ctx, task),
                  parts=parts_out, start=ctx.start, plan_format=plan_format)  # fmt: skip
    best = result.best
    if best is None:
        if result.stopped:
            search_info["stopped"] = result.stopped
        return plan_document(
            status=PlanStatus.INFEASIBLE, steps=None, base_part=None, search=search_info,
            **common,
        )  # fmt: skip
    search_info.update(chosen(best))
    found_account(ctx, problem.parts, best, search_info, parts_out)
    return plan_document(
        status=PlanStatus.FOUND, steps=best.steps, base_part=best.base, search=search_info,
        **common,
    )  # fmt: skip


def _task_section(task, parts_out: dict) -> dict:
    """The task as given, with each stored part (named by a service request, no mesh) given
    the mesh file it was exported to, so that the plan checks on its own. The task's own
    ``raw`` stays as it was read."""
    stored = [tp.name for tp in task.parts if tp.mesh is None]
    if not stored:
        return task.raw
    raw = dict(task.raw, parts={k: dict(v) for k, v in task.raw["parts"].items()})
    for name in stored:
        raw["parts"][name]["mesh"] = parts_out[name]["mesh"]
    return raw


__all__ = ["write_plan"]
