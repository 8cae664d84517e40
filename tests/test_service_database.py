"""planner.service.database.LiveDatabase: a replaced file is seen, none is held open."""

from __future__ import annotations

import os
import shutil

import pytest

from graspdb.errors import SchemaError
from graspdb.store import Database
from graspdb.store.report import parts_summary
from planner.service.database import LiveDatabase
from tests.conftest import TEST_DB


def _open_files() -> set[str]:
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            out.add(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:
            pass
    return out


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc")
def test_a_replaced_file_is_read_and_the_old_one_not_held(tmp_path):
    served = tmp_path / "served.sqlite"
    shutil.copy(TEST_DB, served)
    live = LiveDatabase(f"sqlite:///{served}")
    with live.use() as db:
        assert [p["name"] for p in parts_summary(db)] == ["block", "l_block", "peg", "socket"]
    assert not any(f.startswith(str(served)) for f in _open_files())  # nothing held

    # A rebuild written elsewhere and moved into place, as `mv new.sqlite served.sqlite`.
    new = tmp_path / "new.sqlite"
    Database(new, create=True).close()
    os.replace(new, served)
    with live.use() as db:
        assert parts_summary(db) == []
    assert live.reopened == 1

    served.unlink()
    with pytest.raises(SchemaError, match="gone"):
        with live.use():
            pass
    live.close()


def test_a_replacement_that_is_not_a_database_is_a_schema_error(tmp_path):
    served = tmp_path / "served.sqlite"
    shutil.copy(TEST_DB, served)
    live = LiveDatabase(str(served))
    junk = tmp_path / "junk"
    junk.write_bytes(b"not sqlite at all" * 100)
    os.replace(junk, served)
    with pytest.raises(SchemaError):
        with live.use():
            pass
    live.close()
