"""Helpers shared by the service soak and fault benchmarks (bench_soak, bench_faults):
the server's worker processes, their memory, tokens and plan checks. The server
itself is started and stopped by bench/bench_service.py's ``_start`` and ``_stop``.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
CHECK_PLAN = ROOT.parent / "shared" / "tools" / "check-plan"  # as tests/conftest.py
TASKS = ROOT / "assets" / "tasks"


def worker_pids(server_pid: int) -> list[int]:
    """The server's planner processes (its multiprocessing spawn children)."""
    try:
        children = psutil.Process(server_pid).children()
    except psutil.NoSuchProcess:
        return []
    out = []
    for c in children:
        try:
            if any("spawn_main" in a for a in c.cmdline()):
                out.append(c.pid)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return sorted(out)


def rss_mib(pid: int) -> float | None:
    """Resident set size [MiB] of one process, None if it is gone."""
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return None


def request_for(task_file: str) -> dict:
    """A bundled TOML task as a service request (each mesh -> its stored part name)."""
    data = tomllib.loads((TASKS / task_file).read_text())
    for spec in data["parts"].values():
        spec["part"] = Path(spec.pop("mesh")).stem  # stored parts are named by mesh stem
    return data


def build(db: Path, task_file: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cli", "build", "--task", str(TASKS / task_file), "--db", str(db)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def db_check(db: Path) -> dict:
    """``graspdb db check --json`` on db; {"ok": False, "error": ...} if it could not run."""
    res = subprocess.run(
        [sys.executable, "-m", "cli", "db", "check", "--db", str(db), "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if res.returncode not in (0, 1):
        return {"ok": False, "error": res.stderr.strip()}
    return json.loads(res.stdout)


def _clockless(x):
    """x without its clock readings: every ``seconds`` key, at any depth."""
    if isinstance(x, dict):
        return {k: _clockless(v) for k, v in x.items() if k != "seconds"}
    if isinstance(x, list):
        return [_clockless(v) for v in x]
    return x


def plan_digest(plan: dict) -> str:
    """sha256 of the plan but its clock readings (the ``seconds`` entries under
    ``search``: total, per stage, per candidate): two answers with one digest are the
    same plan, so checking one checks both."""
    text = json.dumps({**plan, "search": _clockless(plan.get("search", {}))}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def check_plan(plan: dict) -> dict:
    """The independent checker with --require-timed on one plan; its JSON report."""
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(plan, f)
    try:
        res = subprocess.run(
            [str(CHECK_PLAN), f.name, "--require-timed", "--json"],
            capture_output=True,
            text=True,
            timeout=900,
        )
    finally:
        Path(f.name).unlink()
    try:
        report = json.loads(res.stdout)
    except json.JSONDecodeError:
        report = {"valid": False, "error": res.stderr[-500:]}
    report["exit"] = res.returncode
    return report
