"""Array packing and the store's transactional behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from graspdb.errors import BuildError, SchemaError
from graspdb.store.arrays import (
    pack,
    pack_each,
    pack_positions,
    unpack,
    unpack_many,
    unpack_positions,
)


def test_pack_roundtrip_explicit_dtype():
    a = np.arange(12, dtype=np.float64).reshape(4, 3) / 7
    blob = pack(a, "<f8")
    assert len(blob) == 96
    assert np.array_equal(unpack(blob, "<f8", (4, 3)), a)
    faces = np.array([[0, 1, 2], [2, 3, 0]])
    assert np.array_equal(unpack(pack(faces, "<i4"), "<i4", (2, 3)), faces)
    stacked = unpack_many([pack(np.eye(4) * k, "<f8") for k in range(3)], "<f8", (4, 4))
    assert stacked.shape == (3, 4, 4) and stacked[2, 0, 0] == 2


def test_pack_each_is_pack_of_each_row():
    a = np.arange(3 * 16, dtype=np.float32).reshape(3, 4, 4) - 5.5
    assert pack_each(a, "<f8") == [pack(x, "<f8") for x in a]
    assert pack_each(np.zeros((0, 4, 4)), "<f8") == []


def test_grasp_positions_pack_unique_ascending_and_are_checked_on_read():
    n, blob = pack_positions(np.array([7, 2, 7, 0]), 8)
    assert n == 3 and unpack_positions(blob, n, 8).tolist() == [0, 2, 7]
    assert pack_positions([], 0) == (0, b"")
    for bad in ([7], [-1, 2]):
        with pytest.raises(BuildError, match="candidate 3 names a grasp outside the set of 7"):
            pack_positions(bad, 7, "candidate 3")
    with pytest.raises(SchemaError, match="outside a set of 7"):
        unpack_positions(blob, n, 7)
    with pytest.raises(SchemaError, match="corrupt array"):
        unpack_positions(blob, n + 1, 8)


def test_unpack_rejects_corrupt_bytes():
    with pytest.raises(SchemaError, match="corrupt array column"):
        unpack(b"\x00" * 10, "<f8", (4, 4))
    with pytest.raises(SchemaError, match="corrupt array column"):
        unpack_many([b"\x00" * 128, b"\x00" * 8], "<f8", (4, 4))


def test_bulk_reads_through_sqlite3_match_sqlalchemy(demo_db):
    """fetch_rows (the online path's bulk reads) returns what SQLAlchemy does, bound
    parameters (a filter, a coalesce default) and blobs included."""
    from sqlalchemy import func, select

    from graspdb.store import models as m
    from graspdb.store.db import fetch_rows

    with demo_db.session() as s:
        set_id = s.execute(select(func.min(m.Grasp.grasp_set_id))).scalar_one()
        stmt = (
            select(m.Grasp.idx, func.coalesce(m.Grasp.clearance, 0.25), m.Grasp.hand_in_part)
            .where(m.Grasp.grasp_set_id == set_id, m.Grasp.width > 0.001)
            .order_by(m.Grasp.idx)
        )
        raw = fetch_rows(s, stmt)
        assert raw and all(type(r) is tuple for r in raw)
        assert raw == [tuple(r) for r in s.execute(stmt).all()]
        assert isinstance(raw[0][2], bytes) and len(raw[0][2]) == 128


def test_bulk_inserts_through_sqlite3_are_in_the_sessions_transaction(demo_db):
    """insert_rows writes plain tuples in the caller's transaction: rolled back with it,
    committed with it; an unknown column is refused before anything is written."""
    from sqlalchemy import func, select

    from graspdb.store import models as m
    from graspdb.store.db import insert_rows

    def n_grippers():
        with demo_db.session() as s:
            return s.execute(select(func.count()).select_from(m.Gripper)).scalar_one()

    before = n_grippers()
    cols = ("name", "digest", "spec_json")
    row = ("test_gripper", "0" * 64, "{}")
    with pytest.raises(RuntimeError), demo_db.transaction() as s:
        insert_rows(s, m.Gripper.__table__, cols, [row])
        raise RuntimeError("interrupted")
    assert n_grippers() == before
    with pytest.raises(ValueError, match="no column 'colour'"), demo_db.transaction() as s:
        insert_rows(s, m.Gripper.__table__, ("name", "colour"), [("x", "red")])
    with demo_db.transaction() as s:
        insert_rows(s, m.Gripper.__table__, cols, [row])
    assert n_grippers() == before + 1


def test_cursor_reads_match_the_orm_rows(demo_db):
    """graspdb.store.reads (the online path, plain SQL on sqlite3) reads what the ORM's
    mapped rows hold: parts, grasp sets, grasps, placements and candidates."""
    import numpy as np
    from sqlalchemy import select

    from graspdb.store import models as m
    from graspdb.store import reads

    with demo_db.read() as c, demo_db.session() as s:
        parts = reads.list_parts(c)
        assert [p.name for p in parts] == sorted(s.scalars(select(m.Part.name)))
        for rec in parts:
            row = s.get(m.Part, rec.id)
            assert (rec.geometry_sha256, rec.build_key, rec.n_placements) == (
                row.geometry_sha256,
                row.build_key,
                row.n_placements,
            )
            assert rec.vertices.shape == (row.n_vertices, 3)
            assert reads.find_part(c, sha256=rec.geometry_sha256[:10]).id == rec.id
            for gs in rec.grasp_sets:
                g = reads.read_grasps(c, gs.id)
                orm = s.scalars(
                    select(m.Grasp).where(m.Grasp.grasp_set_id == gs.id).order_by(m.Grasp.idx)
                ).all()
                assert len(g) == gs.n_grasps == len(orm) > 0
                assert g.ids.tolist() == [x.id for x in orm]
                assert np.array_equal(g.width, [x.width for x in orm])
                p = reads.read_placements(c, rec.id, g)
                assert len(p) == rec.n_placements and all(len(x) <= len(g) for x in p.grasps)
        for asm in reads.list_assemblies(c):
            cands = reads.read_candidates(c, asm.id)
            orm = s.scalars(
                select(m.AssemblyCandidate)
                .where(m.AssemblyCandidate.assembly_id == asm.id)
                .order_by(m.AssemblyCandidate.idx)
            ).all()
            assert [str(x.status) for x in cands] == [x.status for x in orm]
            assert [x.score for x in cands] == [x.score for x in orm]


def test_a_read_block_sees_one_snapshot(demo_db):
    """Database.read holds one read transaction: a write committed meanwhile is seen by
    the next block, not by the open one."""
    import sqlite3

    path = demo_db.url.removeprefix("sqlite:///")
    with demo_db.read() as c:
        before = c.execute("SELECT count(*) FROM grippers").fetchone()[0]
        other = sqlite3.connect(path)
        other.execute("INSERT INTO grippers (name, digest, spec_json) VALUES ('x', 'y', '{}')")
        other.commit()
        other.close()
        assert c.execute("SELECT count(*) FROM grippers").fetchone()[0] == before
    with demo_db.read() as c:
        assert c.execute("SELECT count(*) FROM grippers").fetchone()[0] == before + 1


def test_a_read_inside_a_read_is_the_outer_one(demo_db):
    """A nested Database.read (same thread) is the outer block's connection and snapshot;
    another thread's read is its own; after the outer block the next read is a new
    connection that sees what was committed meanwhile."""
    import sqlite3
    import threading

    path = demo_db.url.removeprefix("sqlite:///")
    with demo_db.read() as outer:
        before = outer.execute("SELECT count(*) FROM grippers").fetchone()[0]
        other = sqlite3.connect(path)
        other.execute("INSERT INTO grippers (name, digest, spec_json) VALUES ('x', 'y', '{}')")
        other.commit()
        other.close()
        with demo_db.read() as inner:
            assert inner is outer
            assert inner.execute("SELECT count(*) FROM grippers").fetchone()[0] == before
        seen = []

        def elsewhere():
            with demo_db.read() as c:
                seen.append((c is outer, c.execute("SELECT count(*) FROM grippers").fetchone()[0]))

        t = threading.Thread(target=elsewhere)
        t.start()
        t.join()
        assert seen == [(False, before + 1)]
        assert outer.execute("SELECT count(*) FROM grippers").fetchone()[0] == before
    with demo_db.read() as again:
        assert again is not outer
        assert again.execute("SELECT count(*) FROM grippers").fetchone()[0] == before + 1
    with pytest.raises(sqlite3.ProgrammingError):  # the outer block closed its connection
        outer.execute("SELECT 1")
