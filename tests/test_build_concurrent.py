"""Readers keep answering while a build writes (SQLite WAL): ``graspdb serve`` and the
planner library query the database another process is building into."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading

import pytest

import planner
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from tests.buildkit import box_catalogue, check_consistent
from tests.conftest import ROOT, TASKS, TEST_DB
from tests.test_service import Server, request_for

pytestmark = pytest.mark.slow  # a running server while a build writes

N_BOXES, N_PAIRS = 16, 8  # a build that lasts while the queries run


def test_serve_and_plan_answer_while_a_build_writes(tmp_path, check_plan):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    before = check_consistent(db)  # the committed database's parts and pairs
    cat = box_catalogue(tmp_path / "boxes", N_BOXES, N_PAIRS)
    srv = Server(db, tmp_path, "--workers", "1", "--queue", "2")
    task = load_task(TASKS / "paper.toml")
    lines: list[str] = []
    first = threading.Event()
    build = None
    try:
        build = subprocess.Popen(
            [sys.executable, "-m", "cli", "build", "--pairs", str(cat), "--db", str(db), "--json"],
            cwd=ROOT,
            env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"),
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )

        def read() -> None:
            for ln in build.stdout:
                lines.append(ln)
                first.set()
            first.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        assert first.wait(600) and lines, "the build wrote nothing"
        start = len(lines)
        answers = []
        with Database(db) as reader_db:
            # Query until the build has committed at least two more items meanwhile.
            for _ in range(40):
                resp = srv.client.post(
                    "/v1/plans", json=request_for("paper.toml"), params={"seed": 0}
                )
                plan = planner.plan(reader_db, task, Options(seed=0)).document
                answers.append((resp.status_code, resp.json()["status"], plan["status"]))
                if len(lines) >= start + 2 or build.poll() is not None:
                    break
        assert len(lines) >= start + 2, "the build did not write while the queries ran"
        assert answers and set(answers) == {(200, "found", "found")}, answers
        for p in (resp.json(), plan):
            report = check_plan(p)
            assert report["exit"] == 0 and report["valid"], report
        assert build.wait(900) == 0
        reader.join(60)
    finally:
        if build is not None and build.poll() is None:
            build.kill()
            build.wait(60)
        srv.stop()
    assert len(lines) == N_BOXES + N_PAIRS
    assert check_consistent(db) == {
        "parts": before["parts"] + N_BOXES,
        "assemblies": before["assemblies"] + N_PAIRS,
    }
