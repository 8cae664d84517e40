"""The Alembic migrations build the schema; models and migrations agree; versions guarded."""

from __future__ import annotations

import sqlite3

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from click.testing import CliRunner

from cli.main import cli
from graspdb.errors import SchemaError
from graspdb.store import Database
from graspdb.store.db import _alembic_config, current_revision, known_revisions, make_engine
from graspdb.store.models import Base


def test_models_match_migrations(tmp_db):
    with tmp_db.engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True})
        diff = compare_metadata(ctx, Base.metadata)
    assert diff == []


def test_new_database_is_at_head_with_wal_and_foreign_keys(tmp_db):
    _, head = known_revisions(tmp_db.engine)
    assert current_revision(tmp_db.engine) == head
    with tmp_db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1


def _at_revision(path, rev):
    engine = make_engine(f"sqlite:///{path}")
    cfg = _alembic_config(engine)
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, rev)
    engine.dispose()


def test_older_database_is_refused_then_upgraded(tmp_path):
    path = tmp_path / "old.sqlite"
    _at_revision(path, "0001_parts")
    with pytest.raises(SchemaError, match="older than this graspdb.*graspdb db upgrade"):
        Database(path)
    result = CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)])
    assert result.exit_code == 0, result.output
    assert "0001_parts -> 0002_assemblies" in result.output
    Database(path).close()  # now accepted


def test_newer_database_is_refused(tmp_path, tmp_db):
    path = tmp_path / "test.sqlite"
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE alembic_version SET version_num = '9999_future'")
    with pytest.raises(SchemaError, match="newer than this graspdb"):
        Database(path)
    result = CliRunner().invoke(cli, ["parts", "--db", str(path)])
    assert result.exit_code == 2
    assert "newer than this graspdb" in result.output


def test_corrupt_and_foreign_files(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"definitely not sqlite" * 100)
    with pytest.raises(SchemaError, match="not a SQLite database|cannot read"):
        Database(junk)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE stuff (x)")
    with pytest.raises(SchemaError, match="not a graspdb database"):
        Database(other)
    with pytest.raises(SchemaError, match="no database at"):
        Database(tmp_path / "missing.sqlite")
