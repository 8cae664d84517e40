"""Screw joints (graspdb/parts/screw.py): the helix, and the `screw` key of a task as the format
says (one-line errors, exit status 2, database unchanged)."""

from __future__ import annotations

import math
import re
import shutil
import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from graspdb.errors import TaskError
from graspdb.parts.screw import Hand, Screw, parse_screw
from graspdb.parts.task import load_task, parse_task
from tests.conftest import PARTS, TASKS, TEST_DB, db_content

pytestmark = pytest.mark.slow  # threaded builds through the CLI

STACK = (TASKS / "stack.toml").read_text().replace('"../parts/', f'"{PARTS}/')
PAPER = (TASKS / "paper.toml").read_text().replace('"../parts/', f'"{PARTS}/')
TOP = "assembled = { xyz = [0.0, 0.0, 0.081], rpy = [0.0, 0.0, 0.0] }"


def _with_screw(text: str, screw: str) -> str:
    assert TOP in text
    return text.replace(TOP, f"{TOP}\nscrew = {screw}", 1)


def test_helix_is_the_formats():
    """H(s): translation pitch * s along the axis, rotation sigma 2 pi s about it through
    point; right-handed backs out turning positive about the axis."""
    rng = np.random.default_rng(3)
    for hand in Hand:
        axis = rng.normal(size=3)
        sc = parse_screw(
            dict(axis=axis.tolist(), point=[0.01, -0.02, 0.03], pitch=0.003, turns=2.5, hand=hand),
            "s",
        )
        assert np.isclose(np.linalg.norm(sc.axis), 1.0)
        H = sc.at([0.0, 0.25, 1.0, 2.5])
        assert np.allclose(H[0], np.eye(4))
        assert np.allclose(H[2, :3, :3], np.eye(3))  # a whole turn
        assert np.allclose(H[2, :3, 3], 0.003 * sc.axis)
        # the rotation at a quarter turn is about the axis, by sigma pi / 2
        R = H[1, :3, :3]
        assert np.allclose(R @ sc.axis, sc.axis)
        u = np.cross(sc.axis, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        assert np.isclose(np.cross(u, R @ u) @ sc.axis, hand.sign)
        # the point stays on the axis: it only moves along it
        p = H[1, :3, :3] @ sc.point + H[1, :3, 3]
        assert np.allclose(p - sc.point, 0.25 * 0.003 * sc.axis)
        assert np.allclose(sc.param(H), [0.0, 0.25, 1.0, 2.5])
        assert sc.on(H).all()


def test_off_the_helix_is_not_on_it():
    sc = Screw(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.004, 2.0, Hand.RIGHT, 0.001)
    H = sc.at(np.linspace(0, 2, 9))
    s = np.array([0.1, 0.3, 0.6, 0.8, 1.2, 1.4, 1.7, 1.9])  # not where the hands meet (k / 2)
    wrong = Screw(sc.axis, sc.point, sc.pitch, sc.turns, Hand.LEFT, sc.depth).at(s)
    assert not sc.on(wrong).any()  # the other hand
    push = sc.at(s)
    push[:, :3, :3] = np.eye(3)  # a straight push: translation without the turn
    assert not sc.on(push).any()
    assert not sc.on(sc.at([2.5, -0.5])).any()  # beyond the thread
    tilt = H[3].copy()
    c, s = math.cos(0.02), math.sin(0.02)
    tilt[:3, :3] = tilt[:3, :3] @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    assert not sc.on(tilt).any()
    nudge = H[3].copy()
    nudge[0, 3] += 0.0009  # within check-plan's 1 mm
    assert sc.on(nudge).all()


def test_round_trip():
    sc = parse_screw(dict(axis=[0, 0, -3], pitch=0.002, turns=1.5, hand="left", depth=0), "s")
    back = Screw.from_json(sc.to_json())
    assert back.to_dict() == sc.to_dict() and back.hand is Hand.LEFT
    assert sc.to_dict()["axis"] == [0.0, 0.0, -1.0]


def test_task_reads_the_key():
    path_text = _with_screw(STACK, "{ axis = [0.0, 0.0, 1.0], pitch = 0.004, turns = 3.0 }")
    task = parse_task(tomllib.loads(path_text), base_dir=TASKS, source="t")
    assert set(task.screws) == {"top"}
    sc = task.screws["top"]
    assert sc.hand is Hand.RIGHT and sc.depth == 0.002 and np.allclose(sc.point, 0)
    assert load_task(TASKS / "stack.toml").screws == {}


OK = "axis = [0, 0, 1], pitch = 0.004, turns = 2"


@pytest.mark.parametrize(
    "screw, match",
    [
        ("axis = [0, 0, 0], pitch = 0.004, turns = 3", r"screw\.axis has zero length"),
        ("axis = [0, 1], pitch = 0.004, turns = 3", r"screw\.axis: expected a list of 3"),
        ("axis = [0, 0, 1], pitch = 0.0, turns = 3", r"screw\.pitch is 0, expected > 0"),
        ("axis = [0, 0, 1], pitch = 0.004, turns = -1", r"screw\.turns is -1, expected > 0"),
        (f"{OK}, depth = -0.001", r"depth is -0.001, expected >= 0"),
        (f"{OK}, hand = 'up'", r"hand is 'up', expected 'right' or 'left'"),
        ("axis = [0, 0, 1], pitch = 'fine', turns = 2", r"screw\.pitch: expected a finite number"),
        ("axis = [0, 0, 1], pitch = nan, turns = 2", r"screw\.pitch: nan is not a finite number"),
        ("axis = [0, 0, 1], pitch = 0.004, turns = true", r"screw\.turns: expected a finite"),
        ("axis = [0, 0, 1], turns = 2", r"screw\.pitch is missing"),
        (f"{OK}, pont = [0, 0, 0]", r"unknown key 'pont'"),
        (f"{OK}, point = [0, 0]", r"screw\.point: expected a list of 3"),
        (None, r"screw: expected a table"),
    ],
)
@pytest.mark.parametrize("command", ["plan", "build"])
def test_bad_screw_is_one_line_exit_2(tmp_path, screw, match, command):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    before = db_content(db)
    path = tmp_path / "task.toml"
    path.write_text(_with_screw(STACK, "3" if screw is None else "{ " + screw + " }"))
    args = ["plan", str(path)] if command == "plan" else ["build", "--task", str(path)]
    res = CliRunner().invoke(cli, [*args, "--db", str(db)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert "parts.top.screw" in lines[0] and re.search(match, lines[0]), lines[0]
    assert db_content(db) == before


@pytest.mark.parametrize("command", ["plan", "build"])
def test_format_1_refuses_a_screw(tmp_path, command):
    db = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db)
    before = db_content(db)
    line = 'mesh    = "' + f"{PARTS}/block.stl" + '"'
    assert line in PAPER
    text = PAPER.replace(
        line, line + "\nscrew = { axis = [0.0, 0.0, 1.0], pitch = 0.004, turns = 2.0 }"
    )
    path = tmp_path / "task.toml"
    path.write_text(text)
    args = ["plan", str(path)] if command == "plan" else ["build", "--task", str(path)]
    res = CliRunner().invoke(cli, [*args, "--db", str(db)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1, res.output
    assert re.search(r"parts\.B\.screw: screw joints need format 2 \(graspdb-task/2\)", lines[0])
    assert db_content(db) == before
    with pytest.raises(TaskError, match="need format 2"):
        load_task(path)
