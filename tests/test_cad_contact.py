"""CAD contact tolerance at a task's assembled pose (issue 21, item 2): a CAD pin through
a curved socket standing 0.05 mm below the table is built (reported as contact) and
planned; 0.3 mm below is refused with exit 2 and the database unchanged; a carton in a
bottomless sleeve stands on the table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

import planner
from assets.parts.make_parts import _box, _mesh
from cli.main import cli
from graspdb.errors import BuildError
from graspdb.offers.placements import stable_placements
from graspdb.pairs.assembly import check_supported
from graspdb.parts.part import decomposition, load_part
from graspdb.parts.task import load_task
from graspdb.store import Database, get_part
from planner.robot.build import build_for_task
from tests.conftest import db_content, run_check_plan
from tests.test_exact_contact import pin, socket

pytestmark = pytest.mark.slow  # CAD-like builds and plans

TASK = """format = "graspdb-task/1"
[robot]
model = "panda"
[table]
height = 0.0
center = [0.5, 0.0]
size   = [1.0, 1.2]
[parts.A]
mesh    = "{a}"
initial = {{ xyz = [0.45, -0.25, 0.0], rpy = [0.0, 0.0, 0.0] }}
[parts.B]
mesh    = "{b}"
initial = {{ xyz = [0.45, 0.22, 0.0], rpy = [0.0, 0.0, 0.0] }}
[assembly]
relative = {{ xyz = [0.0, 0.0, {z}], rpy = [0.0, 0.0, 0.0] }}
at       = [0.5, 0.0]
"""


def _pin_task(folder: Path, below: float) -> Path:
    """The 128-sided pin through the socket's bore (0.05 mm clearance), its foot
    ``below`` [m] under the socket's bottom (the table, with the socket upright)."""
    socket().export(folder / "socket.stl")
    pin().export(folder / "pin.stl")
    path = folder / f"pin_{below * 1e6:.0f}um.toml"
    path.write_text(TASK.format(a="socket.stl", b="pin.stl", z=-below))
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cad")
    task = _pin_task(folder, 5e-5)
    db = folder / "cad.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(db), "--json"])
    assert res.exit_code == 0, res.output
    return task, db, [json.loads(ln) for ln in res.output.splitlines() if ln.startswith("{")]


def test_a_pin_005_mm_below_the_table_is_built_and_reported_as_contact(built):
    _, _, lines = built
    pair = next(r for r in lines if r["kind"] == "pair")
    assert pair["status"] == "built" and pair["accepted"] >= 1
    assert any(
        "pin: 0.05 mm below the table taken as contact" in c and "socket as the base" in c
        for c in pair["contacts"]
    ), pair["contacts"]
    # the socket upright is one of the accepted stances (it used to be refused)
    res = CliRunner().invoke(cli, ["show", "socket+pin", "--db", str(built[1]), "--json"])
    cands = json.loads(res.output)["candidates"]
    assert any(c["base"] == "socket" and c["status"] == "ok" for c in cands)
    # (upside down the pin is 30 mm into the table: that stance stays refused)
    assert not any("would be 0." in c["reason"] for c in cands)


def test_a_pin_on_the_floor_of_a_curved_blind_bore_plans_and_passes_the_checker(tmp_path):
    """The pin stands on the floor of a blind 128-sided bore (0.05 mm clearance): the
    socket's convex pieces (coacd: more than 400 reflex edges) bulge into the bore by
    more than the planner's contact tolerance; the relative pose is measured on the
    meshes when built, the insertion online against the socket's mesh."""
    socket(blind=0.015).export(tmp_path / "socket.stl")
    pin().export(tmp_path / "pin.stl")
    task = tmp_path / "blind.toml"
    task.write_text(TASK.format(a="socket.stl", b="pin.stl", z=0.005))  # on the bore's floor
    with Database(tmp_path / "blind.sqlite", create=True) as d:
        build_for_task(d, load_task(task))
        with d.session() as s:
            rec = get_part(s, "socket")
        plan = planner.plan(d, load_task(task)).document
    assert plan["status"] == "found", json.dumps(plan["search"].get("causes"))
    assert plan["parts"]["B"]["final"][2][3] == pytest.approx(0.005, abs=1e-9)
    rep = run_check_plan(plan, tmp_path)
    assert rep["exit"] == 0 and rep["valid"], (
        rec.pieces_method,
        rec.pieces_excess,
        json.dumps(rep.get("violations", rep))[:3000],
    )


def test_a_pin_03_mm_below_the_table_is_refused_with_exit_2(tmp_path):
    task = _pin_task(tmp_path, 3e-4)
    db = tmp_path / "refused.sqlite"
    Database(db, create=True).close()
    before = db_content(db)
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(db)])
    assert res.exit_code == 2, res.output
    assert res.output.count("\n") == 1 and "Traceback" not in res.output
    assert "pin would be 0.30 mm below the table with socket standing on it" in res.output
    assert "up to 0.1 mm is contact" in res.output
    assert db_content(db) == before


def test_the_text_output_names_the_contact():
    from cli.build import summary
    from graspdb.build.buildreport import PairReport, Status

    note = "pin: 0.05 mm below the table taken as contact (with socket as the base; planned..."
    rep = PairReport("socket", "pin", Status.BUILT, 2, 6, 1.5, gripper="g", contacts=(note,))
    assert summary(rep).endswith(f"in 1.50 s; {note}")


def _part(tmp_path: Path, name: str, mesh):
    mesh.export(tmp_path / f"{name}.stl")
    part = load_part(tmp_path / f"{name}.stl")
    return part, decomposition(part).pieces, stable_placements(part.mesh, part.com)


@pytest.mark.parametrize("below", [0.0, 5e-5])
def test_a_carton_in_a_bottomless_sleeve_is_held_by_the_table(tmp_path, below):
    """A 44 x 44 x 160 mm carton standing in a 48 mm square sleeve 60 mm tall (no floor):
    the sleeve upright holds nothing, the table holds the carton (as check-plan's support
    rule says: moved 3 mm down it meets the table)."""
    sleeve = _box([-0.028, -0.028, 0.0], [0.028, 0.028, 0.06]) - _box(
        [-0.024, -0.024, -0.01], [0.024, 0.024, 0.07]
    )
    carton = _box([-0.022, -0.022, 0.0], [0.022, 0.022, 0.16])
    a, pa, sa = _part(tmp_path, "sleeve", _mesh(sleeve))
    b, pb, sb = _part(tmp_path, "carton", _mesh(carton))
    rel = np.eye(4)
    rel[2, 3] = -below
    check_supported(a, b, rel, pa, pb, sa, sb)  # no BuildError
    rel[2, 3] = 0.01  # 10 mm up: nothing holds it in a sleeve without a floor
    with pytest.raises(BuildError, match="would fall|would tip"):
        check_supported(a, b, rel, pa, pb, sa, sb)


def test_a_format_2_build_reports_its_cad_contacts(tmp_path):
    """graspdb-task/2: a block on a plate overlapping it by 0.05 mm, and a bar beside the
    plate standing 0.05 mm below the plate's bottom (the table, with the plate on it):
    built, and both reported as contact, in --json and in the text output."""
    from tests.copykit import bar, task_2

    plate = bar(tmp_path / "plate.stl", (0.06, 0.06, 0.02))
    block = bar(tmp_path / "block.stl", (0.03, 0.03, 0.02))
    post = bar(tmp_path / "post.stl", (0.02, 0.02, 0.03))
    task = task_2(
        tmp_path / "stack.toml",
        [
            ("plate", plate, ((0.5, -0.2, 0.0), 0.0), (0.0, 0.0, 0.0)),
            ("block", block, ((0.4, 0.2, 0.0), 0.0), (0.0, 0.0, 0.02 - 5e-5)),
            ("post", post, ((0.6, 0.2, 0.0), 0.0), (0.04, 0.0, -5e-5)),
        ],
    )
    db = tmp_path / "stack.sqlite"
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(db), "--json"])
    assert res.exit_code == 0, res.output
    lines = [json.loads(ln) for ln in res.output.splitlines() if ln.startswith("{")]
    dis = next(r for r in lines if r["kind"] == "disassembly")
    assert dis["stances"] >= 1
    notes = dis["contacts"]
    assert any(n.startswith("plate-block: 0.05 mm overlap taken as contact") for n in notes), notes
    assert any("post#" in n and "0.05 mm below the table taken as contact" in n for n in notes)
    assert not any("plate#" in n or "block#" in n for n in notes if "below the table" in n)
    # the text output names them too, and an unchanged rebuild still does
    res = CliRunner().invoke(cli, ["build", "--task", str(task), "--db", str(db)])
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if "stances usable" in ln)
    assert "unchanged" in line and "plate-block: 0.05 mm overlap taken as contact" in line
    assert "0.05 mm below the table taken as contact" in line


@pytest.mark.parametrize("poke", [3e-4, 8e-4])
def test_a_cylinder_poking_under_the_table_only_with_its_box_on_a_side_is_supported(tmp_path, poke):
    """A cylinder standing on a box's top, wider than the box is deep: with the box lying
    on that side the cylinder's round side would be ``poke`` under the table (an edge, no
    foot). That stance is not usable; the upright one holds, so the pair is not refused
    as a CAD error (the pin standing 0.3 mm into the table, a foot, still is)."""
    bx, by, bz, r = 0.03, 0.05, 0.03, 0.015 + poke
    box = _box([-bx / 2, -by / 2, 0.0], [bx / 2, by / 2, bz])
    cyl = trimesh.creation.cylinder(radius=r, height=0.04, sections=48)
    cyl.apply_translation([0.0, 0.0, 0.02])
    a, pa, sa = _part(tmp_path, "box", _mesh(box))
    b, pb, sb = _part(tmp_path, "cyl", cyl)
    rel = np.eye(4)
    rel[2, 3] = bz + 0.0005
    check_supported(a, b, rel, pa, pb, sa, sb)  # no BuildError
