"""What the search reports: one ``Attempt`` per (candidate, yaw) tried or candidate left
out, their ``Stage`` and ``Cause``, and the distinct causes with their counts."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from planner.plans.plan import StepRecorder
from planner.regrasp.graph import MotionFailed, path_cost
from planner.regrasp.part_planner import Cause, PartPlanner
from planner.timing.timeplan import time_steps


class Proof(StrEnum):
    """What a failed attempt shows: that no plan exists that way ``MODEL``: within the
    stored model whatever the search's caps; ``LEVEL``: within what this widening level
    looks at (its goal yaws, placements, spots), which the last level widens to the
    model's grid (planner.assembly.widening)."""

    MODEL = "model"
    LEVEL = "level"


class Stage(StrEnum):
    """How far an attempt got."""

    OFFLINE = "offline"  # rejected when the pair was built
    GOAL = "goal"  # the goal poses themselves are unusable
    MOTION = "motion"  # a part's regrasp graph ran out of paths
    DONE = "done"  # a plan
    VERIFY = "verify"  # a plan, rejected by Options.verify (planner.assembly.verify)


@dataclass
class Attempt:
    """One (candidate, yaw) tried, or a candidate rejected before any motion.

    cause : why it failed (None when found);  part : the part that failed, if one did
    """

    label: str
    stage: Stage
    outcome: str
    cause: Cause | None = None
    part: str | None = None
    base: str | None = None
    placement: int | None = None
    yaw: float | None = None
    direction: np.ndarray | None = None  # (3,) the candidate's retraction direction
    seconds: float = 0.0
    graph_sizes: dict = field(default_factory=dict)
    # a found plan only:
    steps: list[dict] | None = None
    graphs: dict = field(default_factory=dict)
    regrasps: dict = field(default_factory=dict)
    cost: tuple[float, float] = (math.inf, math.inf)  # (graph cost, joint-path length)
    finals: dict = field(default_factory=dict)
    # a failed one: what it proves (``Proof``), None when nothing (a motion failed, a cap
    # or the time cut it short)
    proof: Proof | None = None
    # the base's goal grasps to try the attempt again with (planner.assembly.search._wider_base)
    narrower: np.ndarray | None = None

    @property
    def found(self) -> bool:
        return self.steps is not None

    def entry(self) -> dict:
        """The attempt as an entry of the plan's ``search.candidates``."""
        d = dict(label=self.label, stage=str(self.stage), outcome=self.outcome)
        if self.cause is not None:
            d["cause"] = str(self.cause)
        if self.part is not None:
            d["part"] = self.part
        if self.base is not None:
            d.update(base=self.base, placement=self.placement)
        if self.yaw is not None:
            d.update(yaw_deg=round(math.degrees(self.yaw), 1), seconds=round(self.seconds, 3))
        if self.graph_sizes:
            d["graphs"] = self.graph_sizes
        if self.proof is not None:
            d["proof"] = str(self.proof)
        if self.found:
            d.update(regrasps=self.regrasps, path_length_rad=round(self.cost[1], 3))
        return d


@dataclass
class SearchResult:
    """The attempts of one search. ``stopped``: the time limit cut it; ``cut``: another
    limit did (max_candidates). ``complete`` and ``widening`` are set by
    ``planner.assembly.widening.widened``: whether "no plan" is shown, and the levels run."""

    attempts: list[Attempt]
    stopped: str | None = None
    setup_seconds: float = 0.0
    cut: str | None = None
    complete: bool = False
    widening: list[dict] = field(default_factory=list)
    limits: list[str] = field(default_factory=list)  # what cut the search, for people

    @property
    def best(self) -> Attempt | None:
        found = [a for a in self.attempts if a.found]
        return min(found, key=lambda a: a.cost) if found else None


def cause_counts(attempts: list[Attempt]) -> list[dict]:
    """The distinct causes of the failed attempts with their counts, most frequent first.

    A cause is (part, cause); what the build rejected (stage ``offline``: a pair's
    candidate, a stance or a removal of a disassembly graph) is told apart by its stored
    reason with the numbers left out (they differ from candidate to candidate), and comes
    after what the online search found. Both plan formats use it.
    """
    counts: dict[tuple, int] = {}
    for a in attempts:
        if a.found or a.cause is None:
            continue
        offline = a.stage is Stage.OFFLINE
        detail = re.sub(r"-?\d+(\.\d+)?", "#", a.outcome) if offline else ""
        key = (offline, a.part or "", str(a.cause), detail)
        counts[key] = counts.get(key, 0) + 1
    # what the online search found first (the candidates it tried), then what the build
    # rejected; each by how often
    order = sorted(counts, key=lambda k: (k[0], -counts[k], *k[1:]))
    return [dict(part=p, cause=c, detail=d, count=counts[(o, p, c, d)]) for o, p, c, d in order]


def search_account(ctx, result: SearchResult) -> dict:
    """The ``search`` section every plan starts with (both formats): the attempts, their
    causes, the seed, where the time went [s] and the counters. ctx : the query's
    ``planner.query.context.Context``."""
    stats = ctx.stats
    limits = [dict(part="", cause="search limit reached (not a proof)", detail=t, count=1)
              for t in result.limits]  # fmt: skip
    out = dict(
        candidates=[a.entry() for a in result.attempts],
        causes=limits + cause_counts(result.attempts),
        seed=ctx.options.seed,
        seconds=dict(
            setup=round(result.setup_seconds, 3),
            total=round(ctx.clock.elapsed(), 3),
            ik=round(stats.seconds.ik, 3),
            rrt=round(stats.seconds.rrt, 3),
            cartesian=round(stats.seconds.cartesian, 3),
            graph=round(stats.seconds.graph, 3),
        ),
        counts=stats.counts(),
    )
    if result.best is None:
        out["complete"] = result.complete
    if result.widening:
        out["widening"] = result.widening
    return out


def robot_info(ctx, task) -> dict:
    """The plan's ``robot``: the task's model and base, the arm's joints and links."""
    s = ctx.robot.spec
    return dict(
        model=task.robot_model,
        base=task.robot_base,
        arm_joints=list(s.arm_joints),
        ee_link=s.ee_link,
        finger_joints=list(s.finger_joints),
    )


def found_account(ctx, parts: dict, best, search_info: dict, parts_out: dict) -> None:
    """What a found plan's document adds, for either format: the regrasps, the graphs,
    the timed trajectory of every move (``search.execution``: how long the robot takes)
    and each part's final pose. ``parts``: name -> the problem's part (its initial)."""
    search_info["regrasps"] = best.regrasps
    search_info["graphs"] = best.graphs
    initial = {n: p.initial for n, p in parts.items()}
    search_info["execution"] = time_steps(best.steps, ctx.world, initial, ctx.options.dt)
    for name in parts_out:
        parts_out[name]["final"] = best.finals[name]


def stopped(ctx, attempts: list[Attempt]) -> str | None:
    """Why the search stopped without a plan when the time limit cut it, else None."""
    if ctx.clock.expired() and not any(a.found for a in attempts):
        return f"time limit of {ctx.options.time_limit:g} s reached"
    return None


def complete_found(ctx, out: Attempt, rec: StepRecorder, planners: list[PartPlanner]) -> None:
    """Complete a found attempt, for either format: the way back to the start if it is easy
    (the format makes it optional), the steps (a plan in which nothing moves gets the
    format's one step), the regrasps per part and the cost (graph cost, joint-path length
    [rad]). ``planners``: the parts' planners, in the order they were planned."""
    try:
        rec.move("transit", ctx.rrt(rec.q, ctx.start, rec.finger, "return to start", None))
    except MotionFailed:
        pass
    steps = rec.steps or [rec.still()]
    out.regrasps = {
        pp.part.name: sum(1 for s in steps if s["type"] == "grasp" and s["part"] == pp.part.name)
        - 1
        for pp in planners
    }
    length = sum(
        float(np.abs(np.diff(np.array(s["path"]), axis=0)).sum())
        for s in steps
        if s["type"] == "move"
    )
    graph_cost = sum(path_cost(pp.chosen, pp.quality) for pp in planners)
    out.stage, out.outcome, out.steps = Stage.DONE, "found", steps
    out.cost = (round(graph_cost, 9), length)
