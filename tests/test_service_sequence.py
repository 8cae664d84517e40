"""The service's worker plans graspdb-task/2 requests (parts named by stored name) with
the sequence planner, as ``graspdb plan`` does; a missing graph is a 404 with advice."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest

from tests.conftest import TASKS, TEST_DB, run_check_plan

pytest.importorskip("fastapi")


def _request(name: str, stored: dict[str, str]) -> dict:
    data = tomllib.loads((TASKS / f"{name}.toml").read_text())
    for spec in data["parts"].values():
        spec["part"] = stored[Path(spec.pop("mesh")).name]
    return data


def _state(path):
    from planner.service.database import LiveDatabase

    return SimpleNamespace(db=LiveDatabase(f"sqlite:///{path}"), db_url=f"sqlite:///{path}")


def test_worker_plans_a_format_2_request(assembly_db_path, tmp_path, monkeypatch):
    from planner.service.intake import plan_request
    from planner.service.worker import run_job

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    stored = {"box.stl": "box", "box_block.stl": "box_block", "lid.stl": "lid"}
    kind, status, stopped, text = run_job(
        _state(assembly_db_path),
        ("plan", plan_request(_request("box", stored), 0, 60.0, 60.0, 0.01)),
    )[:4]
    monkeypatch.undo()  # check-plan keeps its environment and caches under the real cache
    assert (kind, status, stopped) == ("plan", "found", None), text
    plan = json.loads(text)
    assert plan["format"] == "graspdb-plan/2" and plan["search"]["sequence"] == [
        "box",
        "block",
        "lid",
    ]
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0 and rep["valid"], rep.get("violations", rep)


def test_worker_says_which_graph_is_missing(tmp_path, monkeypatch):
    import shutil

    from planner.service.intake import plan_request
    from planner.service.worker import run_job

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    shutil.copy(TEST_DB, tmp_path / "demo.sqlite")  # never open the committed file
    answer = run_job(
        _state(tmp_path / "demo.sqlite"),
        ("plan", plan_request(_request("stack", {"block.stl": "block"}), 0, 10.0, 10.0, 0.01)),
    )
    assert answer[:3] == ("error", 404, "NotFoundError"), answer
    assert "disassembly graph of this assembly (block+block+block)" in answer[3]
    assert "graspdb build --task TASK.toml" in answer[3]


def test_a_part_name_twice_in_a_request_is_refused():
    from planner.service.errors import ServiceError
    from planner.service.intake import task_json

    body = b'{"format": "graspdb-task/2", "parts": {"a": {"part": "block"}, "a": {"part": "peg"}}}'
    with pytest.raises(ServiceError) as err:
        task_json(body)
    assert err.value.status == 400 and "the key 'a' twice" in err.value.message
    assert task_json(b'{"parts": {"a": {}, "b": {}}}') == {"parts": {"a": {}, "b": {}}}
