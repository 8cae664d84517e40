"""The Alembic migrations build the schema; models and migrations agree; versions guarded."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from click.testing import CliRunner

from cli.main import cli
from graspdb.errors import SchemaError
from graspdb.store import Database, count_rows
from graspdb.store.db import current_revision, known_revisions, make_engine, migrate
from graspdb.store.models import Base
from tests.conftest import ASSETS

pytestmark = pytest.mark.slow  # real builds on migrated databases


def test_models_match_migrations(tmp_db):
    with tmp_db.engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True})
        diff = compare_metadata(ctx, Base.metadata)
    assert diff == []


def test_revision_chain_read_from_the_files_agrees_with_alembic(tmp_db):
    from alembic.script import ScriptDirectory

    from graspdb.store.db import _alembic_config

    script = ScriptDirectory.from_config(_alembic_config(tmp_db.engine))
    known, head = known_revisions()
    assert head == script.get_current_head()
    assert sorted(known) == sorted(r.revision for r in script.walk_revisions())


def test_new_database_is_at_head_with_wal_and_foreign_keys(tmp_db):
    _, head = known_revisions(tmp_db.engine)
    assert current_revision(tmp_db.engine) == head
    with tmp_db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1


def _at_revision(path, rev, step=command.upgrade):
    engine = make_engine(f"sqlite:///{path}")
    migrate(engine, step, rev)
    engine.dispose()


def _first_gripper_only(path) -> None:
    """Down to 0005 and back: the demo database keeps its Franka Hand grasps only (0005
    has one gripper a part), so older revisions can be compared row for row."""
    _at_revision(path, "0005_piece_fidelity", command.downgrade)
    _at_revision(path, "head")


def test_older_database_is_refused_then_upgraded(tmp_path):
    path = tmp_path / "old.sqlite"
    _at_revision(path, "0001_parts")
    with pytest.raises(SchemaError, match="older than this graspdb.*graspdb db upgrade"):
        Database(path)
    result = CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)])
    assert result.exit_code == 0, result.output
    assert f"0001_parts -> {known_revisions()[1]}" in result.output
    Database(path).close()  # now accepted


@pytest.mark.parametrize("name", ["50%,10%.sqlite", "a%20b,c.sqlite", "q?x#y.sqlite"])
def test_a_path_with_percent_comma_or_url_characters(tmp_path, name):
    """'%' and ',' in a file name (Alembic's configparser read '%25' as interpolation and
    crashed) and '%20', '?', '#' (a path is not a URL: no decoding, no query) are kept."""
    folder = tmp_path / "dir%,1"
    path = folder / name
    with Database(path, create=True) as db:
        assert current_revision(db.engine) == known_revisions()[1]
        assert db.engine.url.database == str(path)
    assert sorted(p.name for p in folder.iterdir() if p.suffix == ".sqlite") == [name]
    Database(path).close()  # reopened: the schema check reads the same file
    old = folder / f"old {name}"
    _at_revision_url(Database(old, create=True, check=False).engine, "0001_parts")
    result = CliRunner().invoke(cli, ["db", "upgrade", "--db", str(old)])
    assert result.exit_code == 0, result.output
    assert f"0001_parts -> {known_revisions()[1]}" in result.output
    Database(old).close()


def _at_revision_url(engine, rev) -> None:
    migrate(engine, command.upgrade, rev)
    engine.dispose()


def test_newer_database_is_refused(tmp_path, tmp_db):
    path = tmp_path / "test.sqlite"
    tmp_db.close()
    conn = sqlite3.connect(path)
    with conn:
        conn.execute("UPDATE alembic_version SET version_num = '9999_future'")
    conn.execute("PRAGMA journal_mode=DELETE")  # as another tool may leave it
    conn.close()
    before = path.read_bytes()
    with pytest.raises(SchemaError, match="newer than this graspdb"):
        Database(path)
    for args in (["parts"], ["build", str(ASSETS / "parts" / "block.stl")], ["db", "upgrade"]):
        result = CliRunner().invoke(cli, [*args, "--db", str(path)])
        assert result.exit_code == 2
        assert "newer than this graspdb" in result.output
    # refused and left as it was, to the byte (not even switched to the WAL journal)
    assert path.read_bytes() == before


def test_corrupt_and_foreign_files(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"definitely not sqlite" * 100)
    with pytest.raises(SchemaError, match="not a SQLite database|cannot read"):
        Database(junk)
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE stuff (x)")
    before = other.read_bytes()
    with pytest.raises(SchemaError, match="not a graspdb database"):
        Database(other)
    assert other.read_bytes() == before
    with pytest.raises(SchemaError, match="no database at"):
        Database(tmp_path / "missing.sqlite")


def test_upgrade_keeps_data_and_old_parts_still_plan(tmp_path, monkeypatch):
    """A database with parts at 0002 (no source bytes) upgrades and still plans a task
    that names stored parts: the mesh is exported from the stored geometry."""
    import shutil

    import planner
    from graspdb.parts.task import parse_task
    from planner import Options
    from tests.conftest import TEST_DB, run_check_plan

    path = tmp_path / "old.sqlite"
    shutil.copy(TEST_DB, path)
    _first_gripper_only(path)
    with Database(path) as db, db.session() as s:
        before = count_rows(s)
    _at_revision(path, "0002_assemblies", command.downgrade)
    with pytest.raises(SchemaError, match="older"):
        Database(path)
    assert CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)]).exit_code == 0
    with Database(path) as db, db.session() as s:
        assert count_rows(s) == before  # the table rebuilds lost no dependent rows
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    task = parse_task(
        {
            "format": "graspdb-task/1",
            "table": {"height": 0.0, "center": [0.5, 0.0], "size": [1.0, 1.2]},
            "parts": {
                "A": {"part": "l_block", "initial": {"xyz": [0.45, -0.25, 0], "rpy": [0, 0, 0.3]}},
                "B": {"part": "block", "initial": {"xyz": [0.45, 0.25, 0], "rpy": [0, 0, 0]}},
            },
            "assembly": {"relative": {"xyz": [0.008, 0, 0.0205], "rpy": [0, 0, 0]}, "at": [0.5, 0]},
        }
    )
    with Database(path) as db:
        plan = planner.plan(db, task, Options(seed=0)).document
    assert plan["status"] == "found"
    assert plan["parts"]["A"]["mesh"].endswith(".stl")
    rep = run_check_plan(plan, tmp_path, require_timed=True)
    assert rep["exit"] == 0, rep


def test_0004_repair_report_upgrade_and_downgrade(tmp_path):
    """0003 -> 0004 adds parts.repair_json (NULL for old parts, shown as not recorded);
    0004 -> 0003 drops it and keeps every row."""
    import shutil

    from tests.conftest import TEST_DB

    path = tmp_path / "old.sqlite"
    shutil.copy(TEST_DB, path)
    _first_gripper_only(path)
    with Database(path) as db, db.session() as s:
        before = count_rows(s)
    with sqlite3.connect(path) as conn:
        stored = dict(conn.execute("SELECT name, repair_json FROM parts"))
    assert all(v is not None for v in stored.values())  # built at head: a report each
    _at_revision(path, "0003_part_source_bytes", command.downgrade)
    with sqlite3.connect(path) as conn:
        cols = [r[1] for r in conn.execute("PRAGMA table_info(parts)")]
    assert "repair_json" not in cols and "source_bytes" in cols
    assert CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)]).exit_code == 0
    with Database(path) as db, db.session() as s:
        assert count_rows(s) == before
    with sqlite3.connect(path) as conn:
        assert {r[0] for r in conn.execute("SELECT repair_json FROM parts")} == {None}
    out = CliRunner().invoke(cli, ["show", "block", "--db", str(path)]).output
    assert "repair: not recorded" in out
    d = CliRunner().invoke(cli, ["show", "block", "--db", str(path), "--json"]).output
    assert '"repair": null' in d


def test_0005_piece_fidelity_upgrade_and_downgrade(tmp_path):
    """0004 -> 0005 adds parts.pieces_method / _excess / _deficit (NULL for old parts,
    shown as not measured); 0005 -> 0004 drops them and keeps every row."""
    import shutil

    from tests.conftest import TEST_DB

    path = tmp_path / "old.sqlite"
    shutil.copy(TEST_DB, path)
    _first_gripper_only(path)
    with Database(path) as db, db.session() as s:
        before = count_rows(s)
    with sqlite3.connect(path) as conn:
        stored = conn.execute("SELECT pieces_method, pieces_excess FROM parts").fetchall()
    assert stored and all(m is not None and e is not None for m, e in stored)
    _at_revision(path, "0004_part_repair", command.downgrade)
    with sqlite3.connect(path) as conn:
        cols = [r[1] for r in conn.execute("PRAGMA table_info(parts)")]
    assert "pieces_excess" not in cols and "repair_json" in cols
    assert CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)]).exit_code == 0
    with Database(path) as db, db.session() as s:
        assert count_rows(s) == before
    out = CliRunner().invoke(cli, ["show", "socket", "--db", str(path)]).output
    assert "error not measured" in out


def test_0006_grasp_sets_upgrade_and_downgrade(tmp_path):
    """At 0006 a part holds grasps for two grippers and a pair candidates for both;
    0006 -> 0005 keeps each part's first set (the Franka Hand's) and drops the others
    with their pairs, every foreign key intact; 0005 -> 0006 makes each part's grasps
    its one set again, and the Franka Hand's rows are what they were."""
    import shutil

    from tests.conftest import TEST_DB

    path = tmp_path / "two.sqlite"
    shutil.copy(TEST_DB, path)

    def grippers_and_rows():
        with sqlite3.connect(path) as conn:
            sets = sorted(
                conn.execute(
                    "SELECT p.name, g.name, s.n_grasps FROM grasp_sets s JOIN parts p ON "
                    "p.id = s.part_id JOIN grippers g ON g.id = s.gripper_id"
                )
            )
            pairs = sorted(
                conn.execute(
                    "SELECT pa.name, pb.name, g.name, a.n_candidates FROM assemblies a "
                    "JOIN parts pa ON pa.id = a.part_a_id JOIN parts pb ON pb.id = a.part_b_id "
                    "JOIN grippers g ON g.id = a.gripper_id"
                )
            )
            grasps = conn.execute(
                "SELECT count(*), total(g.width) FROM grasps g JOIN grasp_sets s ON "
                "s.id = g.grasp_set_id JOIN grippers r ON r.id = s.gripper_id "
                "WHERE r.name = 'panda_hand'"
            ).fetchone()
        return sets, pairs, grasps

    sets, pairs, panda = grippers_and_rows()
    assert {g for _, g, _ in sets} == {"panda_hand", "robotiq_2f85"}
    assert {g for *_, g, _ in pairs} == {"panda_hand", "robotiq_2f85"}
    _at_revision(path, "0005_piece_fidelity", command.downgrade)
    with sqlite3.connect(path) as conn:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        assert "grasp_sets" not in tables
        cols = {r[1] for r in conn.execute("PRAGMA table_info(grasps)")}
        assert "gripper_id" in cols and "grasp_set_id" not in cols
        kept = dict(
            conn.execute(
                "SELECT p.name, g.name FROM parts p JOIN grippers g ON g.id = p.gripper_id"
            )
        )
        assert set(kept.values()) == {"panda_hand"}
        n_pairs = conn.execute("SELECT count(*) FROM assemblies").fetchone()[0]
        n_grasps = conn.execute("SELECT count(*), total(width) FROM grasps").fetchone()
        n_links = conn.execute("SELECT sum(n_grasps) FROM placements").fetchone()[0]
        assert conn.execute("SELECT count(*) FROM placement_grasps").fetchone()[0] == n_links
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    assert n_pairs == sum(g == "panda_hand" for *_, g, _ in pairs)
    assert n_grasps == panda
    assert CliRunner().invoke(cli, ["db", "upgrade", "--db", str(path)]).exit_code == 0
    sets2, pairs2, panda2 = grippers_and_rows()
    assert sets2 == [s for s in sets if s[1] == "panda_hand"]
    assert pairs2 == [p for p in pairs if p[2] == "panda_hand"]
    assert panda2 == panda
    with Database(path) as db, db.session() as s:
        rows = count_rows(s)
    assert rows["grasp_sets"] == rows["parts"] == 4


def test_0008_packed_grasp_lists_downgrade_and_upgrade(tmp_path):
    """0008 -> 0007 expands every packed list into one row per grasp (placement_grasps,
    candidate_grasps), foreign keys intact; 0007 -> 0008 packs them again, and the
    database holds exactly the rows it held (ids aside)."""
    import shutil

    from bench.dbcontent import contents
    from tests.conftest import TEST_DB

    path = tmp_path / "packed.sqlite"
    shutil.copy(TEST_DB, path)
    before = contents(path)
    with sqlite3.connect(path) as conn:
        n_place = conn.execute("SELECT total(n_grasps) FROM placement_grasps").fetchone()[0]
        n_cand = conn.execute(
            "SELECT total(n_other_grasps + n_base_grasps) FROM assembly_candidates"
        ).fetchone()[0]
    assert n_place > 1000 and n_cand > 1000
    _at_revision(path, "0007_disassembly", command.downgrade)
    with sqlite3.connect(path) as conn:
        assert [r[1] for r in conn.execute("PRAGMA table_info(placement_grasps)")] == [
            "placement_id",
            "grasp_id",
        ]
        assert conn.execute("SELECT count(*) FROM placement_grasps").fetchone()[0] == n_place
        assert conn.execute("SELECT count(*) FROM candidate_grasps").fetchone()[0] == n_cand
        # Every link names a grasp of the right part: the candidate's base or other part.
        wrong = conn.execute(
            "SELECT count(*) FROM candidate_grasps l JOIN assembly_candidates c ON "
            "c.id = l.candidate_id JOIN assemblies a ON a.id = c.assembly_id JOIN grasps g ON "
            "g.id = l.grasp_id WHERE g.part_id != CASE WHEN (l.role = 'base') = (c.base = 'A') "
            "THEN a.part_a_id ELSE a.part_b_id END"
        ).fetchone()[0]
        assert wrong == 0
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    _at_revision(path, "head")
    assert contents(path) == before


def test_a_corrupt_grasp_list_is_refused(demo_db):
    """A packed list (placement or candidate) of the wrong length, or naming a grasp
    outside its set, raises SchemaError when read (never an index error later)."""
    from graspdb.store import get_part, read_grasps, read_placements

    with demo_db.session() as s:
        rec = get_part(s, "block")
        grasps = read_grasps(s, rec.grasp_set("panda_hand").id)
        n = len(grasps)
    with demo_db.engine.begin() as conn:
        conn.exec_driver_sql(
            "UPDATE placement_grasps SET grasps = ? WHERE grasp_set_id = ? AND placement_id = "
            "(SELECT min(placement_id) FROM placement_grasps WHERE grasp_set_id = ?)",
            (np.array([0, n], dtype="<i4").tobytes(), grasps.set_id, grasps.set_id),
        )
    with demo_db.session() as s, pytest.raises(SchemaError, match="corrupt"):
        read_placements(s, rec.id, grasps)
    with demo_db.engine.begin() as conn:
        conn.exec_driver_sql("UPDATE placement_grasps SET n_grasps = n_grasps + 1")
    with demo_db.session() as s, pytest.raises(SchemaError, match="corrupt"):
        read_placements(s, rec.id, grasps)
    from graspdb.store import get_assembly, read_candidates

    with demo_db.engine.begin() as conn:
        conn.exec_driver_sql(
            "UPDATE assembly_candidates SET other_grasps = ?, n_other_grasps = 1",
            (np.array([10**6], dtype="<i4").tobytes(),),
        )
    with demo_db.session() as s, pytest.raises(SchemaError, match="outside a set"):
        read_candidates(s, get_assembly(s, "l_block", "block").id)
