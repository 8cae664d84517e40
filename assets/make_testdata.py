"""Build the small committed test database from the bundled assets.

    python -m assets.make_testdata tests/data/demo.sqlite     (make testdata)

It holds the four demo parts and the pairs of the bundled tasks, built with the
default parameters and seed 0, for each task's robot's gripper: the Franka Hand's
grasps of all four, the Robotiq 2F-85's of the paper's two (paper_gen3.toml;
regrasp_gen3.toml uses the same pair). ``tests/test_testdata.py`` checks that this
command reproduces the committed file's rows.
"""

from __future__ import annotations

import sys
from pathlib import Path

from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.robot.build import build_for_task

TASKS = Path(__file__).parent / "tasks"
# unreachable.toml uses the paper's pair, regrasp_gen3.toml paper_gen3.toml's
TASK_FILES = ("paper.toml", "regrasp.toml", "paper_gen3.toml")


def make_testdata(out: str | Path) -> Path:
    """(Re)build the test database at ``out``; returns its path."""
    out = Path(out)
    for suffix in ("", "-wal", "-shm"):
        Path(f"{out}{suffix}").unlink(missing_ok=True)
    with Database(out, create=True) as db:
        for name in TASK_FILES:
            build_for_task(db, load_task(TASKS / name))
        # Fold the WAL into the file so the committed database is one self-contained file.
        with db.engine.connect() as conn:
            conn.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    with Database(out) as db, db.engine.connect() as conn:
        conn.exec_driver_sql("PRAGMA journal_mode=DELETE")
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    path = make_testdata(argv[0] if argv else "tests/data/demo.sqlite")
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
