"""``graspdb plan --simulate``: each found plan is replayed before it is answered (planner
verify and planner/sim/verify.py); a plan that fails is dropped and the search goes on,
and when none is left the answer is an honest "not found" naming the simulation."""

from __future__ import annotations

import json
import shutil
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

import planner
from graspdb.parts.task import load_task, parse_task
from planner import Options
from planner.assembly.verify import Verdict
from planner.plans.plan import summary
from planner.regrasp.part_planner import Cause
from planner.sim.verify import simulation_verifier
from tests.conftest import TASKS, TEST_DB

pytestmark = pytest.mark.slow  # MuJoCo replays of real plans


def _paths(doc: dict) -> list:
    return [s.get("path") for s in doc["steps"]]


def test_plan_simulate_gives_the_same_plan_when_it_works(demo_db, check_plan):
    """The paper plan works in simulation (test_simulate): --simulate answers it as it is,
    with its verdict recorded. (The CLI's flag only sets Options.verify, as the service's
    job does: test_the_service_job_takes_the_simulate_option.)"""
    plain = planner.plan(demo_db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
    assert plain["status"] == "found" and "simulation" not in plain["search"]
    doc = planner.plan(
        demo_db,
        load_task(TASKS / "paper.toml"),
        Options(seed=0, verify=simulation_verifier(demo_db)),
    ).document
    assert _paths(doc) == _paths(plain)
    assert doc["search"]["chosen"] == plain["search"]["chosen"]
    sim = doc["search"]["simulation"]
    assert [e["verdict"] for e in sim] == ["works"]
    assert sim[0]["candidate"] == doc["search"]["chosen"]["label"] and sim[0]["sim_seconds"] > 0
    rep = check_plan(doc)
    assert rep["exit"] == 0 and rep["valid"], rep


def test_a_rejected_plan_sends_the_search_to_the_next_candidate(demo_db, check_plan):
    """A verifier that rejects the first plan it is shown: the answer is the next
    candidate's plan (checked), the rejected one listed with its reason."""
    shown: list[str] = []

    def verify(doc: dict) -> Verdict:
        shown.append(doc["search"]["chosen"]["label"])
        assert doc["status"] == "found" and all(
            "trajectory" in s for s in doc["steps"] if s["type"] == "move"
        )  # what is verified is the timed plan as it would be answered
        if len(shown) == 1:
            return Verdict(False, "part A slipped (test)", {"kind": "slip"})
        return Verdict(True)

    task = load_task(TASKS / "paper.toml")
    doc = planner.plan(demo_db, task, Options(seed=0, verify=verify)).document
    assert doc["status"] == "found" and len(shown) == 2 and shown[0] != shown[1]
    assert doc["search"]["chosen"]["label"] == shown[1]
    sim = doc["search"]["simulation"]
    assert [(e["candidate"], e["verdict"]) for e in sim] == [
        (shown[0], "fails"),
        (shown[1], "works"),
    ]
    assert sim[0]["first_failure"] == "part A slipped (test)" and sim[0]["kind"] == "slip"
    dropped = next(c for c in doc["search"]["candidates"] if c["label"] == shown[0])
    assert dropped["stage"] == "verify" and dropped["cause"] == str(Cause.VERIFY)
    assert "simulation: works (2 replayed, 1 of them failed)" in summary(doc)
    rep = check_plan(doc)
    assert rep["exit"] == 0 and rep["valid"], rep


def test_heavy_parts_fail_in_simulation_and_the_answer_is_not_found(demo_db):
    """At 2e5 kg/m^3 the L block weighs ~22 kg, more than 2 x 0.5 x 70 N of friction
    holds: every plan (geometry: check-plan would pass them) slips out in the replay. The
    answer is not found, not shown (a simulation proves nothing about other plans)."""
    raw = tomllib.loads((TASKS / "paper.toml").read_text())
    for p in raw["parts"].values():
        p["density"] = 2e5
    task = parse_task(raw, base_dir=TASKS, source="heavy paper")
    opts = Options(seed=0, max_candidates=2, verify=simulation_verifier(demo_db))
    doc = planner.plan(demo_db, task, opts).document
    assert doc["status"] == "infeasible" and doc["search"]["complete"] is False
    sim = doc["search"]["simulation"]
    assert len(sim) == 2 and all(e["verdict"] == "fails" for e in sim)
    assert all(e["kind"] == "slip" and "slipped in the hand" in e["first_failure"] for e in sim)
    causes = doc["search"]["causes"]
    assert any(c["cause"] == str(Cause.VERIFY) and c["count"] == 2 for c in causes)
    assert any("failed in simulation" in c["detail"] for c in causes)


def test_the_service_job_takes_the_simulate_option(tmp_path, monkeypatch):
    """The service's worker job carries ``simulate`` (POST /plan?simulate=true): the
    paper request's plan comes back with its verdict."""
    from planner.service.database import LiveDatabase
    from planner.service.intake import plan_request
    from planner.service.worker import run_job

    path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    url = f"sqlite:///{path}"
    data = tomllib.loads((TASKS / "paper.toml").read_text())
    for spec in data["parts"].values():
        spec["part"] = Path(spec.pop("mesh")).stem
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    state = SimpleNamespace(db=LiveDatabase(url), db_url=url)
    kind, status, _, text = run_job(state, ("plan", plan_request(data, 0, 60.0, 60.0, 0.01, True)))[
        :4
    ]
    assert (kind, status) == ("plan", "found"), text
    sim = json.loads(text)["search"]["simulation"]
    assert [e["verdict"] for e in sim] == ["works"]
