"""``graspdb db check``: is a database file sound? SQLite's own checks and ours.

The file is opened read-only (SQLite's ``mode=ro``: nothing is written, not even the
WAL switch a normal open makes), then:

- ``PRAGMA integrity_check``: pages, indexes, free list;
- ``PRAGMA foreign_key_check``: rows whose parent is missing;
- the schema revision against this code's migrations;
- our invariants, which SQLite cannot see: every packed grasp list (a placement's
  grasps on the table, a candidate's grasps of either part) has the byte length its
  count says and holds ascending indices within its grasp set; every grasp set has the
  grasps it counts; every pair's parts and gripper are present.

Returns a report of what was checked and every problem found (capped per kind).
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspdb.errors import ReadOnlyDatabaseError, SchemaError
from graspdb.store.db import known_revisions, read_only_wal

MAX_LISTED = 20  # problems listed per check (the count is always exact)


@dataclass
class CheckReport:
    path: str
    revision: str | None = None
    head: str | None = None
    empty: bool = False  # no tables at all: created, never committed to
    checked: dict[str, int] = field(default_factory=dict)  # what -> rows checked
    problems: dict[str, list[str]] = field(default_factory=dict)  # check -> findings
    counts: dict[str, int] = field(default_factory=dict)  # check -> number of findings

    @property
    def ok(self) -> bool:
        return not any(self.counts.values())

    def add(self, check: str, problem: str) -> None:
        self.counts[check] = self.counts.get(check, 0) + 1
        listed = self.problems.setdefault(check, [])
        if len(listed) < MAX_LISTED:
            listed.append(problem)


def check_database(path: str | Path) -> CheckReport:
    """Check the SQLite file ``path`` (read-only). SchemaError if it is not a SQLite
    database or has none of our tables; problems inside are in the report."""
    path = Path(path)
    if not path.is_file():
        raise SchemaError(f"{path}: no database file there")
    report = CheckReport(str(path))
    try:
        con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=30)
    except sqlite3.Error as exc:
        raise SchemaError(f"{path}: cannot open read-only ({exc})") from None
    try:
        _sqlite_checks(con, report)
        _revision(con, report)
        if report.revision is not None:
            _invariants(con, report)
    except sqlite3.DatabaseError as exc:
        report.add("readable", f"reading stopped: {' '.join(str(exc).split())}")
    finally:
        con.close()
    return report


def _sqlite_checks(con: sqlite3.Connection, report: CheckReport) -> None:
    try:
        rows = con.execute("PRAGMA integrity_check").fetchall()
    except sqlite3.DatabaseError as exc:
        msg = " ".join(str(exc).split())
        if "not a database" in msg or "file is not" in msg:
            raise SchemaError(f"{report.path} is not a SQLite database ({msg})") from None
        if "readonly" in msg:  # nothing checked: not a problem of the file's contents
            raise ReadOnlyDatabaseError(read_only_wal(report.path)) from None
        raise
    report.checked["integrity_check"] = 1
    for (line,) in rows:
        if line != "ok":
            report.add("integrity_check", line)
    fks = con.execute("PRAGMA foreign_key_check").fetchall()
    report.checked["foreign_key_check"] = 1
    for table, rowid, parent, _ in fks:
        report.add("foreign_key_check", f"{table} row {rowid}: no {parent} row it refers to")


def _revision(con: sqlite3.Connection, report: CheckReport) -> None:
    known, head = known_revisions()
    report.head = head
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not tables:  # sound, as a build SIGKILLed before its first commit leaves it
        report.empty = True
        return
    if "alembic_version" not in tables:
        raise SchemaError(
            f"{report.path} is not a graspdb database (no alembic_version table; tables: "
            f"{sorted(tables)[:8]})"
        )
    row = con.execute("SELECT version_num FROM alembic_version").fetchone()
    report.revision = row[0] if row else None
    if report.revision not in known:
        report.add("schema", f"revision {report.revision!r} is not one this code knows")
        report.revision = None  # our invariants assume a schema we know
    elif report.revision != head:
        report.add(
            "schema", f"revision {report.revision} is older than {head}: run 'graspdb db upgrade'"
        )


def _indices(blob: bytes, n: int, limit: int | None, what: str, report: CheckReport) -> None:
    if blob is None or len(blob) != 4 * n:
        got = "NULL" if blob is None else f"{len(blob)} bytes"
        report.add("grasp lists", f"{what}: {got} for {n} grasps (expected {4 * n} bytes)")
        return
    idx = np.frombuffer(blob, dtype="<i4")
    if n and (np.diff(idx) <= 0).any():
        report.add("grasp lists", f"{what}: indices not strictly ascending")
    if n and limit is not None and (idx.min() < 0 or idx.max() >= limit):
        report.add(
            "grasp lists",
            f"{what}: index {int(idx.max() if idx.max() >= limit else idx.min())} outside "
            f"the grasp set's 0..{limit - 1}",
        )
    if limit is None:
        report.add("grasp lists", f"{what}: its grasp set is missing")


def _invariants(con: sqlite3.Connection, report: CheckReport) -> None:
    sets = {
        sid: (part, gripper, n)
        for sid, part, gripper, n in con.execute(
            "SELECT id, part_id, gripper_id, n_grasps FROM grasp_sets"
        )
    }
    by_part_gripper = {(part, gripper): n for part, gripper, n in sets.values()}
    counted = dict(con.execute("SELECT grasp_set_id, count(*) FROM grasps GROUP BY grasp_set_id"))
    for sid, (_, _, n) in sets.items():
        if counted.get(sid, 0) != n:
            report.add("grasp sets", f"grasp set {sid}: says {n} grasps, has {counted.get(sid, 0)}")
    report.checked["grasp sets"] = len(sets)

    rows = con.execute("SELECT placement_id, grasp_set_id, n_grasps, grasps FROM placement_grasps")
    n_rows = 0
    for pid, sid, n, blob in rows:
        limit = sets[sid][2] if sid in sets else None
        _indices(blob, n, limit, f"placement {pid} (grasp set {sid})", report)
        n_rows += 1
    report.checked["placement grasp lists"] = n_rows

    parts = {r[0] for r in con.execute("SELECT id FROM parts")}
    grippers = {r[0] for r in con.execute("SELECT id FROM grippers")}
    pairs = {}
    for aid, a, b, g in con.execute("SELECT id, part_a_id, part_b_id, gripper_id FROM assemblies"):
        pairs[aid] = (a, b, g)
        for role, pid in (("A", a), ("B", b)):
            if pid not in parts:
                report.add("pairs", f"pair {aid}: its part {role} (id {pid}) is missing")
        if g not in grippers:
            report.add("pairs", f"pair {aid}: its gripper (id {g}) is missing")
    report.checked["pairs"] = len(pairs)

    n_rows = 0
    for cid, aid, base, n_o, other, n_b, base_g in con.execute(
        "SELECT id, assembly_id, base, n_other_grasps, other_grasps, n_base_grasps, "
        "base_grasps FROM assembly_candidates"
    ):
        n_rows += 1
        if aid not in pairs:
            report.add("pairs", f"candidate {cid}: its pair {aid} is missing")
            continue
        a, b, g = pairs[aid]
        base_part, other_part = (a, b) if base == "A" else (b, a)
        where = f"pair {aid} candidate {cid}"
        _indices(other, n_o, by_part_gripper.get((other_part, g)), f"{where} other", report)
        _indices(base_g, n_b, by_part_gripper.get((base_part, g)), f"{where} base", report)
    report.checked["candidate grasp lists"] = n_rows
