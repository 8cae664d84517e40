"""The database as an input the process may not write (graspdb.store.db): a read-only
file or directory, a WAL file whose -shm index cannot be made, and a file another
writer keeps locked while a build wants to write. Reading what can be read works;
what cannot be done is one line, exit 2, and the file's bytes stay as they were.

File permissions do not bind root (CAP_DAC_OVERRIDE). Running as root, the commands
run under ``setpriv`` without the capabilities that override them, so that a mode
0444 file is read-only to them as to any user; a first test checks that it is.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.buildkit import box_stl
from tests.conftest import ROOT, TASKS, TEST_DB

pytestmark = pytest.mark.slow  # graspdb processes

NO_OVERRIDE = "-dac_override,-dac_read_search"


def _unprivileged() -> list[str]:
    """The command prefix under which file permissions hold: none for a user; for root,
    setpriv dropping the capabilities that override them (from the bounding set, so
    that the child's exec does not get them back)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:  # failing, not skipping: without it nothing here would be tested
        pytest.fail("running as root: setpriv (util-linux) is needed to make a file read-only")
    return [setpriv, f"--bounding-set={NO_OVERRIDE}", f"--inh-caps={NO_OVERRIDE}"]


def _graspdb(*args: str) -> subprocess.CompletedProcess:
    cmd = [*_unprivileged(), sys.executable, "-m", "cli", *args]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(res: subprocess.CompletedProcess, *fragments: str) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout[-1000:], res.stderr[-2000:])
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr[-2000:]
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def read_only(tmp_path):
    """A copy of the test database (rollback journal, as committed), mode 0444, in a
    writable directory; made writable again afterwards (so tmp_path can be removed)."""
    path = tmp_path / "ro" / "demo.sqlite"
    path.parent.mkdir()
    shutil.copy(TEST_DB, path)
    path.chmod(0o444)
    yield path
    path.parent.chmod(0o755)
    path.chmod(0o644)


def test_the_file_is_really_read_only_to_the_commands(read_only):
    """Else the tests below would pass without testing (root writes a 0444 file)."""
    code = f"open({str(read_only)!r}, 'ab')"
    res = subprocess.run([*_unprivileged(), sys.executable, "-c", code], capture_output=True)
    assert res.returncode != 0 and b"PermissionError" in res.stderr, res.stderr


@pytest.mark.parametrize(
    "args",
    [["parts"], ["db", "check"], ["plan", str(TASKS / "paper.toml"), "--time-limit", "20"]],
    ids=["parts", "db check", "plan"],
)
def test_a_read_only_file_is_read_and_left_as_it_was(read_only, args):
    before = _sha(read_only)
    res = _graspdb(*args, "--db", str(read_only))
    assert res.returncode == 0, res.stderr[-2000:]
    assert "Traceback" not in res.stderr
    assert _sha(read_only) == before
    assert sorted(p.name for p in read_only.parent.iterdir()) == ["demo.sqlite"]  # no -wal


@pytest.mark.parametrize("where", ["file", "directory", "new file in directory"])
def test_a_build_into_a_read_only_database_is_one_line_before_building(where, tmp_path, read_only):
    mesh = box_stl(tmp_path / "box.stl", (0.03, 0.02, 0.02))
    db = read_only
    if where != "file":
        read_only.chmod(0o644)
        read_only.parent.chmod(0o555)
        db = read_only if where == "directory" else read_only.parent / "new.sqlite"
    before = _sha(read_only)
    line = _one_line(_graspdb("build", str(mesh), "--db", str(db)), str(db), "read-only")
    assert ("directory" in line) == (where != "file"), line
    assert _sha(read_only) == before
    assert sorted(p.name for p in read_only.parent.iterdir()) == ["demo.sqlite"]


def test_a_read_only_wal_file_without_its_index_is_one_line(tmp_path):
    """A WAL database needs its -shm file beside it; where none can be made, SQLite's
    'attempt to write a readonly database' is named for what it is, not 'not SQLite'."""
    folder = tmp_path / "wal"
    folder.mkdir()
    path = folder / "demo.sqlite"
    shutil.copy(TEST_DB, path)
    con = sqlite3.connect(path)
    assert con.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    con.close()  # the last connection: -wal and -shm are removed
    path.chmod(0o444)
    folder.chmod(0o555)
    try:
        before = _sha(path)
        for args in (["parts"], ["db", "check"]):
            _one_line(_graspdb(*args, "--db", str(path)), "WAL database", "read-only")
        assert _sha(path) == before
    finally:
        folder.chmod(0o755)


def test_a_build_blocked_by_a_writer_past_the_timeout_is_one_line_and_writes_nothing(
    tmp_path, monkeypatch
):
    """Another writer (WAL mode: readers are let in) holds the write lock for longer than
    the busy timeout: the build computes, waits that long to write, then says so; it
    writes nothing, and the writer's transaction is unharmed."""
    from graspdb import tolerances as tol

    monkeypatch.setattr(tol, "SQLITE_BUSY_TIMEOUT", 0.5)
    path = tmp_path / "db.sqlite"
    shutil.copy(TEST_DB, path)
    mesh = box_stl(tmp_path / "box.stl", (0.03, 0.02, 0.02))
    writer = sqlite3.connect(path, isolation_level=None)
    assert writer.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    writer.execute("BEGIN IMMEDIATE")
    writer.execute("UPDATE alembic_version SET version_num = version_num")
    try:
        before = _sha(path)
        res = CliRunner().invoke(cli, ["build", str(mesh), "--db", str(path), "--jobs", "1"])
        assert _sha(path) == before
        writer.execute("COMMIT")
    finally:
        writer.close()
    assert res.exit_code == 2, (res.output, res.exception)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "stayed locked by another writer for 0.5 s" in lines[0], lines
    assert "nothing was written" in lines[0]
    con = sqlite3.connect(path)
    assert con.execute("SELECT count(*) FROM parts WHERE name = 'box'").fetchone() == (0,)
    assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    con.close()
