"""Shared fixtures. Test databases are created through the Alembic migrations
(``Database(create=True)`` runs them), never with ``create_all``."""

from __future__ import annotations

import os

# One OpenBLAS thread, as the graspdb command uses (cli/__init__.py): the products are
# small, and with a worker a core more threads only spin. Before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT / "assets"
PARTS = ASSETS / "parts"
TASKS = ASSETS / "tasks"
TEST_DB = ROOT / "tests" / "data" / "demo.sqlite"
CHECK_PLAN = ROOT.parent / "shared" / "tools" / "check-plan"


def box_piece(lo, hi):
    import numpy as np
    import trimesh

    b = trimesh.creation.box(bounds=[lo, hi])
    return np.asarray(b.vertices, dtype=np.float64), np.asarray(b.faces, dtype=np.int64)


# Exact convex decompositions of the demo parts (assets/parts/make_parts.py), so tests of
# grasps and placements need no coacd run.
PIECES = {
    "block": [box_piece([-0.0275, -0.02, 0], [0.0275, 0.02, 0.04])],
    "peg": [box_piece([-0.01, -0.01, 0], [0.01, 0.01, 0.1])],
    "l_block": [
        box_piece([-0.04, -0.02, 0], [0.04, 0.02, 0.02]),
        box_piece([-0.04, -0.02, 0.02], [-0.02, 0.02, 0.08]),
    ],
    "socket": [
        box_piece([-0.03, -0.03, 0], [-0.011, 0.03, 0.04]),
        box_piece([0.011, -0.03, 0], [0.03, 0.03, 0.04]),
        box_piece([-0.011, -0.03, 0], [0.011, -0.011, 0.04]),
        box_piece([-0.011, 0.011, 0], [0.011, 0.03, 0.04]),
    ],
}


ASSEMBLY_TASKS = ("stack", "plate", "box", "frame")  # the bundled graspdb-task/2 tasks


@pytest.fixture(scope="session")
def assembly_db_path(tmp_path_factory):
    """A copy of the committed test database with the bundled multi-part assemblies
    built (their parts and disassembly graphs), once per test session; copy it before
    writing to it (``assembly_db``)."""
    from graspdb.parts.task import load_task
    from graspdb.store import Database
    from planner.robot.build import build_for_task

    path = tmp_path_factory.mktemp("assemblies") / "assemblies.sqlite"
    shutil.copy(TEST_DB, path)
    with Database(path) as db:
        for name in ASSEMBLY_TASKS:
            build_for_task(db, load_task(TASKS / f"{name}.toml"))
        with db.engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    return path


@pytest.fixture
def assembly_db(assembly_db_path, tmp_path):
    """A writable copy of ``assembly_db_path``."""
    from graspdb.store import Database

    path = tmp_path / "assemblies.sqlite"
    shutil.copy(assembly_db_path, path)
    db = Database(path)
    yield db
    db.close()


@pytest.fixture
def tmp_db(tmp_path):
    """An empty database at head, in a temporary folder."""
    from graspdb.store import Database

    db = Database(tmp_path / "test.sqlite", create=True)
    yield db
    db.close()


@pytest.fixture
def demo_db(tmp_path):
    """A writable copy of the committed test database (tests/data/demo.sqlite)."""
    from graspdb.store import Database

    if not TEST_DB.exists():
        pytest.fail(f"{TEST_DB} is missing: run 'make testdata'")
    path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    db = Database(path)
    yield db
    db.close()


def db_content(path) -> list[str]:
    """Every row of every table of a SQLite database, as SQL (a database left as it was
    has the same content; its header may change, e.g. when it is opened in WAL mode)."""
    import sqlite3

    con = sqlite3.connect(path)
    try:
        return list(con.iterdump())
    finally:
        con.close()


def run_check_plan(plan: dict | Path, tmp_path: Path, require_timed: bool = True) -> dict:
    """Run ../shared/tools/check-plan on a plan; returns its JSON report (+ 'exit').

    require_timed: pass --require-timed (every move must carry a valid trajectory): every
    plan the project calls found is timed, so this is the default."""
    if isinstance(plan, dict):
        path = tmp_path / f"plan-{os.getpid()}-{id(plan)}.json"
        path.write_text(json.dumps(plan))
    else:
        path = plan
    args = [str(CHECK_PLAN), str(path), "--json"] + (["--require-timed"] if require_timed else [])
    proc = subprocess.run(args, capture_output=True, text=True, timeout=1800)
    try:
        report = json.loads(proc.stdout)
    except ValueError:
        report = {"valid": False, "error": proc.stdout[-2000:] + proc.stderr[-2000:]}
    report["exit"] = proc.returncode
    return report


@pytest.fixture
def check_plan(tmp_path):
    """check_plan(plan, require_timed=True) -> the checker's report; asserts nothing."""
    return lambda plan, require_timed=True: run_check_plan(plan, tmp_path, require_timed)


_TEST_DB_SHA: list[str] = []


def _test_db_sha() -> str:
    return hashlib.sha256(TEST_DB.read_bytes()).hexdigest() if TEST_DB.exists() else ""


def pytest_sessionstart(session):
    _TEST_DB_SHA.append(_test_db_sha())


def pytest_sessionfinish(session, exitstatus):
    """A test that opened the committed database instead of a copy changed its bytes
    (Database switches a file to WAL): fail the run rather than leave it dirty."""
    if _TEST_DB_SHA and _test_db_sha() != _TEST_DB_SHA[0]:
        session.config.get_terminal_writer().line(
            f"FAILED: a test changed {TEST_DB}: open a copy (the demo_db fixture)", red=True
        )
        session.exitstatus = 1
