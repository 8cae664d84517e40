"""``graspdb db check`` (graspdb.store.check): SQLite's checks and our invariants, on a
copy of the test database made wrong in one way at a time; the file is never written."""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import TEST_DB


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check(path, *extra):
    before = _sha(path)
    res = CliRunner().invoke(cli, ["db", "check", "--db", str(path), *extra])
    assert "Traceback" not in res.output
    assert _sha(path) == before  # read-only: not even the WAL switch
    return res


def _edit(path, *sql, params=()):
    con = sqlite3.connect(path)
    con.execute("PRAGMA foreign_keys=OFF")  # make the damage a bug or a crash could make
    for stmt in sql:
        con.execute(stmt, params)
    con.commit()
    con.close()


@pytest.fixture
def copy(tmp_path):
    path = tmp_path / "db.sqlite"
    shutil.copy(TEST_DB, path)
    return path


def test_a_sound_database_is_ok(copy):
    res = _check(copy, "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert report["ok"] and report["revision"] == report["head"]
    assert report["checked"]["placement grasp lists"] > 0
    assert report["checked"]["candidate grasp lists"] > 0


def test_a_grasp_index_out_of_range_is_found(copy):
    con = sqlite3.connect(copy)
    pid, sid, n, _ = con.execute(
        "SELECT placement_id, grasp_set_id, n_grasps, grasps FROM placement_grasps "
        "WHERE n_grasps > 0 LIMIT 1"
    ).fetchone()
    con.close()
    bad = np.arange(n, dtype="<i4") + 10_000
    _edit(
        copy,
        f"UPDATE placement_grasps SET grasps = ? WHERE placement_id = {pid} "
        f"AND grasp_set_id = {sid}",
        params=(bad.tobytes(),),
    )
    res = _check(copy)
    assert res.exit_code == 1, res.output
    assert f"placement {pid} (grasp set {sid})" in res.stdout and "outside" in res.stdout


def test_a_short_grasp_list_is_found(copy):
    _edit(copy, "UPDATE assembly_candidates SET other_grasps = x'0100' WHERE id = 1")
    res = _check(copy)
    assert res.exit_code == 1 and "candidate 1 other: 2 bytes" in res.stdout, res.output


def test_a_pair_whose_part_is_gone_is_found(copy):
    con = sqlite3.connect(copy)
    aid, a = con.execute("SELECT id, part_a_id FROM assemblies LIMIT 1").fetchone()
    con.close()
    _edit(copy, f"DELETE FROM parts WHERE id = {a}")
    res = _check(copy)
    assert res.exit_code == 1, res.output
    assert f"pair {aid}: its part A (id {a}) is missing" in res.stdout
    assert "foreign_key_check" in res.stdout and "no parts row" in res.stdout


def test_a_truncated_file_is_found_or_refused_in_one_line(copy):
    copy.write_bytes(copy.read_bytes()[: copy.stat().st_size // 2])
    res = _check(copy)
    assert res.exit_code in (1, 2), res.output
    if res.exit_code == 1:
        assert "problems found" in res.stdout
    else:
        assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("content", [b"garbage" * 100, None], ids=["garbage", "foreign"])
def test_not_a_graspdb_database_is_one_line_exit_2(tmp_path, content):
    path = tmp_path / "x.sqlite"
    if content is None:
        con = sqlite3.connect(path)
        con.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY)")
        con.close()
    else:
        path.write_bytes(content)
    res = _check(path)
    assert res.exit_code == 2, res.output
    assert len(res.stderr.strip().splitlines()) == 1 and res.stderr.startswith("error: ")
    assert "not a" in res.stderr and ("invoices" in res.stderr) == (content is None)


@pytest.mark.parametrize("how", ["zero bytes", "schema-less"])
def test_an_empty_database_is_sound_and_says_so(tmp_path, how):
    """What a build SIGKILLed inside its first transaction (the migrations) leaves: a
    SQLite file without tables. Nothing is inconsistent: ok, exit 0, and it says empty."""
    path = tmp_path / "x.sqlite"
    path.write_bytes(b"")
    if how == "schema-less":
        con = sqlite3.connect(path)
        con.execute("PRAGMA journal_mode=WAL")  # the first thing a build writes
        con.close()
    res = _check(path)
    assert res.exit_code == 0, res.output
    assert "empty: no tables" in res.stdout and res.stdout.rstrip().endswith("ok")
    report = json.loads(_check(path, "--json").stdout)
    assert report["ok"] and report["empty"] and report["revision"] is None


def test_a_database_locked_past_the_timeout_is_one_line(copy, monkeypatch):
    """A writer holding the file (a rollback-journal database: a WAL one lets readers
    in) for longer than the busy timeout: the reader waits that long, then says so."""
    from graspdb import tolerances as tol

    monkeypatch.setattr(tol, "SQLITE_BUSY_TIMEOUT", 0.5)
    writer = sqlite3.connect(copy, isolation_level=None)
    writer.execute("BEGIN EXCLUSIVE")
    try:
        before = _sha(copy)
        res = CliRunner().invoke(cli, ["parts", "--db", str(copy)])
    finally:
        writer.execute("ROLLBACK")
        writer.close()
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "stayed locked by another writer for 0.5 s" in lines[0], lines
    assert _sha(copy) == before
