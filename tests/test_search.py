"""planner.assembly.search and planner.regrasp.part_planner on hand-made problems: backtracking over
candidates and yaws, pruning and re-search, deferral of timed-out motions, causes."""

from __future__ import annotations

import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from graspdb.errors import PlanningError
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.assembly.outcome import Attempt, Stage, cause_counts
from planner.assembly.search import candidate_loop
from planner.assembly.ungraspable import ungraspable_parts
from planner.query.context import Clock, Options
from planner.query.problem import load_problem
from planner.query.setup import setup
from planner.regrasp.graph import Circle, Layer, MotionFailed
from planner.regrasp.part_circles import Failed
from planner.regrasp.part_planner import Cause, PartFailure, PartPlanner
from tests.conftest import TASKS, TEST_DB


def _attempt(idx, yaw, found):
    a = Attempt(f"c{idx} y{yaw}", Stage.DONE if found else Stage.MOTION, "x")
    if found:
        a.steps, a.cost = [], (float(idx), 0.0)
    else:
        a.cause, a.part = Cause.MOTIONS, "A"
    return a


def _loop(feasible, yaws, best=False, max_attempts=None, expire_after=None):
    tried = []

    def try_one(idx, cand, yaw):
        tried.append((idx, yaw))
        return _attempt(idx, yaw, (idx, yaw) in feasible)

    def expired():
        return expire_after is not None and len(tried) >= expire_after

    out = candidate_loop(
        [(i, object()) for i in range(len(yaws))],
        lambda idx, cand: (yaws[idx], None if yaws[idx] else ("A", "no yaw")),
        try_one,
        best=best,
        expired=expired,
        max_attempts=max_attempts,
        rejected=lambda idx, cand, why: Attempt(f"c{idx}", Stage.GOAL, why[1], Cause.NO_GRASP_GOAL),
    )
    return out, tried


def test_backtracks_over_yaws_then_candidates_and_stops_at_the_first_plan():
    out, tried = _loop({(1, 20)}, [[0, 10], [10, 20, 30], [0]])
    assert tried == [(0, 0), (0, 10), (1, 10), (1, 20)]
    assert [a.found for a in out] == [False, False, False, True]


def test_best_tries_everything_and_a_candidate_without_yaws_is_reported():
    out, tried = _loop({(0, 0), (2, 5)}, [[0], [], [5]], best=True)
    assert tried == [(0, 0), (2, 5)]
    assert out[1].stage is Stage.GOAL and out[1].outcome == "no yaw"
    assert sum(a.found for a in out) == 2


def test_max_attempts_and_the_clock_stop_the_loop():
    _, tried = _loop(set(), [[0, 1], [2, 3]], max_attempts=3)
    assert len(tried) == 3
    _, tried = _loop(set(), [[0, 1], [2, 3]], expire_after=1)
    assert tried == [(0, 0)]


def test_cause_counts_group_parts_and_causes():
    atts = [_attempt(0, 0, False), _attempt(1, 0, False), _attempt(2, 0, True)]
    atts.append(Attempt("c3", Stage.OFFLINE, "B would be 3.2 mm below the table", Cause.OFFLINE))
    atts.append(Attempt("c4", Stage.OFFLINE, "B would be 25.5 mm below the table", Cause.OFFLINE))
    rows = {r["cause"]: r for r in cause_counts(atts)}
    assert rows[str(Cause.MOTIONS)] == dict(part="A", cause=str(Cause.MOTIONS), detail="", count=2)
    offline = rows[str(Cause.OFFLINE)]
    assert offline["count"] == 2 and offline["detail"] == "B would be # mm below the table"


# ---------------------------------------------------------------- the part level


class FakeCircles:
    """Scripted circles and evaluation (what ``PartCircles`` offers the planner).

    valid : circle key -> the grasps its evaluation finds valid
    """

    def __init__(self, cands, valid):
        self._cands, self._valid = cands, valid
        self.free, self.movers, self.shared = None, [], None
        self.evaluated = []

    def build(self):
        return [
            Circle(k, layer, np.eye(4), np.array(c, dtype=np.int64)) for k, layer, c in self._cands
        ]

    def evaluate(self, graph, c, batch=16):
        if c.evaluated and c.exhausted:
            return False
        self.evaluated.append(c.key)
        c.valid = {g: np.zeros(7) for g in self._valid.get(c.key, [])}
        c.tried, c.exhausted = len(c.candidates), True
        c.reason = "" if c.valid else f"none of {len(c.candidates)} grasps tried"
        graph.set_valid(c)
        return True

    def try_untried(self, graph, path):
        return False


class FakeMotions:
    """Scripted motions (what ``PartMotions`` offers the planner).

    motions : (circle key, grasp) of a hold's destination -> 'ok', 'fail' or 'timeout'
        ('timeout' succeeds once the RRT budget has been doubled)
    """

    def __init__(self, ctx, motions):
        self.ctx, self._motions, self.executed, self.narrow = ctx, motions, [], None

    def execute(self, rec, path, circles):
        self.executed.append(path)
        for _, _kf, kt in _holds(path):
            g = [g for k, g in path if k == kt][0]
            what = self._motions.get((kt, g), "ok")
            if what == "fail":
                raise MotionFailed("insert collides", (kt, g))
            if what == "timeout" and self.ctx.rrt_budget < 2.0:
                raise MotionFailed("transfer: no path in 1 s", (kt, g), timed_out=True)
        return rec


class FakePart(PartPlanner):
    """A PartPlanner composed of scripted circles (``FakeCircles``) and motions
    (``FakeMotions``): the search over its graph is the real one."""

    def __init__(self, cands, valid, motions, time_limit=10.0):
        self.ctx = SimpleNamespace(
            clock=Clock(time_limit), options=Options(per_circle=48), rrt_budget=1.0
        )
        self.part = SimpleNamespace(name="P")
        self.quality = np.full(10, 0.5)
        self.graph, self.failures, self.chosen = None, [], None
        self.hopeless_proven = False
        self.circles = FakeCircles(cands, valid)
        self.motions = FakeMotions(self.ctx, motions)

    @property
    def evaluated(self):
        return self.circles.evaluated

    @property
    def executed(self):
        return self.motions.executed


def _holds(path):
    from planner.regrasp.graph import path_holds

    return path_holds(path)


INIT, MID, GOAL = Layer.INIT, Layer.MIDDLE, Layer.GOAL


def test_a_failed_motion_prunes_its_node_and_the_search_goes_on():
    p = FakePart(
        [("init", INIT, [1, 2]), ("goal", GOAL, [1, 2])],
        {"init": [1, 2], "goal": [1, 2]},
        {("goal", 1): "fail"},
    )
    p.quality = np.array([0, 0.9, 0.1] + [0] * 7)  # grasp 1 first
    p.plan(rec="rec")
    assert p.chosen == [("init", 2), ("goal", 2)]
    assert [k for k, _, _ in p.graph.pruned] == ["goal"] and len(p.executed) == 2
    assert p.evaluated[0] == "goal"  # the most constrained circle first


def test_a_timeout_is_deferred_not_pruned_and_retried_with_twice_the_time():
    p = FakePart(
        [("init", INIT, [1]), ("goal", GOAL, [1])],
        {"init": [1], "goal": [1]},
        {("goal", 1): "timeout"},
    )
    p.plan(rec="rec")
    assert p.chosen == [("init", 1), ("goal", 1)]
    assert not p.graph.pruned and p.ctx.rrt_budget == 2.0


def test_a_regrasp_through_a_middle_circle_when_no_grasp_is_common():
    p = FakePart(
        [("init", INIT, [1]), ("m0", MID, [1, 3]), ("goal", GOAL, [3])],
        {"init": [1], "m0": [1, 3], "goal": [3]},
        {},
    )
    p.plan(rec="rec")
    assert p.chosen == [("init", 1), ("m0", 1), ("m0", 3), ("goal", 3)]


@pytest.mark.parametrize(
    "cands, valid, motions, cause",
    [
        ([("init", INIT, [1]), ("goal", GOAL, [1])], {"goal": [1]}, {}, Cause.NO_GRASP_INITIAL),
        ([("init", INIT, [1]), ("goal", GOAL, [1])], {"init": [1]}, {}, Cause.NO_GRASP_GOAL),
        ([("init", INIT, []), ("goal", GOAL, [1])], {"goal": [1]}, {}, Cause.NO_GRASP_INITIAL),
        (
            [("init", INIT, [1]), ("m0", MID, [1]), ("goal", GOAL, [2])],
            {"init": [1], "m0": [1], "goal": [2]},
            {},
            Cause.NO_REGRASP_PATH,
        ),
        (
            [("init", INIT, [1]), ("goal", GOAL, [1])],
            {"init": [1], "goal": [1]},
            {("goal", 1): "fail"},
            Cause.MOTIONS,
        ),
    ],
)
def test_an_exhausted_graph_names_the_cause(cands, valid, motions, cause):
    p = FakePart(cands, valid, motions)
    with pytest.raises(PartFailure) as exc:
        p.plan(rec="rec")
    assert exc.value.cause is cause and exc.value.part == "P"
    assert str(exc.value).startswith(f"P: {cause}")


def test_a_bug_in_a_motion_is_raised_not_turned_into_a_reason():
    class Buggy(FakeMotions):
        def execute(self, rec, path, circles):
            raise PlanningError("cannot attach 'P': the hand already holds 'Q'")

    p = FakePart([("init", INIT, [1]), ("goal", GOAL, [1])], {"init": [1], "goal": [1]}, {})
    p.motions = Buggy(p.ctx, {})
    with pytest.raises(PlanningError, match="already holds"):
        p.plan(rec="rec")


def test_a_part_known_to_fail_with_the_others_away_is_hopeless_before_any_search():
    cands = [("init", Layer.INIT, [1, 2]), ("m0", Layer.MIDDLE, [2, 3]), ("goal", Layer.GOAL, [3])]
    pp = FakePart(cands, {}, {})
    assert not pp.hopeless(None, ["B"]) and not pp.hopeless({}, ["B"])
    no = Failed(1, False)  # failed after one IK restart (level 0), without a proof
    # grasp 3 was never tried at m0 (with B away): a path init 2 -> m0 -> 3 may exist
    assert not pp.hopeless({"init": {1: no}, "m0": {2: np.zeros(7)}}, ["B"])
    # 3 failed at m0 with B away, so it fails wherever B is; 1 and 2 never reach the goal
    free = {"init": {1: no}, "m0": {2: np.zeros(7), 3: no}}
    assert pp.hopeless(free, ["B"])
    assert not pp.hopeless_proven  # what it rests on was not proven
    proven = {"init": {1: Failed(1, True)}, "m0": {2: np.zeros(7), 3: Failed(1, True)}}
    assert pp.hopeless(proven, ["B"]) and pp.hopeless_proven
    pp.circles.free, pp.circles.movers = free, ["B"]
    with pytest.raises(PartFailure) as exc:
        pp.plan(None)
    assert exc.value.cause is Cause.NO_REGRASP_PATH and "B out of the way" in str(exc.value)
    assert pp.evaluated == []  # nothing was evaluated


def test_cause_counts_put_what_the_build_rejected_after_what_the_search_found():
    # a disassembly graph's rejections are offline too, with their own causes
    atts = [
        Attempt(f"s{i}", Stage.OFFLINE, f"blocked by {i} parts", "no sequence") for i in range(3)
    ]
    atts.append(_attempt(0, 0, False))
    rows = cause_counts(atts)
    assert [r["cause"] for r in rows] == [str(Cause.MOTIONS), "no sequence"]
    assert rows[1] == dict(part="", cause="no sequence", detail="blocked by # parts", count=3)


def test_the_infeasible_summary_lists_causes_then_online_candidates_first():
    """Both plan formats' summaries of an infeasible plan (planner.plans.plan.summary and
    planner.assembly.sequence_plan.summary) say the causes with counts, then the candidates that
    reached the online search before those rejected offline, and how many are left out."""
    from planner.assembly.sequence_plan import summary as sequence_summary
    from planner.plans.plan import summary

    cands = [dict(label=f"offline {i}", outcome="rejected", stage="offline") for i in range(3)]
    cands += [dict(label=f"online {i}", outcome="no path", stage="motion") for i in range(11)]
    search = dict(
        seconds=dict(total=1.5),
        causes=[dict(part="A", cause="no path", detail="", count=11)],
        candidates=cands,
    )
    doc = dict(status="infeasible", search=search)
    for text, head in (
        (summary(doc), "no candidate led to a plan"),
        (sequence_summary(doc), "no sequence, stance or candidate led to a plan"),
    ):
        lines = text.splitlines()
        assert lines[0] == f"infeasible in 1.50 s: {head}"
        assert lines[1:3] == ["causes:", "  11 x A: no path"]
        assert lines[3] == "candidates:" and lines[4] == "  online 0: no path"
        assert lines[15] == "  offline 0: rejected"
        assert lines[-1] == "  ... and 2 more (see search.candidates in the plan)"


def test_a_level_cut_with_a_part_in_hand_does_not_break_the_next_one(tmp_path):
    """A widening level stopped by its time share can leave the world holding a part;
    the next level's grasp check starts from the empty hand (it raised "part 'B' is
    held", a 500 of the service under a short time limit)."""
    shutil.copy(TEST_DB, tmp_path / "db.sqlite")
    with Database(tmp_path / "db.sqlite") as db:
        problem = load_problem(db, load_task(TASKS / "paper.toml"))
    ctx = setup(problem, Options(seed=1))
    ctx.world.attach("B", np.eye(4))
    assert ctx.world.held == "B"
    assert ungraspable_parts(ctx, problem) == []  # both parts graspable where they lie
    assert ctx.world.held is None
