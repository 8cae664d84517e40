"""The commands on graspdb-task/2 tasks: build --task, show, parts; every bad input is
one line, exit status 2, and nothing written (neither the database nor --out)."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.conftest import PARTS, TASKS, db_content

pytestmark = pytest.mark.slow  # real N-part builds through the CLI

STACK = (TASKS / "stack.toml").read_text().replace('"../parts/', f'"{PARTS}/')


def _many(n: int) -> str:
    """A stack of n blocks (more than the limit when n > 64)."""
    head = STACK.split("[parts.")[0]
    body = "".join(
        f'[parts.b{k}]\nmesh = "{PARTS}/block.stl"\n'
        f"initial = {{ xyz = [{0.2 + 0.01 * (k % 60):.3f}, {0.3 + 0.0 * k}, 0.0], "
        f"rpy = [0.0, 0.0, 0.0] }}\nassembled = {{ xyz = [0.0, 0.0, {0.0405 * k:.4f}], "
        "rpy = [0.0, 0.0, 0.0] }\n"
        for k in range(n)
    )
    return head + body + "[assembly]\nat = [0.5, 0.0]\n"


BAD = {
    "interpenetrating": (
        STACK.replace("xyz = [0.0, 0.0, 0.0405]", "xyz = [0.0, 0.0, 0.0355]"),
        r"parts bottom and middle interpenetrate by 4.50 mm at their assembled poses",
    ),
    "touches nothing": (
        STACK.replace("xyz = [0.0, 0.0, 0.081]", "xyz = [0.3, 0.0, 0.081]"),
        r"part top touches nothing in the assembly: at its assembled pose it is 245.0 mm",
    ),
    "duplicate name": (
        STACK.replace("[parts.middle]", "[parts.bottom]"),
        r"part name 'bottom' is used twice \(lines 14 and 19\)",
    ),
    "no assembled": (
        STACK.replace("assembled = { xyz = [0.0, 0.0, 0.081], rpy = [0.0, 0.0, 0.0] }\n", ""),
        r"parts.top.assembled is missing: every part of a graspdb-task/2 task needs its pose",
    ),
    "too many parts": (
        _many(65),
        r"a graspdb-task/2 task has 2 to 64 \[parts.NAME\] tables, got 65",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
@pytest.mark.parametrize("command", ["build", "plan"])
def test_bad_assemblies_are_one_line_exit_2_nothing_written(
    case, command, tmp_path, assembly_db_path
):
    import re

    text, match = BAD[case]
    task = tmp_path / "task.toml"
    task.write_text(text)
    db = tmp_path / "g.sqlite"
    shutil.copy(assembly_db_path, db)
    before = db_content(db)
    out = tmp_path / "plan.json"
    args = (
        ["build", "--task", str(task), "--db", str(db)]
        if command == "build"
        else ["plan", str(task), "--db", str(db), "--out", str(out)]
    )
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    assert re.search(match, lines[0]), lines[0]
    assert db_content(db) == before
    assert not out.exists()


def test_a_bad_assembly_writes_nothing_to_a_fresh_database(tmp_path):
    task = tmp_path / "task.toml"
    task.write_text(BAD["interpenetrating"][0])
    db = tmp_path / "fresh.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(db)])
    assert res.exit_code == 2 and "interpenetrate by 4.50 mm" in res.output
    import sqlite3

    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT count(*) FROM parts").fetchone()[0] == 0
        assert conn.execute("SELECT count(*) FROM disassemblies").fetchone()[0] == 0


def test_build_is_unchanged_the_second_time_and_json(assembly_db_path, tmp_path):
    db = tmp_path / "g.sqlite"
    shutil.copy(assembly_db_path, db)
    res = CliRunner().invoke(cli, ["build", "--task", str(TASKS / "box.toml"), "--db", str(db)])
    assert res.exit_code == 0, res.output
    assert "box+lid+box_block: unchanged: 1 of 6 stances usable" in res.output
    res = CliRunner().invoke(
        cli, ["build", "--task", str(TASKS / "box.toml"), "--db", str(db), "--json", "--force"]
    )
    assert res.exit_code == 0, res.output
    d = [json.loads(ln) for ln in res.output.splitlines()][-1]  # JSON lines, the graph last
    assert d["kind"] == "disassembly" and d["gripper"] == "panda_hand"
    assert d["status"] == "rebuilt" and d["sequences"] == 1 and d["parts"][0] == "box"
    import sqlite3

    with sqlite3.connect(db) as conn:  # the rebuild replaced the old rows
        n = conn.execute("SELECT count(*) FROM disassemblies").fetchone()[0]
    assert n == 4


def test_show_prints_the_disassembly_graph(assembly_db_path):
    db = str(assembly_db_path)
    res = CliRunner().invoke(cli, ["show", str(TASKS / "box.toml"), "--db", db])
    assert res.exit_code == 0, res.output
    out = res.output
    assert out.startswith("disassembly of box, lid, block (box+lid+box_block")
    assert "stance 0: the assembly frame's [0.0, 0.0, 1.0] up: bases box; a disassembly" in out
    assert "  assembled, each part rests: box on the table; lid on box; block on box" in out
    assert "  {box, lid, block}  (leads to a base)" in out
    assert "    - lid: ok along [0.0, 0.0, 1.0] by 50 mm" in out
    assert "    - block: blocked: block cannot be removed: every one of" in out
    assert "  {lid, block}  (does not stand: lid would fall" in out
    assert "rejected: block would fall" in out
    res = CliRunner().invoke(cli, ["show", "post+crossbar+post", "--db", db, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert d["parts"] == ["post#0", "post#1", "crossbar#2"]
    st = d["stances"][0]
    assert st["sequence"] and st["searched"] and st["up"] == [0.0, 0.0, 1.0]
    tips = [n for n in st["nodes"] if not n["stands"]]
    assert tips and all("crossbar#2 would tip" in n["reason"] for n in tips)
    res = CliRunner().invoke(cli, ["show", "post+post+peg", "--db", db])
    assert res.exit_code == 2 and "no disassembly of 'post+post+peg'" in res.output
    res = CliRunner().invoke(cli, ["parts", "--db", db])
    assert "peg_plate+peg+peg+peg+peg" in res.output and "assembly" in res.output


def test_show_names_the_gripper_of_a_disassembly_graph_and_picks_one(assembly_db_path, tmp_path):
    """With graphs of one assembly for two grippers, ``graspdb show`` shows a task's
    robot's gripper's by default (a name: the one built last), names it and the other,
    and takes --gripper; an unknown gripper is one line, exit 2, with the stored ones."""
    db = tmp_path / "two.sqlite"
    shutil.copy(assembly_db_path, db)
    text = (TASKS / "box.toml").read_text().replace('"../parts/', f'"{TASKS.parent}/parts/')
    gen3 = tmp_path / "box_gen3.toml"
    gen3.write_text(text.replace('model = "panda"', 'model = "gen3_robotiq_2f85"'))
    res = CliRunner().invoke(cli, ["build", "--task", str(gen3), "--db", str(db)])
    assert res.exit_code == 0, res.output

    def head(*args: str) -> list[str]:
        res = CliRunner().invoke(cli, ["show", *args, "--db", str(db)])
        assert res.exit_code == 0, res.output
        return res.output.splitlines()[:2]

    panda = head(str(TASKS / "box.toml"))
    assert "for gripper panda_hand:" in panda[0]
    assert panda[1] == "also stored for robotiq_2f85 (--gripper NAME)"
    assert "for gripper robotiq_2f85:" in head(str(gen3))[0]
    assert "for gripper robotiq_2f85:" in head("box+lid+box_block")[0]  # built last
    assert "for gripper panda_hand:" in head("lid+box+box_block", "--gripper", "panda_hand")[0]
    res = CliRunner().invoke(cli, ["show", "box+lid+box_block", "--db", str(db), "--json"])
    d = json.loads(res.output)
    assert d["gripper"] == "robotiq_2f85" and d["grippers"] == ["panda_hand", "robotiq_2f85"]
    res = CliRunner().invoke(cli, ["show", str(gen3), "--gripper", "nope", "--db", str(db)])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert "for gripper 'nope'; stored for 'panda_hand' or 'robotiq_2f85'" in res.output
