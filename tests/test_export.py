"""graspdb export: each format read back matches the plan; bad input writes nothing."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import planner
from cli.main import cli
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from tests.conftest import TASKS, TEST_DB

pytestmark = pytest.mark.slow  # a real plan


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    shutil.copy(TEST_DB, tmp / "demo.sqlite")
    with Database(tmp / "demo.sqlite") as db:
        doc = planner.plan(db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
    assert doc["status"] == "found"
    path = tmp / "plan.json"
    path.write_text(json.dumps(doc))
    return path


def _expected(doc):
    """(times, positions, widths, events) the plan implies: each move's samples in turn
    (a shared first sample once), a row per grasp / release at its instant."""
    steps = doc["steps"]
    dt = steps[0]["trajectory"]["dt"]
    T, X, W, E = [], [], [], []
    finger, k, fresh, q = steps[0]["finger"], 0, True, None
    for st in steps:
        if st["type"] == "move":
            P = st["trajectory"]["positions"]
            for m, x in enumerate(P):
                if m == 0 and not fresh:
                    continue
                T.append((k + m) * dt), X.append(x), W.append(2 * finger), E.append("")
            k += len(P) - 1
            q, fresh = P[-1], False
        else:
            finger = st["finger"]
            T.append(k * dt), X.append(q), W.append(2 * finger)
            E.append(f"{st['type']} {st['part']}")
            fresh = True
    return np.array(T), np.array(X), np.array(W), E


def _export(plan_file, fmt, out):
    return CliRunner().invoke(cli, ["export", str(plan_file), "--format", fmt, "--out", str(out)])


def test_csv_round_trip(plan_file, tmp_path):
    out = tmp_path / "plan.csv"
    res = _export(plan_file, "csv", out)
    assert res.exit_code == 0, res.output
    doc = json.loads(plan_file.read_text())
    with out.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", *doc["robot"]["arm_joints"], "gripper_width", "event"]
    T, X, W, E = _expected(doc)
    got = np.array([[float(v) for v in r[:9]] for r in rows[1:]])
    assert len(got) == len(T)
    assert np.allclose(got[:, 0], T, atol=1e-9)
    assert np.array_equal(got[:, 1:8], X)  # full precision
    assert np.array_equal(got[:, 8], W)
    assert [r[9] for r in rows[1:]] == E
    assert [e for e in E if e] == ["grasp A", "release A", "grasp B", "release B"]
    # the duration is the plan's execution time
    assert got[-1, 0] == pytest.approx(doc["search"]["execution"]["duration_s"], abs=1e-9)
    assert "samples every 0.01 s" in res.output


def test_jsonl_round_trip(plan_file, tmp_path):
    out = tmp_path / "plan.jsonl"
    assert _export(plan_file, "jsonl", out).exit_code == 0
    doc = json.loads(plan_file.read_text())
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    T, X, W, E = _expected(doc)
    assert np.allclose([r["time"] for r in lines], T, atol=1e-9)
    assert np.array_equal([r["positions"] for r in lines], X)
    assert [r["gripper_width"] for r in lines] == list(W)
    assert [r["event"] or "" for r in lines] == E
    steps = doc["steps"]
    assert all(
        steps[r["step"]]["type"] == ("move" if r["event"] is None else r["event"].split()[0])
        for r in lines
    )


def test_joint_trajectory_round_trip(plan_file, tmp_path):
    out = tmp_path / "plan.json"
    assert _export(plan_file, "joint-trajectory", out).exit_code == 0
    doc = json.loads(plan_file.read_text())
    jt = json.loads(out.read_text())
    assert jt["joint_names"] == doc["robot"]["arm_joints"]
    segs = jt["segments"]
    assert len(segs) == len(doc["steps"])
    for seg, st in zip(segs, doc["steps"], strict=True):
        assert seg["step"] == doc["steps"].index(st)
        if st["type"] == "move":
            assert seg["type"] == "trajectory" and seg["label"] == st["label"]
            tr = seg["trajectory"]
            assert tr["joint_names"] == doc["robot"]["arm_joints"]
            pts = tr["points"]
            X = np.array(st["trajectory"]["positions"])
            dt = st["trajectory"]["dt"]
            assert np.array_equal([p["positions"] for p in pts], X)
            t = [p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9 for p in pts]
            assert np.allclose(t, np.arange(len(X)) * dt, atol=1e-9)
            assert all(0 <= p["time_from_start"]["nanosec"] < 10**9 for p in pts)
            V = np.array([p["velocities"] for p in pts])
            A = np.array([p["accelerations"] for p in pts])
            assert not V[0].any() and not V[-1].any() and not A[0].any()
            assert np.allclose(V[1:-1], (X[2:] - X[:-2]) / (2 * dt))
            assert np.allclose(A[1:-1], (X[2:] - 2 * X[1:-1] + X[:-2]) / dt**2)
        else:
            assert seg == dict(
                type="gripper",
                step=seg["step"],
                command=st["type"],
                part=st["part"],
                finger=st["finger"],
                width=2 * st["finger"],
            )


def _one_line_error(res, what):
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and what in lines[0], res.output


def test_bad_input_one_line_exit_2_nothing_written(plan_file, tmp_path):
    out = tmp_path / "out.csv"
    doc = json.loads(plan_file.read_text())
    _one_line_error(_export(plan_file, "yaml", out), "unknown export format 'yaml'")

    def variant(name, d):
        p = tmp_path / name
        p.write_text(d if isinstance(d, str) else json.dumps(d))
        return p

    no_steps = dict(doc, steps=[])
    _one_line_error(_export(variant("nosteps.json", no_steps), "csv", out), "no steps")
    infeasible = {k: v for k, v in doc.items() if k != "steps"} | {"status": "infeasible"}
    _one_line_error(_export(variant("inf.json", infeasible), "csv", out), "infeasible")
    untimed = json.loads(json.dumps(doc))
    del untimed["steps"][0]["trajectory"]
    _one_line_error(_export(variant("untimed.json", untimed), "csv", out), "no trajectory")
    for bad in (0, 0.06, -1, "x"):
        d = json.loads(json.dumps(doc))
        d["steps"][0]["trajectory"]["dt"] = bad
        _one_line_error(_export(variant("dt.json", d), "jsonl", out), "dt must be in")
    _one_line_error(_export(variant("notjson.json", "{nope"), "csv", out), "not JSON")
    _one_line_error(
        _export(variant("task.json", {"format": "graspdb-task/1"}), "csv", out), "not a"
    )
    _one_line_error(_export(tmp_path / "missing.json", "csv", out), "cannot read")
    _one_line_error(_export(plan_file, "csv", tmp_path / "no" / "dir.csv"), "does not exist")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_failed_export_leaves_an_existing_file_alone(plan_file, tmp_path):
    out = tmp_path / "keep.csv"
    out.write_text("old\n")
    _one_line_error(_export(plan_file, "xml", out), "unknown export format")
    assert out.read_text() == "old\n"
    assert _export(plan_file, "csv", out).exit_code == 0
    assert out.read_text().startswith("time,")


def test_gen3_widths_are_the_2f85_pad_gap(tmp_path):
    """The Gen3's gripper_width is the 2F-85's pad gap at the knuckle angle (85 mm
    open), as the independent checker's model of the gripper computes it."""
    import importlib.util

    from tests.conftest import CHECK_PLAN

    shutil.copy(TEST_DB, tmp_path / "demo.sqlite")
    with Database(tmp_path / "demo.sqlite") as db:
        doc = planner.plan(db, load_task(TASKS / "paper_gen3.toml"), Options(seed=0)).document
    assert doc["status"] == "found"
    plan = tmp_path / "gen3.json"
    plan.write_text(json.dumps(doc))
    out = tmp_path / "gen3.csv"
    res = _export(plan, "csv", out)
    assert res.exit_code == 0, res.output
    with open(out) as f:
        rows = list(csv.DictReader(f))
    path = CHECK_PLAN.parent / "check_plan.py"
    spec = importlib.util.spec_from_file_location("cp_export", path)
    cp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cp)
    ref = cp.load_gripper("gen3_robotiq_2f85")
    fingers = sorted({s["finger"] for s in doc["steps"] if "finger" in s})
    want = ref.gap(np.array(fingers))  # the checker's pad boxes are given to 1 um
    got = sorted({float(r["gripper_width"]) for r in rows})
    np.testing.assert_allclose(got, sorted(want), atol=2e-6)
    for r, st in zip(
        [r for r in rows if r["event"].startswith("grasp")],
        [s for s in doc["steps"] if s["type"] == "grasp"],
        strict=True,
    ):  # closed on the part: the width is the contacts' distance
        p0, p1 = (np.array(c) for c in st["contacts"])
        assert float(r["gripper_width"]) == pytest.approx(np.linalg.norm(p1 - p0), abs=1e-6)
