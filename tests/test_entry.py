"""planner.assembly.entry: the one planning entry (``planner.plan``) for either task format,
its typed result and what a plan means as an exit status."""

from __future__ import annotations

import pytest

import planner
from graspdb.parts.task import load_task
from planner.assembly import entry
from planner.assembly.entry import PAIR, PlanExit, PlanResult, exit_for, sequence_stack, stack_for
from planner.plans.plan import PlanStatus
from tests.conftest import TASKS


def test_the_format_is_chosen_once_from_the_task():
    assert stack_for(load_task(TASKS / "paper.toml")) is PAIR
    assert stack_for(load_task(TASKS / "stack.toml")) is sequence_stack()
    assert PAIR.search is not sequence_stack().search
    assert PAIR.document is not sequence_stack().document


@pytest.mark.parametrize(
    "doc, meaning",
    [
        (dict(status="found", search={}), PlanExit.FOUND),
        (dict(status="infeasible", search=dict(complete=True)), PlanExit.NO_PLAN),
        (dict(status="infeasible", search=dict(complete=False)), PlanExit.NOT_FOUND),
        (dict(status="infeasible", search={}), PlanExit.NOT_FOUND),
    ],
)
def test_a_plan_means_found_no_plan_or_not_found_within_the_limits(doc, meaning):
    assert exit_for(doc) is meaning
    assert [int(e) for e in PlanExit] == [0, 1, 3]  # graspdb plan's documented exit codes


def test_planner_plan_is_the_entry_and_loads_lazily():
    assert planner.plan is entry.plan and planner.PlanResult is PlanResult
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = planner.nope


@pytest.mark.slow  # two plans end to end, one checked by check-plan
def test_one_call_plans_a_task_and_says_what_it_means(demo_db, check_plan):
    found = planner.plan(demo_db, load_task(TASKS / "paper.toml"), planner.Options(seed=0))
    assert isinstance(found, PlanResult) and found.found and found.exit is PlanExit.FOUND
    assert found.status is PlanStatus.FOUND and found.complete is None
    assert found.document["format"] == "graspdb-plan/1"
    assert found.summary.startswith("found in ") and "regrasps:" in found.summary
    assert found.resolve_seconds > 0 and found.plan_seconds > 0
    rep = check_plan(found.document)
    assert rep["exit"] == 0 and rep["valid"], rep.get("violations", rep)
    # the same query again gives the same plan (the seed), through the same entry
    again = planner.plan(demo_db, load_task(TASKS / "paper.toml"), planner.Options(seed=0))
    assert again.document["steps"] == found.document["steps"]

    none = planner.plan(demo_db, load_task(TASKS / "unreachable.toml"), planner.Options(seed=0))
    assert not none.found and none.exit is PlanExit.NO_PLAN and none.complete is True
    assert none.summary.startswith("infeasible") and "causes:" in none.summary
    assert "steps" not in none.document
