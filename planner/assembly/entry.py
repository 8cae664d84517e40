"""The one planning entry, for either task format: ``plan(db, task, options)`` resolves a
parsed task against the database, sets the query up (``planner.query.setup``), searches and
writes the plan, and answers a ``PlanResult``. The format is chosen once, here
(``stack_for``: ``task.multi``): format 1 (two parts) has its problem, candidate search and
``graspdb-plan/1`` writer, format 2 (N parts) its problem, sequence search and
``graspdb-plan/2`` writer; what they share (setup, the gripper check, the graspable check,
the found attempt's completion, the document writer, the infeasible summary) exists once
and both call it."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

from graspdb.parts.task import Task
from graspdb.store import Database
from planner.assembly import search as pair_search
from planner.assembly.outcome import SearchResult
from planner.plans import plan as plan_writer
from planner.plans.plan import PlanStatus
from planner.query.context import Context, Options
from planner.query.problem import Problem, load_problem
from planner.query.setup import setup

if TYPE_CHECKING:
    from planner.query.sequence_problem import SequenceProblem


class PlanExit(IntEnum):
    """What a plan means as a process's exit status (``graspdb plan``)."""

    FOUND = 0
    NO_PLAN = 1  # infeasible, and shown that none exists (``search.complete``)
    NOT_FOUND = 3  # none found within the limits (time, caps: ``search.complete`` false)


@dataclass(frozen=True)
class Stack:
    """One task format's steps: resolve the task, search, write the plan, summarise it."""

    load: Callable[[Database, Task], Problem | SequenceProblem]
    search: Callable[[Context, Problem | SequenceProblem], SearchResult]
    document: Callable[[Context, Problem | SequenceProblem, SearchResult], dict]
    summary: Callable[[dict], str]


PAIR = Stack(load_problem, pair_search.search, pair_search.document, plan_writer.summary)


@functools.cache
def sequence_stack() -> Stack:
    """The format-2 steps, imported on first use: the disassembly graph's code loads scipy
    and the ORM, which a two-part query never needs (tests/test_online_imports.py)."""
    from planner.assembly import sequence, sequence_plan  # heavy: see above
    from planner.query.sequence_problem import load_sequence_problem

    return Stack(
        load_sequence_problem, sequence.search, sequence_plan.document, sequence_plan.summary
    )


def stack_for(task: Task) -> Stack:
    """The format's steps: ``graspdb-task/2`` (``task.multi``) the sequence planner's."""
    return sequence_stack() if task.multi else PAIR


@dataclass(frozen=True)
class PlanResult:
    """One query's answer.

    document : the plan (graspdb-plan/1 or /2, JSON-ready);  status : found or infeasible
    exit : what it means as an exit status;  complete : for an infeasible plan, whether
    "no plan" is shown (None for a found one);  stopped : what cut the search (the time)
    summary : a few lines for people;  resolve_seconds, plan_seconds : where the time went
    """

    document: dict
    status: PlanStatus
    exit: PlanExit
    complete: bool | None
    stopped: str | None
    summary: str
    resolve_seconds: float
    plan_seconds: float

    @property
    def found(self) -> bool:
        return self.status is PlanStatus.FOUND


def exit_for(doc: dict) -> PlanExit:
    """A plan's meaning: found, no plan (shown), or none found within the limits."""
    if doc["status"] == PlanStatus.FOUND:
        return PlanExit.FOUND
    return PlanExit.NO_PLAN if doc.get("search", {}).get("complete") is True else PlanExit.NOT_FOUND


def plan(db: Database, task: Task, options: Options | None = None) -> PlanResult:
    """Resolve a parsed task (format 1 or 2) against ``db``, set the query up, search and
    write the plan; the format's steps chosen once (``stack_for``)."""
    stack = stack_for(task)
    t0 = time.perf_counter()
    problem = stack.load(db, task)
    t1 = time.perf_counter()
    ctx = setup(problem, options or Options())
    doc = stack.document(ctx, problem, stack.search(ctx, problem))
    t2 = time.perf_counter()
    status = PlanStatus(doc["status"])
    search_info = doc["search"]
    return PlanResult(
        document=doc,
        status=status,
        exit=exit_for(doc),
        complete=None if status is PlanStatus.FOUND else search_info.get("complete"),
        stopped=search_info.get("stopped"),
        summary=stack.summary(doc),
        resolve_seconds=t1 - t0,
        plan_seconds=t2 - t1,
    )


__all__ = ["Options", "PlanExit", "PlanResult", "exit_for", "plan", "stack_for"]
