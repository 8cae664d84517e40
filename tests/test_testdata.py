"""``make testdata`` (python -m assets.make_testdata) reproduces the committed database."""

from __future__ import annotations

import hashlib
import sqlite3

import pytest

from assets.make_testdata import make_testdata
from tests.conftest import TEST_DB

pytestmark = pytest.mark.slow  # rebuilds the committed test database

TIMING = {"build_seconds"}  # wall-clock columns: not part of a row's identity


def dump(path) -> dict[str, str]:
    """Per table: sha256 of every row (timing columns left out), in primary-key order."""
    out = {}
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as conn:
        tables = [
            r[0]
            for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")
        ]
        for t in tables:
            cols = [r[1] for r in conn.execute(f"PRAGMA table_info({t})") if r[1] not in TIMING]
            h = hashlib.sha256()
            for row in conn.execute(f"SELECT {', '.join(cols)} FROM {t} ORDER BY rowid"):
                h.update(repr(row).encode())
            out[t] = h.hexdigest()
    return out


def test_committed_database_is_reproduced(tmp_path):
    fresh = make_testdata(tmp_path / "demo.sqlite")
    assert dump(fresh) == dump(TEST_DB)


def test_committed_database_holds_the_demo():
    with sqlite3.connect(f"file:{TEST_DB}?mode=ro", uri=True) as conn:
        names = sorted(r[0] for r in conn.execute("SELECT name FROM parts"))
        pairs = conn.execute("SELECT count(*) FROM assemblies").fetchone()[0]
        sets = sorted(
            conn.execute(
                "SELECT p.name, g.name FROM grasp_sets s JOIN parts p ON p.id = s.part_id "
                "JOIN grippers g ON g.id = s.gripper_id"
            )
        )
        placements = dict(
            conn.execute(
                "SELECT p.name, count(*) FROM placements pl JOIN parts p ON p.id = pl.part_id "
                "GROUP BY p.name"
            )
        )
    assert names == ["block", "l_block", "peg", "socket"]
    assert pairs == 3  # paper and regrasp for the Franka Hand, paper for the 2F-85
    both = ("panda_hand", "robotiq_2f85")
    assert sets == sorted(
        [(n, g) for n in ("block", "l_block") for g in both]
        + [("peg", "panda_hand"), ("socket", "panda_hand")]
    )
    assert placements["block"] == 6 and placements["l_block"] == 5
