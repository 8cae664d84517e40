"""The check both searches start with: a part that no stored grasp can lift where it lies,
even with every other part out of the way, has no plan (a proof found in a few IK calls
when the part is graspable)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from planner.assembly.outcome import Attempt, Proof, Stage
from planner.query.context import Context
from planner.regrasp.part_circles import FAR
from planner.regrasp.part_planner import Cause, Goal, PartPlanner

if TYPE_CHECKING:  # only for the annotations: either problem has what the check reads
    from planner.query.problem import Problem
    from planner.query.sequence_problem import SequenceProblem


def ungraspable_parts(ctx: Context, problem: Problem | SequenceProblem) -> list[Attempt]:
    """The parts that no grasp can lift where they lie, even with every other part out
    of the way: every plan needs one, so none exists (a proof, found in a few IK calls
    when the part is graspable)."""
    out = []
    w = ctx.world
    if w.held is not None:  # a level cut by its time share can stop with a part in hand
        w.detach(w.held)
    for part in problem.parts.values():
        others = [o for o in problem.parts.values() if o is not part]
        for o in others:
            w.set_part_pose(o.name, FAR)
        try:
            goal = Goal(part.initial, np.zeros(0, np.int64))
            init = PartPlanner(ctx, part, goal, [], problem.task.table).graspable_where_it_lies()
        finally:
            for o in others:
                w.set_part_pose(o.name, o.initial)
        if not init.valid and (init.exhausted or not len(init.candidates)):
            why = init.reason or "no stored grasp clears the table there within reach"
            text = (
                f"{part.name}: {Cause.NO_GRASP_INITIAL}, even with the other parts out of "
                f"the way: {why}"
            )
            a = Attempt(f"part {part.name}", Stage.GOAL, text, Cause.NO_GRASP_INITIAL, part.name)
            a.proof = ungraspable_proof(init)
            out.append(a)
    return out


def ungraspable_proof(init) -> Proof | None:
    """A part's initial circle with no valid grasp proves that no plan exists when no
    cap cut it short and every grasp failed with a proof (a bound: it holds whatever the
    search's caps, yaws and placements)."""
    if not len(init.candidates) or (init.exhausted and not init.capped and not init.unproven):
        return Proof.MODEL
    return None


__all__ = ["ungraspable_parts", "ungraspable_proof"]
