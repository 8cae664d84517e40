"""Answers that are complete, or say they are not (planner.assembly.widening, issue 21 item 5):
a plan the widened search finds, "no plan" shown (search.complete true, exit 1), "not
found within the limits" (complete false, exit 3, the causes naming the limit), and a
grasp's IK failure kept as final only when it is proven."""

from __future__ import annotations

import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from assets.parts.make_parts import carton_sleeve, milk_carton
from cli.main import cli
from graspdb import tolerances as tol
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.assembly.outcome import Attempt, Proof, SearchResult, Stage
from planner.assembly.widening import level_options, note_tried, untried_first, widened
from planner.query.context import Clock, Options
from planner.query.problem import load_problem
from planner.query.setup import setup
from planner.regrasp.graph import RegraspGraph
from planner.regrasp.part_circles import Failed
from planner.regrasp.part_planner import Cause, Goal, PartPlanner
from tests.buildkit import box_stl
from tests.conftest import TASKS, TEST_DB

pytestmark = pytest.mark.slow  # real plans


def _pair_task(folder, a: str, b: str, relative_z: float, model: str = "panda") -> str:
    path = folder / "task.toml"
    path.write_text(
        f'format = "graspdb-task/1"\n[robot]\nmodel = "{model}"\n'
        "[table]\nheight = 0.0\ncenter = [0.5, 0.0]\nsize = [1.0, 1.2]\n"
        f'[parts.A]\nmesh = "{a}"\ninitial = {{ xyz = [0.45, -0.25, 0.0], rpy = [0, 0, 0] }}\n'
        f'[parts.B]\nmesh = "{b}"\ninitial = {{ xyz = [0.45, 0.22, 0.0], rpy = [0, 0, 0] }}\n'
        f"[assembly]\nrelative = {{ xyz = [0.0, 0.0, {relative_z}], rpy = [0, 0, 0] }}\n"
        "at = [0.5, 0.0]\n"
    )
    return str(path)


def _plan(task: str, db, *extra) -> tuple[int, dict, str]:
    out = db.parent / "plan.json"
    res = CliRunner().invoke(cli, ["plan", task, "--db", str(db), "--out", str(out), *extra])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.output
    return res.exit_code, json.loads(out.read_text()), res.output


def test_the_milk_carton_is_lowered_into_its_sleeve(tmp_path, check_plan):
    """The carton (44 mm, 160 mm tall) into a bottomless sleeve (48 mm inside, 60 mm
    tall), gripped above the sleeve's top. Picked by a wall, the sleeve is released with
    the hand too narrow for the carton, and the hand cannot open wider there: the base
    is planned again with goal grasps that leave it wide enough."""
    milk_carton().export(tmp_path / "carton.stl")
    carton_sleeve().export(tmp_path / "sleeve.stl")
    task = _pair_task(tmp_path, "sleeve.stl", "carton.stl", 0.0)
    db = tmp_path / "c.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", task, "--db", str(db)])
    assert res.exit_code == 0, res.output
    code, plan, text = _plan(task, db)
    assert code == 0 and plan["status"] == "found", text
    assert plan["base_part"] == "A"  # the sleeve is put down, the carton lowered into it
    labels = [s["label"] for s in plan["steps"] if s["type"] == "move" and s["holding"] == "B"]
    assert "insert" in labels
    # held above the sleeve's 60 mm top when it is released inside it
    grasp = [s for s in plan["steps"] if s["type"] == "grasp" and s["part"] == "B"][-1]
    assert min(p[2] for p in grasp["contacts"]) > 0.06
    rep = check_plan(plan, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], rep.get("violations")


def test_a_part_wider_than_the_jaw_every_way_is_shown_infeasible(tmp_path):
    """A 100 mm cube on a block: no stored grasp (the Panda's jaw opens 80 mm), so no
    plan exists whatever the caps: complete, exit 1, and the summary says infeasible."""
    box_stl(tmp_path / "base.stl", (0.06, 0.06, 0.03))
    box_stl(tmp_path / "cube.stl", (0.1, 0.1, 0.1))
    task = _pair_task(tmp_path, "base.stl", "cube.stl", 0.0305)
    db = tmp_path / "w.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", task, "--db", str(db)])
    assert res.exit_code == 0, res.output
    code, plan, text = _plan(task, db)
    assert plan["status"] == "infeasible" and plan["search"]["complete"] is True, text
    assert code == 1 and text.startswith("infeasible"), text
    assert all(c["proof"] in ("model", "level") for c in plan["search"]["candidates"])


def test_a_search_cut_by_its_time_limit_is_not_found_within_the_limits(tmp_path):
    """The paper's task with 1 ms: not a proof. complete false, exit 3, the summary and
    the causes name the time limit."""
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    code, plan, text = _plan(str(TASKS / "paper.toml"), db, "--time-limit", "0.001")
    assert plan["status"] == "infeasible" and plan["search"]["complete"] is False
    assert code == 3, text
    assert text.startswith("not found within the limits"), text
    limits = [c for c in plan["search"]["causes"] if c["cause"].startswith("search limit")]
    assert limits and "time limit of 0.001 s" in limits[0]["detail"], plan["search"]["causes"]


def test_unreachable_is_shown_over_the_last_levels_yaw_grid(demo_db):
    """Beyond the arm's reach at every goal yaw of every level: complete, after the
    widening ran to its last level (the yaw grid of the model)."""
    import planner

    plan = planner.plan(demo_db, load_task(TASKS / "unreachable.toml"), Options(seed=0)).document
    s = plan["search"]
    assert plan["status"] == "infeasible" and s["complete"] is True
    levels = s["widening"]
    assert [w["level"] for w in levels] == [0, 1, 2] and levels[-1]["outcome"] == "shown"
    assert levels[-1]["grasps_per_circle"] is None and levels[-1]["goal_yaws"] == 32


def _fake_ctx(options: Options):
    return SimpleNamespace(options=options, clock=Clock(60.0), shared_circles={}, free_circles={})


def _failed(proof) -> Attempt:
    return Attempt("a", Stage.MOTION, "failed", Cause.MOTIONS, proof=proof)


@pytest.mark.parametrize(
    "proof, cut, levels, complete",
    [
        (Proof.MODEL, None, [0], True),  # shown whatever the caps: no need to widen
        (Proof.LEVEL, None, [0, 1, 2], True),  # shown at the last level's grid
        (None, None, [0, 1, 2], False),  # a motion failed: never a proof
        (Proof.MODEL, "max_candidates = 1 attempts reached", [0], False),  # the caller's cap
    ],
)
def test_widened_runs_levels_until_shown_or_cut(proof, cut, levels, complete):
    """``widened`` runs level after level; complete only with every failure proven (a
    LEVEL proof at the last level) and no cap; a cap or a failure without a proof is
    named in the limits."""
    ran = []

    def once(ctx):
        ran.append(ctx.options.level)
        return SearchResult([_failed(proof)], None, 0.0, cut=cut)

    ctx = _fake_ctx(Options())
    result = widened(ctx, once)
    assert ran == levels and result.complete is complete
    assert ctx.options == Options()  # restored for the document
    if cut:
        assert any(cut in t for t in result.limits)
    elif not complete:
        assert any("without a proof" in t for t in result.limits)
    assert [w["level"] for w in result.widening] == levels


def test_a_level_whose_time_share_runs_out_widens():
    """A level before the last runs on its share of the query's time left: when that
    runs out (the level's clock, not the query's) the next level runs, and only the
    last level, on the query's own clock, can show "no plan"."""
    seen = []

    def once(ctx):
        last = ctx.options.level == tol.WIDEN_LEVELS - 1
        seen.append((ctx.options.level, ctx.clock.limit))
        stop = None if last else "time limit of 60 s reached"
        return SearchResult([_failed(Proof.LEVEL if last else None)], stop, 0.0)

    ctx = _fake_ctx(Options())
    result = widened(ctx, once)
    assert [lv for lv, _ in seen] == [0, 1, 2]
    assert seen[0][1] == pytest.approx(60.0 * tol.WIDEN_LEVEL_SHARE[0], abs=0.5)
    assert seen[0][1] < seen[1][1] < seen[2][1] == 60.0 and ctx.clock.limit == 60.0
    assert result.complete is True and result.stopped is None
    assert ["time share ran out" in w["outcome"] for w in result.widening] == [1, 1, 0]


def test_by_count_levels_run_on_the_query_clock_and_widen_when_their_budget_is_spent():
    """The N-part search's levels (``by_count``) are given no time share: each runs on
    the query's clock and ends by its own count (``stopped`` set while the query's time
    is left), then the next level runs."""
    seen = []

    def once(ctx):
        last = ctx.options.level == tol.WIDEN_LEVELS - 1
        seen.append((ctx.options.level, ctx.clock.limit))
        stop = None if last else "the level's budget of 8 part plans was reached"
        return SearchResult([_failed(Proof.LEVEL if last else None)], stop, 0.0)

    ctx = _fake_ctx(Options())
    result = widened(ctx, once, by_count=True)
    assert [lv for lv, _ in seen] == [0, 1, 2]
    assert all(limit == 60.0 for _, limit in seen)
    assert result.complete is True and result.stopped is None
    spent = ["budget of part plans ran out" in w["outcome"] for w in result.widening]
    assert spent == [1, 1, 0]


def test_a_level_tries_the_yaws_the_levels_before_it_did_not_first():
    """Level 0 tried yaw 0 of a candidate without a plan (every goal grasp's retreat
    failed, slowly): level 1, with twice the yaws, tries the new ones first, then yaw 0;
    another candidate's order is its own."""
    ctx = SimpleNamespace(tried_yaws=set())
    eight = [2 * np.pi * k / 8 for k in (0, 3, 1)]
    note_tried(ctx, ("candidate", 0), eight[0])
    sixteen = [2 * np.pi * k / 16 for k in (0, 6, 1, 2)]  # 0, 135, 22.5, 45 deg, ranked
    assert untried_first(ctx, ("candidate", 0), sixteen) == sixteen[1:] + sixteen[:1]
    assert untried_first(ctx, ("candidate", 1), sixteen) == sixteen


def test_the_levels_widen_every_cap():
    base = Options()
    one, last = level_options(base, 1), level_options(base, 2)
    assert level_options(base, 0) is base
    assert one.per_circle == 2 * base.per_circle and one.tries == 2 * base.tries
    assert one.goal_yaws == 2 * base.goal_yaws and one.ik_restarts > base.ik_restarts
    assert one.spots > 0 and last.spots > one.spots and one.prove and last.prove
    assert last.per_circle >= 1 << 30 and last.ik_restarts == 16


@pytest.fixture(scope="module")
def paper_ctx(tmp_path_factory):
    path = tmp_path_factory.mktemp("paper") / "demo.sqlite"
    shutil.copy(TEST_DB, path)  # opening the committed file would switch it to WAL
    with Database(path) as db:
        problem = load_problem(db, load_task(TASKS / "paper.toml"))
    return problem


def test_an_ik_failure_is_not_final_after_one_try(paper_ctx, monkeypatch):
    """A grasp whose IK failed with IK_RESTARTS (level 0) is kept as failing for that
    many restarts only: asked with more (a later level), it is solved again. A proven
    failure (a bound) is never solved again."""
    problem = paper_ctx
    ctx = setup(problem, Options(seed=0))
    part = problem.parts["B"]
    pp = PartPlanner(ctx, part, Goal(part.initial, np.zeros(0, np.int64)), [], problem.task.table)
    free: dict = {}
    pp.share_free(free, ["A"])
    c = pp.circles.build()[0]
    pp.graph = RegraspGraph([c], pp.quality, ctx.options.per_circle)
    calls = []

    def no_solution(T, seed, finger):
        calls.append(ctx.options.ik_restarts)
        return None, False  # failed, without a proof

    monkeypatch.setattr(ctx, "grasp_ik", no_solution)
    g = int(c.candidates[0])
    solve = pp.circles.grasp_solution
    assert solve(c, g, ctx.start) is None
    entry = free[c.key][g]
    assert isinstance(entry, Failed) and not entry.proven and entry.restarts == 1
    assert solve(c, g, ctx.start) is None and calls == [1]  # same restarts: kept
    ctx.options = level_options(Options(seed=0), 1)
    assert solve(c, g, ctx.start) is None and calls == [1, 4]  # solved again
    assert c.unproven == 3
    free[c.key][g] = Failed(1, True)  # proven (a bound): final at any level
    ctx.options = level_options(Options(seed=0), 2)
    assert solve(c, g, ctx.start) is None and calls == [1, 4]


def test_a_hand_that_collides_where_the_grasp_puts_it_is_a_proof(paper_ctx):
    """grasp_ik proves a failure when the links rigid with the hand collide with
    something at a solution (an obstacle over the part), whatever the arm does."""
    problem = paper_ctx
    ctx = setup(problem, level_options(Options(seed=0), 1))
    part = problem.parts["B"]
    pp = PartPlanner(ctx, part, Goal(part.initial, np.zeros(0, np.int64)), [], problem.task.table)
    for g in np.argsort(-part.grasps.quality)[:50]:  # a grasp that works where B lies
        T = part.initial @ part.grasps.hand_in_part[g]
        q, proven = ctx.grasp_ik(T, ctx.start, float(pp.f_pre[g]))
        assert not proven or q is None
        if q is not None:
            break
    assert q is not None
    # the same grasp's hand 3 cm further along its approach: its palm is in the part
    T_in = T.copy()
    T_in[:3, 3] += T[:3, 2] * 0.03
    q, proven = ctx.grasp_ik(T_in, ctx.start, float(pp.f_pre[g]))
    assert q is None and proven


def test_a_disassembly_graph_cut_by_its_build_budget_is_named():
    """A stored graph with a usable stance left unsearched, or a stance's search stopped
    at its budget, cannot back a complete answer: ``graph_cut`` names it (and the
    offline attempts then carry an attempt without a proof)."""
    from graspdb.store import CandidateStatus
    from planner.assembly.sequence import graph_cut

    def problem(stances, per_stance):
        rows = SimpleNamespace(stances=stances, stats=dict(stances=per_stance))
        return SimpleNamespace(graph=SimpleNamespace(rows=rows))

    ok, bad = CandidateStatus.OK, CandidateStatus.REJECTED
    full = [SimpleNamespace(idx=0, status=ok, searched=True),
            SimpleNamespace(idx=1, status=bad, searched=False)]  # fmt: skip
    assert graph_cut(problem(full, [dict(stance=0, truncated=False)])) is None
    left = full + [SimpleNamespace(idx=2, status=ok, searched=False)]
    assert "stances [2] were not searched" in graph_cut(problem(left, []))
    cut = graph_cut(problem(full, [dict(stance=0, truncated=True)]))
    assert "the search of stances [0] stopped at its budget" in cut
