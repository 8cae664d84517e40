"""Local parallel builds (``graspdb.build.localpool.ForkExecutor``, ``graspdb build --jobs N``):
the rows, their ids and the order they are written in are a serial build's; an error in
a worker is the serial error; a worker that dies, or an interrupted build, leaves whole
parts and pairs only and no process behind."""

from __future__ import annotations

import os
import re
import sqlite3

import psutil
import pytest
from click.testing import CliRunner

import graspdb.build.fanout as fanout
import graspdb.build.localpool as localpool
from cli.main import cli
from graspdb.build.builder import build
from graspdb.build.catalogue import load_catalogue
from graspdb.build.localpool import ForkExecutor
from graspdb.build.partrows import BuildParams
from graspdb.errors import BuildError
from graspdb.store import Database
from tests.buildkit import box_catalogue, box_stl, check_consistent, json_lines
from tests.conftest import TASKS

pytestmark = pytest.mark.slow  # real builds on forked workers

SAMPLES = "300"


def raw_rows(db) -> dict[str, list[tuple]]:
    """Every table's rows with their ids, in rowid order (wall-clock build_seconds aside)."""
    out = {}
    with sqlite3.connect(db) as conn:
        names = conn.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")
        for (t,) in names.fetchall():
            cols = [r[1] for r in conn.execute(f"PRAGMA table_info({t})")]
            keep = [c for c in cols if c != "build_seconds"]
            out[t] = conn.execute(f"SELECT {', '.join(keep)} FROM {t} ORDER BY rowid").fetchall()
    return out


@pytest.fixture
def pools(monkeypatch):
    """The sizes of the pools the ForkExecutor forks (so a test sees it did fork)."""
    sizes: list[int] = []
    opened = ForkExecutor._open

    def spy(self, n):
        sizes.append(n)
        return opened(self, n)

    monkeypatch.setattr(ForkExecutor, "_open", spy)
    return sizes


def _build(*args) -> tuple[int, str]:
    res = CliRunner().invoke(cli, ["build", *map(str, args), "--samples", SAMPLES])
    return res.exit_code, res.output


def _no_times(text: str) -> str:
    return re.sub(r"in \d+\.\d+ s", "in T s", text)


def test_a_task_built_on_two_processes_stores_the_serial_rows_with_their_ids(
    tmp_path, pools, monkeypatch
):
    """paper.toml: the meshes loaded, then each part's pieces and rows, on two workers
    (the rows adopted by the part items), then the pair on one while the poses are
    checked here (adopted by the pair item)."""
    adopted = []
    given = localpool._given

    def spy(rows, *parts):
        adopted.append(rows)
        return given(rows, *parts)

    monkeypatch.setattr(localpool, "_given", spy)
    task = TASKS / "paper.toml"
    code, out1 = _build("--task", task, "--db", tmp_path / "s.sqlite", "--jobs", "1")
    assert code == 0, out1
    assert pools == [] and adopted == []  # --jobs 1: nothing forked, nothing ahead
    code, out2 = _build("--task", task, "--db", tmp_path / "p.sqlite", "--jobs", "2")
    assert code == 0, out2
    assert pools == [2, 2, 1], "the loads, the parts and the pair were not computed ahead"
    assert len(adopted) == 3, "the rows computed ahead (2 parts, the pair) were not used"
    assert _no_times(out1) == _no_times(out2)
    assert raw_rows(tmp_path / "s.sqlite") == raw_rows(tmp_path / "p.sqlite")


def test_a_rebuilt_task_part_is_computed_by_its_item_not_ahead(tmp_path, pools):
    """A part stored already (rebuilt with --force) is not computed ahead: its item may
    carry another gripper's grasps; the rows are a serial rebuild's."""
    task = TASKS / "paper.toml"
    for name in ("s", "p"):
        code, out = _build("--task", task, "--db", tmp_path / f"{name}.sqlite", "--jobs", "1")
        assert code == 0, out
    code, out1 = _build("--task", task, "--db", tmp_path / "s.sqlite", "--jobs", "1", "--force")
    assert code == 0, out1
    code, out2 = _build("--task", task, "--db", tmp_path / "p.sqlite", "--jobs", "2", "--force")
    assert code == 0, out2 and "rebuilt" in out2
    assert pools == [2, 2, 2]  # loads, pieces, then the parts' items
    assert raw_rows(tmp_path / "s.sqlite") == raw_rows(tmp_path / "p.sqlite")


def test_a_catalogue_built_on_two_processes_stores_the_serial_rows_in_order(tmp_path, pools):
    """4 boxes and 2 pairs: each pair is written once its parts are, as serially."""
    cat = box_catalogue(tmp_path / "boxes", 4, 2)
    code, out1 = _build("--pairs", cat, "--db", tmp_path / "s.sqlite", "--jobs", "1", "--json")
    assert code == 0, out1
    code, out2 = _build("--pairs", cat, "--db", tmp_path / "p.sqlite", "--jobs", "2", "--json")
    assert code == 0, out2
    assert pools == [2]
    order = [(x["kind"], x.get("name") or x.get("a")) for x in json_lines(out2)]
    assert order == [(x["kind"], x.get("name") or x.get("a")) for x in json_lines(out1)]
    assert raw_rows(tmp_path / "s.sqlite") == raw_rows(tmp_path / "p.sqlite")


def test_a_part_that_fails_in_a_worker_fails_as_in_a_serial_build(tmp_path, monkeypatch, pools):
    """The forked workers run the patched part build: box1 fails; its pair is not built."""
    rows = fanout.part_rows

    def failing(part, *a, **k):
        if part.name == "box1":
            raise BuildError("box1: no grasp survives (injected)")
        return rows(part, *a, **k)

    monkeypatch.setattr(fanout, "part_rows", failing)
    cat = box_catalogue(tmp_path / "boxes", 4, 2)
    code1, out1 = _build("--pairs", cat, "--db", tmp_path / "s.sqlite", "--jobs", "1")
    code2, out2 = _build("--pairs", cat, "--db", tmp_path / "p.sqlite", "--jobs", "2")
    assert pools == [2]
    assert code1 == code2 != 0
    assert "box1: failed: box1: no grasp survives (injected)" in out2
    assert _no_times(out1) == _no_times(out2)
    assert raw_rows(tmp_path / "s.sqlite") == raw_rows(tmp_path / "p.sqlite")


def test_a_bad_mesh_loaded_in_a_worker_is_the_serial_one_line_error(tmp_path, pools):
    """The second mesh is not a mesh: exit 2, the serial error line, nothing written."""
    box_stl(tmp_path / "a.stl", (0.04, 0.03, 0.02))
    (tmp_path / "b.stl").write_bytes(b"solid nothing\nendsolid nothing\n")
    text = (TASKS / "paper.toml").read_text()
    text = text.replace("../parts/l_block.stl", "a.stl").replace("../parts/block.stl", "b.stl")
    (tmp_path / "task.toml").write_text(text)
    task = tmp_path / "task.toml"
    code1, out1 = _build("--task", task, "--db", tmp_path / "s.sqlite", "--jobs", "1")
    code2, out2 = _build("--task", task, "--db", tmp_path / "p.sqlite", "--jobs", "2")
    assert pools == [2]
    assert code1 == code2 == 2
    assert out2 == out1 and len(out2.strip().splitlines()) == 1 and "b.stl" in out2
    for db in ("s.sqlite", "p.sqlite"):
        assert not (tmp_path / db).exists() or raw_rows(tmp_path / db).get("parts", []) == []


def test_a_refused_pose_stops_the_pair_computed_ahead_and_writes_nothing(tmp_path, pools):
    """The block inside the L: refused by the pose check, after the parts' rows and
    while their pair is computed ahead: the serial error, no worker left, no row."""
    text = (TASKS / "paper.toml").read_text().replace("../parts/", f"{TASKS.parent}/parts/")
    text = text.replace("xyz = [0.008, 0.0, 0.0205]", "xyz = [0.0, 0.0, 0.0]")
    (tmp_path / "task.toml").write_text(text)
    task = tmp_path / "task.toml"
    code1, out1 = _build("--task", task, "--db", tmp_path / "s.sqlite", "--jobs", "1")
    code2, out2 = _build("--task", task, "--db", tmp_path / "p.sqlite", "--jobs", "2")
    assert pools == [2, 2, 1]
    assert code1 == code2 == 2 and out1 == out2 and "interpenetrate" in out2, out2
    assert _children() == []
    for db in ("s.sqlite", "p.sqlite"):
        assert not (tmp_path / db).exists() or raw_rows(tmp_path / db).get("parts", []) == []


def _children() -> list[psutil.Process]:
    return [p for p in psutil.Process().children(recursive=True) if p.is_running()]


_PART_TASK = fanout.part_task


def dying(part, *a, **k):
    """part_task, but box1's kills its process (as a crash in a native library would);
    at module level: the pool sends a task's function by its name."""
    if part.name == "box1":
        os._exit(3)
    return _PART_TASK(part, *a, **k)


def test_a_worker_that_dies_is_reported_lost_and_what_is_written_is_whole(tmp_path, monkeypatch):
    monkeypatch.setattr(fanout, "part_task", dying)
    cat = box_catalogue(tmp_path / "boxes", 4, 2)
    code, out = _build("--pairs", cat, "--db", tmp_path / "p.sqlite", "--jobs", "2")
    assert code != 0
    assert "box1: failed: lost: the build process computing it died" in out
    assert "box0+box1: failed" in out
    check_consistent(tmp_path / "p.sqlite")
    assert _children() == []


def test_an_interrupted_build_writes_whole_groups_and_leaves_no_worker(tmp_path):
    cat = load_catalogue(box_catalogue(tmp_path / "boxes", 6, 3))
    seen = []

    def interrupt(rep) -> None:
        seen.append(rep)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with Database(tmp_path / "i.sqlite", create=True) as db:
        with pytest.raises(KeyboardInterrupt), ForkExecutor(2) as ex:
            build(db, cat.parts, cat.pairs, BuildParams(n_samples=int(SAMPLES)),
                  executor=ex, on_report=interrupt)  # fmt: skip
    assert len(seen) == 2
    assert check_consistent(tmp_path / "i.sqlite")["parts"] >= 1
    assert _children() == []


def test_jobs_is_checked_before_anything_is_built(tmp_path):
    code, out = _build("--task", TASKS / "paper.toml", "--db", tmp_path / "x.sqlite",
                       "--jobs", "0")  # fmt: skip
    assert code == 2 and "--jobs must be at least 1, got 0" in out
    code, out = _build("--task", TASKS / "paper.toml", "--db", tmp_path / "x.sqlite",
                       "--jobs", "2", "--workers", "2")  # fmt: skip
    assert code == 2 and "--jobs" in out
    assert not (tmp_path / "x.sqlite").exists()
    assert localpool.available_cpus() >= 1
