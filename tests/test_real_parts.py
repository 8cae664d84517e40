"""Parts as users bring them (issue 10): wall and rim grasps, tight fits, gravity, the
bundled tasks that need them. Every plan called found passes check-plan --require-found
(timed)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

import planner
from assets.parts.make_parts import bore_block, make_parts, round_peg
from cli.main import cli
from graspdb import tolerances as tol
from graspdb.errors import BuildError
from graspdb.parts.task import load_task
from graspdb.store import Database, get_part, read_grasps
from planner import Options
from planner.robot.build import build_for_task
from planner.robot.robots import robot_for, robot_spec
from tests.conftest import TASKS, TEST_DB, db_content, run_check_plan

pytestmark = pytest.mark.slow  # real builds and plans

BUNDLED = ("cup", "wall", "slider")  # regrasp and paper are in the committed database


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    """The committed test database plus the bundled tasks of real parts."""
    path = tmp_path_factory.mktemp("real") / "real.sqlite"
    shutil.copy(TEST_DB, path)
    database = Database(path)
    for name in BUNDLED:
        build_for_task(database, load_task(TASKS / f"{name}.toml"))
    yield database
    database.close()


def _found_and_valid(plan, tmp_path):
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))
    rep = run_check_plan(plan, tmp_path)
    assert rep["exit"] == 0 and rep["valid"], json.dumps(rep.get("violations", rep))[:3000]
    return plan


def _grasps(plan, part):
    return [s for s in plan["steps"] if s["type"] == "grasp" and s["part"] == part]


def _width(step) -> float:
    c = np.array(step["contacts"])
    return float(np.linalg.norm(c[1] - c[0]))


def test_grasp_counts_of_the_bundled_parts_do_not_drop(demo_db):
    """At least as many grasps as before wall grasps (round 1's counts, seed 0)."""
    before = dict(block=2863, l_block=2303, peg=2168, socket=2785)
    with demo_db.session() as s:
        now = {n: get_part(s, n).grasp_set("panda_hand").n_grasps for n in before}
    assert all(now[n] >= before[n] for n in before), now


def test_wide_socket_has_only_wall_grasps_and_is_carried_by_one(db, tmp_path):
    """100 mm across every way (the jaw opens 80 mm): every grasp of the upright socket
    holds a wall (28 mm) with one finger in the 44 mm hole, and the plan carries it by one
    to the goal, then stands the peg (lying at first) in the hole."""
    with db.session() as s:
        rec = get_part(s, "wide_socket")
        g = read_grasps(s, rec.grasp_set("panda_hand").id)
    walls = np.isclose(g.width, 0.028, atol=1e-6)
    upright = np.isclose(g.width, 0.05, atol=1e-6)  # bottom to top: not on the table
    assert walls.sum() > 100 and np.all(walls | upright)
    plan = _found_and_valid(planner.plan(db, load_task(TASKS / "wall.toml")).document, tmp_path)
    held = _grasps(plan, "A")
    assert held and all(abs(_width(s) - 0.028) < 1e-4 for s in held)
    # one contact on the hole's wall, the other outside: the finger went into the hole
    for s in held:
        r = np.abs(np.array(s["contacts"])[:, :2]).max(axis=1)
        assert sorted(np.round(r, 4)) == [0.022, 0.05]
    assert plan["parts"]["B"]["final"][2][2] == pytest.approx(1.0, abs=1e-6)  # stood up


def test_a_cup_is_grasped_by_its_rim(tmp_path):
    """A square cup (60 mm, an 8 mm wall, a 44 mm pocket 40 mm deep): grasps across the
    wall at its top, one finger inside. (A flat pad meets the inside of a round wall only
    along a line, its edges first: inside a bore narrower than about 150 mm a pad that
    closes there digs in, so round cups are held from outside: see the README.)"""
    import manifold3d as m3d

    from assets.parts.make_parts import _box, _mesh

    cup = _box([-0.03, -0.03, 0], [0.03, 0.03, 0.05]) - _box(
        [-0.022, -0.022, 0.01], [0.022, 0.022, 0.06]
    )
    assert isinstance(cup, m3d.Manifold)
    _mesh(cup).export(tmp_path / "square_cup.stl")
    with Database(tmp_path / "cup.sqlite", create=True) as d:
        res = CliRunner().invoke(cli, ["build", str(tmp_path / "square_cup.stl"), "--db", d.url])
        assert res.exit_code == 0, res.output
        with d.session() as s:
            g = read_grasps(s, get_part(s, "square_cup").grasp_set().id)
    top = np.minimum(g.p0[:, 2], g.p1[:, 2]) > 0.04
    rim = np.isclose(g.width, 0.008, atol=1e-6) & top
    assert rim.sum() > 20, rim.sum()
    inner = np.minimum(np.abs(g.p0[rim, :2]).max(axis=1), np.abs(g.p1[rim, :2]).max(axis=1))
    np.testing.assert_allclose(inner, 0.022, atol=1e-6)  # one contact on the inside


def test_round_peg_goes_into_the_round_cup_at_half_a_millimetre(db, tmp_path):
    _found_and_valid(planner.plan(db, load_task(TASKS / "cup.toml")).document, tmp_path)


def test_slider_goes_in_sideways_and_rests_on_the_channel_floor(db, tmp_path):
    plan = _found_and_valid(planner.plan(db, load_task(TASKS / "slider.toml")).document, tmp_path)
    d = plan["search"]["chosen"]["direction"]
    assert abs(d[2]) < 1e-6 and abs(d[0]) > 0.99  # along the tunnel, not from above
    inserts = [s for s in plan["steps"] if s["type"] == "move" and s["label"] == "insert"]
    assert inserts
    # slid in INSERT_GAP above the floor (flush, the least sag catches the floor's edge
    # and drags the channel: planner/regrasp/part_motions.py), then lowered onto it
    i = plan["steps"].index(inserts[-1])
    lower, release = plan["steps"][i + 1 : i + 3]
    assert lower["label"] == "lower" and lower["holding"] == "B" and release["type"] == "release"
    robot = robot_for(robot_spec("panda"), np.asarray(plan["robot"]["base"]))
    ret, top, end = (
        robot.fk(np.asarray(q))[2, 3]
        for q in (inserts[-1]["path"][0], lower["path"][0], lower["path"][-1])
    )
    assert ret - end == pytest.approx(0.0, abs=1e-4)  # retracted at the assembled height
    assert top - end == pytest.approx(tol.INSERT_GAP, abs=1e-4)
    # every placement that would leave it hanging was refused when the pair was built
    res = CliRunner().invoke(cli, ["show", "channel+slider", "--db", db.url, "--json"])
    cands = json.loads(res.output)["candidates"]
    assert any("slider would fall" in c["reason"] for c in cands)


def test_regrasp_task_stands_the_peg_on_the_table_inside_the_socket(demo_db, tmp_path):
    plan = planner.plan(demo_db, load_task(TASKS / "regrasp.toml"), Options(seed=0)).document
    _found_and_valid(plan, tmp_path)
    foot = np.array(plan["parts"]["B"]["final"])[2, 3]
    assert foot == pytest.approx(0.0, abs=1e-9)  # on the table, inside the through-hole
    assert len(_grasps(plan, "B")) >= 2


# ---------------------------------------------------------------- tight fits


def _bore_task(tmp_path, clearance: float, radius: float = 0.01) -> object:
    bore_block(radius).export(tmp_path / "bore.stl")
    round_peg(radius - clearance).export(tmp_path / "pin.stl")
    text = (TASKS / "cup.toml").read_text()
    text = text.replace('"../parts/cup.stl"', '"bore.stl"')
    text = text.replace('"../parts/round_peg.stl"', '"pin.stl"')
    # the block's bore floor is 10 mm up, as the cup's
    path = tmp_path / "bore.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("clearance", [0.0005, 0.0002])
def test_round_peg_in_a_48_sided_blind_bore(tmp_path, clearance):
    """Built, planned and checked valid at 0.5 and 0.2 mm radial clearance: exact convex
    pieces (no error) let the peg slide in."""
    task = _bore_task(tmp_path, clearance)
    with Database(tmp_path / "fit.sqlite", create=True) as d:
        build_for_task(d, load_task(task))
        with d.session() as s:
            rec = get_part(s, "bore")
        assert rec.pieces_method == "exact" and rec.pieces_excess < 1e-5
        plan = planner.plan(d, load_task(task)).document
    _found_and_valid(plan, tmp_path)


def test_a_peg_larger_than_its_bore_is_refused_with_the_depth(tmp_path):
    task = _bore_task(tmp_path, -0.0002)  # 0.2 mm larger
    path = tmp_path / "fit.sqlite"
    Database(path, create=True).close()
    before = db_content(path)
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(path)])
    assert res.exit_code == 2
    assert res.output.count("\n") == 1 and "interpenetrate by 0.20 mm" in res.output
    assert db_content(path) == before
    with Database(path) as d, pytest.raises(BuildError, match=r"0\.20 mm"):
        build_for_task(d, load_task(task))


def test_a_relative_pose_gravity_cannot_hold_is_refused(tmp_path):
    """The peg 10 mm above the bottom of the socket's through-hole: in every stable
    placement it would slide out or fall: refused before anything is written."""
    text = (TASKS / "regrasp.toml").read_text()
    text = text.replace('"../parts/', f'"{TASKS.parent / "parts"}/')
    text = text.replace("relative = { xyz = [0.0, 0.0, 0.0]", "relative = { xyz = [0.0, 0.0, 0.01]")
    task = tmp_path / "hanging.toml"
    task.write_text(text)
    path = tmp_path / "g.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(path)])
    assert res.exit_code == 2 and res.output.count("\n") == 1
    assert "cannot stay at the assembly's relative pose" in res.output
    assert "would fall" in res.output or "would tip" in res.output
    with Database(path) as d, d.session() as s:
        assert not s.connection().exec_driver_sql("SELECT count(*) FROM parts").scalar()


def test_every_bundled_part_is_watertight_and_exactly_decomposed(demo_db):
    for name, mesh in make_parts().items():
        assert mesh.is_watertight, name
    with demo_db.session() as s:
        for n in ("block", "l_block", "peg", "socket"):
            rec = get_part(s, n)
            assert rec.pieces_method in ("hull", "exact") and rec.pieces_excess == 0.0
