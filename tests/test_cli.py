"""The CLI in-process with CliRunner against temporary databases."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import trimesh
from click.testing import CliRunner

from cli.main import cli
from graspdb.store import Database, count_rows
from tests.conftest import PARTS, ROOT

pytestmark = pytest.mark.slow  # real builds through the CLI


def run(*args, ok=True):
    result = CliRunner().invoke(cli, [str(a) for a in args])
    if ok:
        assert result.exit_code == 0, result.output
    return result


def _dump(db_path) -> dict:
    """Row counts plus every grasp's numbers: 'unchanged' means identical."""
    with Database(db_path) as db, db.session() as s:
        rows = count_rows(s)
        rows["grasps_sum"] = (
            s.connection()
            .exec_driver_sql("SELECT total(width) + total(quality) + total(p0_x) FROM grasps")
            .scalar()
        )
    return rows


def test_build_parts_show_roundtrip(tmp_path):
    db = tmp_path / "g.sqlite"
    res = run("build", PARTS / "block.stl", PARTS / "l_block.stl", "--db", db)
    assert "block: built:" in res.output and "6 placements" in res.output
    assert "l_block: built:" in res.output and "5 placements" in res.output
    again = run("build", PARTS / "block.stl", "--db", db)
    assert "unchanged" in again.output and "--force" in again.output
    forced = run("build", PARTS / "block.stl", "--db", db, "--force")
    assert "block: rebuilt:" in forced.output

    parts = json.loads(run("parts", "--db", db, "--json").output)
    assert [p["name"] for p in parts] == ["block", "l_block"]
    assert all(len(p["sha256"]) == 64 for p in parts)
    assert all([g["name"] for g in p["grippers"]] == ["panda_hand"] for p in parts)
    assert all(p["grippers"][0]["grasps"] > 0 for p in parts)
    table = run("parts", "--db", db).output
    assert "block" in table and parts[0]["sha256"][:12] in table

    detail = json.loads(run("show", "l_block", "--db", db, "--json", "--all").output)
    assert detail["grasps"] == len(detail["all_grasps"]) == parts[1]["grippers"][0]["grasps"]
    assert detail["gripper"] == "panda_hand"
    assert len(detail["placements"]) == 5
    g = detail["all_grasps"][0]
    assert set(g) == {"id", "p0", "p1", "hand_in_part", "width", "quality"}
    assert len(g["hand_in_part"]) == 4 and len(g["p0"]) == 3
    ids = {x["id"] for x in detail["all_grasps"]}
    for pl in detail["placements"]:
        assert len(pl["part_in_table"]) == 4 and pl["margin"] > 0
        assert set(pl["grasp_ids"]) <= ids
    # By sha256 prefix too, and the human form.
    assert "l_block" in run("show", parts[1]["sha256"][:12], "--db", db).output


def test_unknown_part_lists_stored(tmp_path):
    db = tmp_path / "g.sqlite"
    run("build", PARTS / "block.stl", "--db", db)
    res = run("show", "nope", "--db", db, ok=False)
    assert res.exit_code == 2
    assert "no part 'nope'" in res.output and "'block'" in res.output


def test_same_seed_same_rows(tmp_path):
    a, b = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    run("build", PARTS / "l_block.stl", "--db", a, "--seed", "7")
    run("build", PARTS / "l_block.stl", "--db", b, "--seed", "7")
    da = json.loads(run("show", "l_block", "--db", a, "--json", "--all").output)
    db_ = json.loads(run("show", "l_block", "--db", b, "--json", "--all").output)
    for d in (da, db_):
        d.pop("build_seconds")
        d.pop("grasps_build_seconds")
    assert da == db_
    c = tmp_path / "c.sqlite"
    run("build", PARTS / "l_block.stl", "--db", c, "--seed", "8")
    dc = json.loads(run("show", "l_block", "--db", c, "--json", "--all").output)
    assert dc["all_grasps"] != da["all_grasps"]


def _bad_inputs(tmp_path):
    notmesh = tmp_path / "notes.stl"
    notmesh.write_text("hello, this is not a mesh\n" * 10)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    mm = tmp_path / "mm.stl"
    trimesh.creation.box([40.0, 30.0, 20.0]).export(mm)
    nan = tmp_path / "nan.obj"
    nan.write_text(
        "v 0 0 0\nv 0.02 0 0\nv 0 nan 0\nv 0 0 0.02\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0.05 0.05 0\nf 1 2 3\nf 2 4 3\n")
    tube = trimesh.creation.annulus(r_min=0.01, r_max=0.02, height=0.03, sections=32)
    top = tube.triangles_center[:, 2] > 0.0149
    leaky = tmp_path / "leaky.stl"
    trimesh.Trimesh(tube.vertices, tube.faces[~top], process=False).export(leaky)
    return [
        (notmesh, "not a readable stl mesh|no triangles"),
        (empty, "the file is empty"),
        (mm, "--scale 0.001"),
        (nan, "NaN or infinite"),
        (flat, "degenerate|not watertight"),
        (leaky, r"the repair moves the surface by up to 9\.\d+ mm .*--max-repair"),
        (tmp_path / "missing.stl", "cannot read the file"),
    ]


def test_bad_meshes_one_line_exit_2_database_unchanged(tmp_path):
    db = tmp_path / "g.sqlite"
    run("build", PARTS / "block.stl", "--db", db)
    before = _dump(db)
    for path, match in _bad_inputs(tmp_path):
        # The good mesh listed first must not be written either: inputs are validated first.
        res = run("build", PARTS / "peg.stl", path, "--db", db, ok=False)
        assert res.exit_code == 2, (path, res.output)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), res.output
        import re

        assert re.search(match, lines[0]), (match, lines[0])
        assert _dump(db) == before


def test_scale_option_builds_a_mm_mesh(tmp_path):
    mm = tmp_path / "box_mm.stl"
    trimesh.creation.box([40.0, 30.0, 20.0]).export(mm)
    db = tmp_path / "g.sqlite"
    res = run("build", mm, "--db", db, "--scale", "0.001", "--samples", "300")
    assert "box_mm: built" in res.output
    d = json.loads(run("show", "box_mm", "--db", db, "--json").output)
    assert d["extents"] == pytest.approx([0.04, 0.03, 0.02])


def _children(pid: int) -> list[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def _alive(pid: int) -> bool:
    """Is ``pid`` a process that has not exited (a zombie has exited)?"""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_killed_build_leaves_consistent_db_and_rerun_completes(tmp_path):
    db = tmp_path / "g.sqlite"
    meshes = [str(PARTS / f"{n}.stl") for n in ("block", "peg", "l_block", "socket")]
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", "build", *meshes, "--db", str(db)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    # Wait for the first part's summary line, then kill mid-build.
    first = proc.stdout.readline()
    assert "built" in first, first
    time.sleep(0.2)
    workers = _children(proc.pid)  # the forked build workers (--jobs default)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 10.0
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert workers and not any(_alive(w) for w in workers), "build workers outlived the build"
    with Database(db) as d, d.session() as s:
        done = (
            s.connection()
            .exec_driver_sql(
                "SELECT p.name, g.n_grasps FROM parts p JOIN grasp_sets g ON g.part_id = p.id"
            )
            .all()
        )
        for name, n in done:  # every stored part is whole
            pid = (
                s.connection()
                .exec_driver_sql("SELECT id FROM parts WHERE name = ?", (name,))
                .scalar()
            )
            got = (
                s.connection()
                .exec_driver_sql("SELECT count(*) FROM grasps WHERE part_id = ?", (pid,))
                .scalar()
            )
            assert got == n
        assert s.connection().exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
        assert s.connection().exec_driver_sql("PRAGMA foreign_key_check").all() == []
    assert 1 <= len(done) < 4
    res = run("build", *meshes, "--db", db)
    assert res.output.count("unchanged") == len(done)
    assert len(json.loads(run("parts", "--db", db, "--json").output)) == 4


def test_show_pair_lists_candidates_and_rejections(demo_db):
    db = demo_db.url
    d = json.loads(run("show", "l_block+block", "--db", db, "--json").output)
    assert d["accepted"] > 0 and d["rejected"] > 0
    ok = [c for c in d["candidates"] if c["status"] == "ok"]
    bad = [c for c in d["candidates"] if c["status"] != "ok"]
    assert all(c["other_grasps"] > 0 and c["base_grasps"] > 0 for c in ok)
    assert all(c["reason"] for c in bad)
    # The paper's failure cases: placements of the L where the block has no accessible grasp.
    assert any("no grasp of block" in c["reason"] for c in bad)
    text = run("show", "l_block+block", "--db", db).output
    assert "no grasp of block valid at both" in text and "below the table" in text
    listing = run("parts", "--db", db).output
    assert "l_block+block" in listing and "socket+peg" in listing
    assert "robotiq_2f85" in listing  # the pair holds candidates for both grippers
    g = json.loads(
        run("show", "l_block+block", "--db", db, "--json", "--gripper", "robotiq_2f85").output
    )
    assert g["gripper"] == "robotiq_2f85" and g["accepted"] > 0
    assert d["gripper"] == "panda_hand"
    res = run("show", "l_block+nope", "--db", db, ok=False)
    assert res.exit_code == 2 and "no part 'nope'" in res.output


def test_the_cli_names_the_stores_environment_variable():
    from cli.options import ENV_VAR
    from graspdb.store.db import ENV_VAR as STORE_ENV_VAR

    assert ENV_VAR == STORE_ENV_VAR


def _sets(db_path) -> dict:
    """part -> {gripper: n_grasps}, and the pairs as (a, b, gripper)."""
    with Database(db_path) as db, db.session() as s:
        c = s.connection()
        rows = c.exec_driver_sql(
            "SELECT p.name, g.name, s.n_grasps FROM grasp_sets s JOIN parts p ON "
            "p.id = s.part_id JOIN grippers g ON g.id = s.gripper_id"
        ).all()
        pairs = c.exec_driver_sql(
            "SELECT pa.name, pb.name, g.name FROM assemblies a JOIN parts pa ON pa.id = "
            "a.part_a_id JOIN parts pb ON pb.id = a.part_b_id JOIN grippers g ON "
            "g.id = a.gripper_id"
        ).all()
    out: dict = {}
    for part, gripper, n in rows:
        out.setdefault(part, {})[gripper] = n
    return out, sorted(pairs)


def test_build_for_a_second_gripper_keeps_the_first(tmp_path):
    """--gripper adds that gripper's grasps (and their pair), the Franka Hand's stay;
    --part builds stored parts from their stored mesh; --force rebuilds a part whole,
    with every gripper's grasps and pairs."""
    from tests.conftest import TASKS

    db = tmp_path / "two.sqlite"
    run("build", "--task", TASKS / "paper.toml", "--db", db)
    panda = _dump(db)
    res = run("build", "--task", TASKS / "paper_gen3.toml", "--db", db)
    assert "for robotiq_2f85" in res.output and "l_block+block: built" in res.output
    sets, pairs = _sets(db)
    assert set(sets["block"]) == set(sets["l_block"]) == {"panda_hand", "robotiq_2f85"}
    assert pairs == [("l_block", "block", "panda_hand"), ("l_block", "block", "robotiq_2f85")]
    # the Franka Hand's grasps are untouched (same rows, same numbers)
    with Database(db) as d, d.session() as s:
        n = (
            s.connection()
            .exec_driver_sql(
                "SELECT count(*), total(width) + total(quality) + total(p0_x) FROM grasps g JOIN "
                "grasp_sets s ON s.id = g.grasp_set_id JOIN grippers r ON r.id = s.gripper_id "
                "WHERE r.name = 'panda_hand'"
            )
            .one()
        )
    assert n == (panda["grasps"], panda["grasps_sum"])
    again = run("build", "--task", TASKS / "paper_gen3.toml", "--db", db)
    assert again.output.count("unchanged") == 3
    # a stored part, by name, for a gripper: built from its stored mesh
    res = run("build", "--gripper", "robotiq_2f85", "--part", "block", "--db", db)
    assert "block: unchanged (" in res.output and "for robotiq_2f85" in res.output
    # --force rebuilds it whole: the grasps of both grippers, and both pairs (carried)
    res = run("build", "--gripper", "robotiq_2f85", "--part", "block", "--db", db, "--force")
    assert "block: rebuilt:" in res.output and "for robotiq_2f85" in res.output
    assert "the grasps for panda_hand rebuilt with it" in res.output
    assert res.output.count("l_block+block: rebuilt (one of its parts was rebuilt)") == 2
    sets2, pairs2 = _sets(db)
    assert sets2 == sets  # the same grasps (a pure function of the same inputs)
    assert pairs2 == pairs  # its 2F-85 pair rebuilt with it
    # JSON lines say which gripper
    res = run("build", "--task", TASKS / "paper_gen3.toml", "--db", db, "--json")
    out = [json.loads(ln) for ln in res.output.splitlines()]
    assert {r.get("gripper") for r in out} == {"robotiq_2f85"}
    assert [r["status"] for r in out] == ["unchanged"] * 3
    # show picks a gripper
    d = json.loads(run("show", "block", "--db", db, "--json", "--gripper", "robotiq_2f85").output)
    assert d["gripper"] == "robotiq_2f85" and d["grasps"] == sets["block"]["robotiq_2f85"]
    assert sorted(g["name"] for g in d["grippers"]) == ["panda_hand", "robotiq_2f85"]
    text = run("show", "block", "--db", db).output
    assert "for panda_hand" in text and "robotiq_2f85" in text
    png = tmp_path / "b.png"
    run("show", "block", "--db", db, "--gripper", "robotiq_2f85", "--render", png)
    assert png.stat().st_size > 1000


def test_changed_part_parameters_rebuild_every_grippers_grasps(tmp_path):
    db = tmp_path / "seed.sqlite"
    run("build", PARTS / "block.stl", "--db", db)
    run("build", PARTS / "block.stl", "--db", db, "--gripper", "robotiq_2f85")
    res = run("build", PARTS / "block.stl", "--db", db, "--seed", "3")
    assert "block: rebuilt:" in res.output
    assert "the grasps for robotiq_2f85 rebuilt with it" in res.output
    sets, _ = _sets(db)
    assert set(sets["block"]) == {"panda_hand", "robotiq_2f85"}
    with Database(db) as d, d.session() as s:
        params = s.connection().exec_driver_sql("SELECT params_json FROM grasp_sets").all()
    assert all(json.loads(p)["seed"] == 3 for (p,) in params)


def test_build_gripper_options_bad_input(tmp_path):
    from tests.conftest import TASKS

    db = tmp_path / "bad.sqlite"
    res = run("build", PARTS / "block.stl", "--db", db, "--gripper", "nope", ok=False)
    assert res.exit_code == 2
    assert "unknown gripper 'nope'" in res.output and "'robotiq_2f85'" in res.output
    assert "Traceback" not in res.output
    res = run(
        "build",
        "--task",
        TASKS / "paper_gen3.toml",
        "--gripper",
        "panda_hand",
        "--db",
        db,
        ok=False,
    )
    assert res.exit_code == 2 and "uses robotiq_2f85" in res.output
    run("build", PARTS / "block.stl", "--db", db)
    res = run("build", "--part", "nope", "--gripper", "robotiq_2f85", "--db", db, ok=False)
    assert res.exit_code == 2 and "no part 'nope'" in res.output and "'block'" in res.output
    res = run("build", "--part", "block", PARTS / "block.stl", "--db", db, ok=False)
    assert res.exit_code == 2 and "--part builds stored parts" in res.output
    res = run("build", "--part", "block", "--db", tmp_path / "none.sqlite", ok=False)
    assert res.exit_code == 2 and "no database" in res.output
    bad = tmp_path / "bad_robot.toml"
    text = (TASKS / "paper.toml").read_text().replace('"panda"', '"ur5"')
    bad.write_text(text.replace('"../parts/', f'"{PARTS}/'))
    res = run("build", "--task", bad, "--db", db, ok=False)
    assert res.exit_code == 2 and "unknown robot.model 'ur5'" in res.output
    assert "'gen3_robotiq_2f85'" in res.output and "'panda'" in res.output


def test_the_builder_takes_its_gripper_from_the_robots_data(tmp_path):
    """graspdb.build.builder.build_task knows grippers, not robots: it takes the gripper it
    builds for (and a task already read); the robot's data file names a task's gripper
    (planner.robot.build.task_gripper), and build_for_task builds for that one."""
    from graspdb.build.builder import build_task
    from graspdb.parts.task import load_task
    from planner.robot.build import build_for_task, task_gripper
    from tests.conftest import TASKS

    paper, gen3 = load_task(TASKS / "paper.toml"), load_task(TASKS / "paper_gen3.toml")
    assert task_gripper(paper).name == "panda_hand"
    assert task_gripper(gen3).name == "robotiq_2f85"
    with Database(tmp_path / "t.sqlite", create=True) as db:
        with pytest.raises(TypeError, match="gripper"):
            build_task(db, paper)  # no default robot -> gripper pairing in graspdb
        rep = build_for_task(db, paper)
        assert {r.gripper for r in rep.parts} == {"panda_hand"}
