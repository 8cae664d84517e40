"""Task files: every bad input is a one-line error and exit status 2."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from graspdb.errors import PoseError, TaskError
from graspdb.parts.task import load_task, parse_pose, rpy_matrix
from tests.conftest import PARTS, TASKS, TEST_DB, db_content

PAPER = (TASKS / "paper.toml").read_text()


def _task(tmp_path, text: str) -> Path:
    path = tmp_path / "task.toml"
    path.write_text(text.replace('"../parts/', f'"{PARTS}/'))
    return path


def test_bundled_tasks_parse():
    for name in ("paper", "regrasp", "unreachable"):
        task = load_task(TASKS / f"{name}.toml")
        assert [p.name for p in task.parts] == ["A", "B"]
        assert all(p.mesh.is_absolute() and p.mesh.is_file() for p in task.parts)
        assert task.raw["parts"]["A"]["mesh"] == str(task.parts[0].mesh)
    assert len(load_task(TASKS / "regrasp.toml").obstacles) == 2


def test_rpy_is_urdf_convention():
    R = rpy_matrix([0.1, 0.2, 0.3])
    c, s = np.cos, np.sin
    Rz = np.array([[c(0.3), -s(0.3), 0], [s(0.3), c(0.3), 0], [0, 0, 1]])
    Ry = np.array([[c(0.2), 0, s(0.2)], [0, 1, 0], [-s(0.2), 0, c(0.2)]])
    Rx = np.array([[1, 0, 0], [0, c(0.1), -s(0.1)], [0, s(0.1), c(0.1)]])
    assert np.allclose(R, Rz @ Ry @ Rx)
    q = parse_pose({"xyz": [0, 0, 0], "quat": [np.cos(0.15), 0, 0, np.sin(0.15)]}, "p")
    assert np.allclose(q[:3, :3], rpy_matrix([0, 0, 0.3]))


@pytest.mark.parametrize(
    "old, new, match",
    [
        ('format = "graspdb-task/1"', 'format = "graspdb-task/3"', "unknown task format"),
        ('format = "graspdb-task/1"', 'format = "graspdb-task/2"', "parts.A.assembled is missing"),
        ("rpy = [0.0, 0.0, 0.3]", "rpy = [0.0, 0.0, nan]", "not a finite number"),
        ("rpy = [0.0, 0.0, 0.3]", "quat = [1.0, 0.5, 0.0, 0.0]", "norm is .* not 1"),
        ("rpy = [0.0, 0.0, 0.3]", "rpy = [0.0, 0.0]", "expected a list of 3 numbers"),
        (
            'model = "panda"',
            'model = "ur5"',
            "unknown robot.model 'ur5'; known models: 'gen3_robotiq_2f85' or 'panda'",
        ),
        (
            "xyz = [0.45, -0.25, 0.0]",
            "xyz = [0.45, -0.25, 0.01]",
            "part A's initial pose does not rest on the table: its lowest point is 10.00 mm above",
        ),
        (
            "xyz = [0.45, 0.25, 0.0], rpy = [0.0, 0.0, 0.0]",
            "xyz = [0.45, 0.25, 0.0], rpy = [0.0, 1.2, 0.0]",
            "part B's initial pose does not rest",
        ),
        ('mesh    = "../parts/block.stl"', 'mesh    = "nope.stl"', "parts.B.mesh: no file"),
        ("size   = [1.0, 1.2]", "size   = [1.0, -1.2]", "table.size must be positive"),
        ("[assembly]", "[assemblyx]", r"missing \[assembly\] table"),
        ("at       = [0.5, 0.0]", "at       = [0.5, 0.0]\n[parts.C]\nmesh = 'x'", "exactly two"),
    ],
)
def test_bad_tasks_one_line_exit_2(tmp_path, old, new, match):
    assert old in PAPER
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    path = _task(tmp_path, PAPER.replace(old, new, 1))
    res = CliRunner().invoke(cli, ["plan", str(path), "--db", str(db)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert re.search(match, lines[0]), lines[0]


def test_not_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("format = = 3")
    with pytest.raises(TaskError, match="not valid TOML"):
        load_task(bad)
    with pytest.raises(TaskError, match="cannot read the task"):
        load_task(tmp_path / "missing.toml")
    with pytest.raises(PoseError, match="exactly one of 'rpy' or 'quat'"):
        parse_pose({"xyz": [0, 0, 0], "rpy": [0, 0, 0], "quat": [1, 0, 0, 0]}, "p")


def test_robot_start_checked(tmp_path):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    short = PAPER.replace('model = "panda"', 'model = "panda"\nstart = [0.0, 0.1]')
    res = CliRunner().invoke(cli, ["plan", str(_task(tmp_path, short)), "--db", str(db)])
    assert res.exit_code == 2 and "robot.start has 2 values" in res.output
    wild = PAPER.replace('model = "panda"', 'model = "panda"\nstart = [5.0, 0, 0, -2, 0, 2, 0]')
    res = CliRunner().invoke(cli, ["plan", str(_task(tmp_path, wild)), "--db", str(db)])
    assert res.exit_code == 2 and "outside the joint limits" in res.output


def test_interpenetrating_relative_pose_is_refused(tmp_path):
    # The block pushed 5 mm down into the L's horizontal leg.
    text = PAPER.replace("xyz = [0.008, 0.0, 0.0205]", "xyz = [0.008, 0.0, 0.0155]")
    db = tmp_path / "g.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(_task(tmp_path, text)), "--db", str(db)])
    assert res.exit_code == 2
    line = res.output.strip().splitlines()[-1]
    assert re.search(r"interpenetrate by 4\.\d\d mm", line), res.output
    # Refused before anything was written.
    import sqlite3

    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT count(*) FROM parts").fetchone()[0] == 0
        assert conn.execute("SELECT count(*) FROM assemblies").fetchone()[0] == 0
    assert len([ln for ln in res.output.splitlines() if ln.strip()]) == 1


def test_initial_poses_that_overlap_are_refused(tmp_path):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    # An obstacle box through part B.
    boxed = (
        PAPER
        + "\n[[obstacles]]\nsize = [0.1, 0.1, 0.1]\n"
        + "pose = { xyz = [0.45, 0.25, 0.05], rpy = [0, 0, 0] }\n"
    )
    res = CliRunner().invoke(cli, ["plan", str(_task(tmp_path, boxed)), "--db", str(db)])
    assert res.exit_code == 2, res.output
    assert "part B's initial pose overlaps obstacle 0" in res.output
    # Both parts in the same place.
    same = PAPER.replace("xyz = [0.45, 0.25, 0.0]", "xyz = [0.45, -0.25, 0.0]")
    res = CliRunner().invoke(cli, ["plan", str(_task(tmp_path, same)), "--db", str(db)])
    assert res.exit_code == 2 and "part A's initial pose overlaps part B" in res.output


@pytest.mark.parametrize("data", [b"\xff\xfe\x00f\x00o", "format = 'caf\u00e9'".encode("latin-1")])
def test_a_task_that_is_not_utf8_is_one_line_exit_2(tmp_path, data):
    path = tmp_path / "bad.toml"
    path.write_bytes(data)
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    before = db_content(db)
    for args in (
        ["plan", str(path), "--db", str(db)],
        ["build", "--task", str(path), "--db", str(db)],
    ):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2, res.output
        assert res.output.count("\n") == 1 and "not UTF-8 text" in res.output
        assert "Traceback" not in res.output
    assert db_content(db) == before


def test_duplicate_part_names_are_one_line_errors(tmp_path):
    two = (TASKS / "stack.toml").read_text().replace('"../parts/', f'"{PARTS}/')
    path = tmp_path / "dup.toml"
    path.write_text(two.replace("[parts.top]", "[parts.middle]"))
    with pytest.raises(TaskError, match=r"part name 'middle' is used twice \(lines 19 and 24\)"):
        load_task(path)
    inline = (
        'format = "graspdb-task/2"\n[table]\nheight = 0.0\ncenter = [0.5, 0.0]\nsize = [1, 1]\n'
        '[parts]\na = { mesh = "x.stl" }\n"a" = { mesh = "y.stl" }\n'
    )
    path.write_text(inline)
    with pytest.raises(TaskError, match=r"part name 'a' is used twice \(lines 7 and 8\)"):
        load_task(path)


def test_format_2_tasks_and_format_1_read_as_format_2():
    stack = load_task(TASKS / "stack.toml")
    assert stack.multi and stack.relative is None
    assert [p.name for p in stack.parts] == ["bottom", "middle", "top"]
    assert np.allclose(stack.assembled["top"][:3, 3], [0, 0, 0.081])
    paper = load_task(TASKS / "paper.toml")
    assert not paper.multi and np.allclose(paper.assembled["A"], np.eye(4))
    assert np.allclose(paper.assembled["B"], paper.relative)
