"""``graspdb build`` with pairs files, several tasks, JSON lines, progress and bad input
(in process with CliRunner unless a terminal or a process boundary is the point)."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import socket
import struct
import subprocess
import sys
import termios

import pytest
from click.testing import CliRunner

from bench.dbcontent import contents
from cli.main import cli
from tests.buildkit import check_consistent, json_lines
from tests.conftest import PARTS, ROOT, TASKS

pytestmark = pytest.mark.slow  # real builds through the CLI

PAPER_PAIR = "relative = { xyz = [0.008, 0.0, 0.0205], rpy = [0.0, 0.0, 0.0] }"


def run(*args, code=0):
    res = CliRunner().invoke(cli, [str(a) for a in args])
    assert res.exit_code == code, res.output
    return res


def catalogue(tmp_path, body: str, name="cat.toml"):
    path = tmp_path / name
    path.write_text(f'format = "graspdb-pairs/1"\n{body}')
    return path


def paper_catalogue(tmp_path, relative=PAPER_PAIR):
    return catalogue(
        tmp_path,
        f'[parts]\nl_block = "{PARTS / "l_block.stl"}"\n'
        f'block = {{ mesh = "{PARTS / "block.stl"}" }}\n\n'
        f'[[pairs]]\na = "l_block"\nb = "block"\n{relative}\n',
    )


def test_pairs_file_builds_parts_and_pairs_one_json_line_each(tmp_path):
    db = tmp_path / "g.sqlite"
    cat = paper_catalogue(tmp_path)
    res = run("build", "--pairs", cat, "--db", db, "--samples", "300", "--json")
    lines = json_lines(res.output)
    assert len(lines) == len(res.output.strip().splitlines()) == 3  # nothing else printed
    assert [(x["kind"], x["status"], x["done"], x["total"]) for x in lines] == [
        ("part", "built", 1, 3),
        ("part", "built", 2, 3),
        ("pair", "built", 3, 3),
    ]
    assert {x.get("name") for x in lines[:2]} == {"l_block", "block"}
    assert lines[2]["pair"] == ["l_block", "block"] and lines[2]["accepted"] > 0
    assert check_consistent(db) == {"parts": 2, "assemblies": 1}
    again = json_lines(
        run("build", "--pairs", cat, "--db", db, "--samples", "300", "--json").output
    )
    assert [x["status"] for x in again] == ["unchanged"] * 3
    # The human form: one line per item.
    text = run("build", "--pairs", cat, "--db", db, "--samples", "300").output.splitlines()
    assert len(text) == 3 and text[2].startswith("l_block+block: unchanged (")


def test_several_tasks_share_parts_and_pairs(tmp_path):
    db = tmp_path / "g.sqlite"
    res = run(
        "build",
        *("--task", TASKS / "paper.toml", "--task", TASKS / "unreachable.toml"),
        *("--db", db, "--samples", "300", "--json"),
    )
    lines = json_lines(res.output)
    # The two tasks use the same parts at the same relative pose: three items, not six.
    assert [(x["kind"], x["status"]) for x in lines] == [
        ("part", "built"),
        ("part", "built"),
        ("pair", "built"),
    ]
    assert check_consistent(db) == {"parts": 2, "assemblies": 1}


def test_a_pair_that_interpenetrates_fails_alone(tmp_path):
    """In a catalogue the pose is checked in the pair's own task: the parts are stored,
    the pair is reported with the depth, and the exit status is 1."""
    db = tmp_path / "g.sqlite"
    sunk = PAPER_PAIR.replace("0.0205", "0.0155")
    cat = paper_catalogue(tmp_path, sunk)
    res = run("build", "--pairs", cat, "--db", db, "--samples", "300", code=1)
    assert re.search(r"l_block\+block: failed: .*interpenetrate by 4\.\d\d mm", res.output)
    last = res.output.strip().splitlines()[-1]
    assert last.startswith("error: 1 of 3 items failed: l_block+block (") and "rerun" in last
    assert check_consistent(db) == {"parts": 2, "assemblies": 0}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bad_input_one_line_exit_2_database_unchanged(tmp_path):
    db = tmp_path / "g.sqlite"
    run("build", PARTS / "peg.stl", "--db", db, "--samples", "300")
    before = contents(db)
    notmesh = tmp_path / "notes.stl"
    notmesh.write_text("not a mesh\n" * 10)
    good = f'[parts]\nblock = "{PARTS / "block.stl"}"\n'
    pair = '\n[[pairs]]\na = "block"\nb = "peg"\n'
    cases = [
        ("[parts\n", "not valid TOML"),
        ('[parts]\nblock = "x.stl"\n', "parts.block.mesh: no file"),
        (f'[parts]\nbad = "{notmesh}"\n', "notes.stl: (not a readable|the mesh has no)"),
        (f'[parts]\nblock = {{ mesh = "{PARTS / "block.stl"}", scale = "x" }}\n', "scale must"),
        (f'[parts]\nblock = {{ path = "{PARTS / "block.stl"}" }}\n', "mesh path"),
        (good + pair, "pairs\\[0\\] lacks relative"),
        (good + pair + "relative = { xyz = [0, 0, nan], rpy = [0, 0, 0] }\n", "not a finite"),
        (good + pair + "relative = { xyz = [0, 0, 0.1] }\n", "exactly one of 'rpy' or 'quat'"),
        (good + pair + PAPER_PAIR + "\nbase = 'A'\n", "unknown key 'base'"),
        (good + pair.replace('"peg"', '"pgg"') + PAPER_PAIR, "no part 'pgg'.*'block' or 'peg'"),
        (
            good
            + pair.replace('"peg"', '"block"')
            + "relative = { xyz = [0, 0, 0], rpy = [0, 0, 0] }",
            "two copies of 'block' at the identity relative pose",
        ),
        (good + f'brick = "{PARTS / "block.stl"}"\n', "same geometry under two names"),
        ("pairs = 3\n" + good, "must be an array"),
        ("", "lists no parts and no pairs"),
        (good + "[extra]\n", "unknown key 'extra'"),
    ]
    for i, (body, match) in enumerate(cases):
        cat = catalogue(tmp_path, body, f"cat{i}.toml")
        res = run("build", "--pairs", cat, "--db", db, code=2)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), (body, res.output)
        assert re.search(match, lines[0]), (match, lines[0])
    wrong = tmp_path / "wrong.toml"
    wrong.write_text('format = "graspdb-task/1"\n')
    flags = [
        (("--pairs", wrong), "unknown pairs file format 'graspdb-task/1'"),
        (("--pairs", tmp_path / "none.toml"), "cannot read the pairs file"),
        ((PARTS / "block.stl", "--workers", "0"), "--workers must be at least 1, got 0"),
        ((PARTS / "block.stl", "--workers", "-3"), "--workers must be at least 1, got -3"),
        ((PARTS / "block.stl", "--workers", "2", "--scheduler", "tcp://127.0.0.1:9"), "not both"),
        ((PARTS / "block.stl", "--scheduler", "127.0.0.1:8786"), "must be tcp://HOST:PORT"),
        (
            (PARTS / "block.stl", "--scheduler", f"tcp://127.0.0.1:{_free_port()}"),
            "cannot reach the Dask scheduler at tcp://127.0.0.1:",
        ),
    ]
    for args, match in flags:
        res = run("build", *args, "--db", db, code=2)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, res.output)
        assert re.search(match, lines[0]), (match, lines[0])
    assert contents(db) == before


def test_progress_bar_on_a_terminal_and_quiet_elsewhere(tmp_path):
    db = tmp_path / "g.sqlite"
    args = [sys.executable, "-m", "cli", "build", PARTS / "block.stl", PARTS / "peg.stl"]
    args += ["--db", db, "--samples", "300"]
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    proc = subprocess.Popen(
        [str(a) for a in args],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        stdout=subprocess.PIPE,
        stderr=slave,
    )
    os.close(slave)
    err = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the process closed the terminal
            break
        if not chunk:
            break
        err += chunk
    out = proc.stdout.read().decode()
    assert proc.wait(600) == 0
    os.close(master)
    err = err.decode(errors="replace")
    # done/total, rate and ETA on the terminal; the summary lines on stdout.
    assert "build:" in err and "2/2" in err and re.search(r"item/s|s/item", err), err
    assert re.search(r"<\d\d:\d\d", err), err
    assert "block: built" in out and "peg: built" in out
    # Without a terminal (CliRunner): no bar at all.
    res = run("build", PARTS / "l_block.stl", PARTS / "block.stl", "--db", tmp_path / "h.sqlite",
              "--samples", "300")  # fmt: skip
    assert "item" not in res.output and "%|" not in res.output


# ------------------------------------------------------------------ checks main's builds make


def test_pairs_file_takes_max_repair(tmp_path):
    """--max-repair reaches a catalogue's meshes: an open box (its top missing, a 15 mm
    repair) is refused with the flag that accepts it, then built, its repair reported."""
    import trimesh

    box = trimesh.creation.box([0.04, 0.03, 0.02])
    box.apply_translation([0, 0, 0.01])  # resting on z = 0
    top = box.triangles_center[:, 2] > 0.0199
    trimesh.Trimesh(box.vertices, box.faces[~top], process=False).export(tmp_path / "open.obj")
    cat = catalogue(tmp_path, f'[parts]\nopen_box = "{tmp_path / "open.obj"}"\n')
    db = tmp_path / "g.sqlite"
    res = run("build", "--pairs", cat, "--db", db, "--samples", "300", code=2)
    assert res.output.count("\n") == 1 and "--max-repair 16" in res.output, res.output
    assert not db.exists() or check_consistent(db) == {"parts": 0, "assemblies": 0}
    res = run("build", "--pairs", cat, "--db", db, "--samples", "300", "--max-repair", "16")
    assert "open_box: built" in res.output and "filled 1 holes" in res.output, res.output
    again = run(
        "build", "--pairs", cat, "--db", db, "--samples", "300", "--max-repair", "16", "--force",
        "--json",
    )  # fmt: skip
    (line,) = json_lines(again.output)
    assert line["status"] == "rebuilt" and line["repair"]["operations"] == [
        "filled 1 holes (4 open edges)"
    ]
    bad = run("build", "--pairs", cat, "--db", db, "--max-repair", "nan", code=2)
    assert "--max-repair" in bad.output


def _hanging(tmp_path):
    """regrasp.toml with the peg 10 mm above the bottom of the socket's through-hole:
    in every stable placement it would slide out or fall."""
    text = (TASKS / "regrasp.toml").read_text()
    text = text.replace('"../parts/', f'"{PARTS}/')
    text = text.replace("relative = { xyz = [0.0, 0.0, 0.0]", "relative = { xyz = [0.0, 0.0, 0.01]")
    path = tmp_path / "hanging.toml"
    path.write_text(text)
    return path


def test_a_catalogue_pair_gravity_cannot_hold_fails_alone(tmp_path):
    db = tmp_path / "g.sqlite"
    cat = catalogue(
        tmp_path,
        f'[parts]\nsocket = "{PARTS / "socket.stl"}"\npeg = "{PARTS / "peg.stl"}"\n\n'
        '[[pairs]]\na = "socket"\nb = "peg"\n'
        "relative = { xyz = [0.0, 0.0, 0.01], rpy = [0.0, 0.0, 0.0] }\n",
    )
    res = run("build", "--pairs", cat, "--db", db, "--samples", "300", code=1)
    assert re.search(
        r"socket\+peg: failed: peg cannot stay at the assembly's relative pose", res.output
    ), res.output
    assert check_consistent(db) == {"parts": 2, "assemblies": 0}


def test_several_tasks_check_every_pose_before_anything_is_written(tmp_path):
    """A second task whose pose gravity cannot hold, or whose parts interpenetrate,
    refuses the whole build (one line naming that task), as for one task."""
    sunk = (TASKS / "paper.toml").read_text().replace('"../parts/', f'"{PARTS}/')
    sunk = sunk.replace("0.0205", "0.0155")  # the block 4.5 mm into the L-block
    (tmp_path / "sunk.toml").write_text(sunk)
    db = tmp_path / "g.sqlite"
    for task, match in [
        (_hanging(tmp_path), r"hanging\.toml: peg cannot stay at the assembly's relative pose"),
        (tmp_path / "sunk.toml", r"sunk\.toml: l_block and block interpenetrate by 4\.50 mm"),
    ]:
        res = run("build", "--task", TASKS / "paper.toml", "--task", task, "--db", db, code=2)
        assert res.output.count("\n") == 1 and re.search(match, res.output), res.output
        assert not db.exists() or check_consistent(db) == {"parts": 0, "assemblies": 0}
