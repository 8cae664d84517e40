"""The physics replay as the planner's verifier (``graspdb plan --simulate``): each found
plan is replayed (``simulate_plan``) before it is answered; one that fails is rejected
with its first failure, and the search goes on (planner.assembly.verify)."""

from __future__ import annotations

from graspdb.store import Database
from planner.assembly.verify import Verdict, Verifier
from planner.sim.replay import simulate_plan
from planner.sim.report import Thresholds


def simulation_verifier(
    db: Database, thresholds: Thresholds | None = None, seed: int = 0
) -> Verifier:
    """A verifier replaying each plan with its parts' pieces from ``db`` (the database
    the plan is made from), at ``thresholds`` (default 2 mm, 2 degrees). A plan the
    replay cannot take (a threaded part) raises SimulationError."""

    def verify(doc: dict) -> Verdict:
        r = simulate_plan(doc, db, thresholds=thresholds, seed=seed, where="the found plan")
        detail = dict(sim_seconds=round(r.sim_seconds, 3))
        if r.failure is None:
            return Verdict(True, "", detail)
        f = r.failure
        detail.update(step=f.step, part=f.part, kind=str(f.kind))
        return Verdict(False, f.text(r.steps), detail)

    return verify
