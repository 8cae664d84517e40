"""Mesh repair (graspdb/parts/repair.py): each defect kind, the report's numbers, the bound."""

from __future__ import annotations

import json
import re
import sqlite3

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from cli.main import cli
from graspdb.errors import MeshError
from graspdb.parts.part import geometry_sha256, load_part
from graspdb.parts.repair import RepairReport, repair_mesh
from tests.conftest import ASSETS

pytestmark = pytest.mark.slow  # repairs of third-party meshes

THIRD = ASSETS / "thirdparty" / "robosuite"
BOX = (0.04, 0.03, 0.02)  # [m], centred on the origin


def _box():
    b = trimesh.creation.box(BOX)
    return np.asarray(b.vertices, dtype=np.float64), np.asarray(b.faces, dtype=np.int64)


def _closed(v, f):
    m = trimesh.Trimesh(v, f, process=False)
    return m.is_watertight and m.is_winding_consistent and m.volume > 0


def _same_as_box(v, f):
    bv, bf = _box()
    return geometry_sha256(v, f) == geometry_sha256(bv, bf)


def test_clean_mesh_is_untouched():
    v, f = _box()
    v2, f2, rep, _ = repair_mesh(v, f)
    assert not rep.changed and rep.summary() == "none"
    assert np.array_equal(v2, v) and np.array_equal(f2, f)
    assert rep.volume_after == pytest.approx(np.prod(BOX))


def test_hole_box_without_its_top_face():
    """Nothing of the input moves (removed = 0); the new top lies up to 15 mm (half the
    face's 30 mm side) from the input surface (added); the volume about the centre grows
    by the missing face's cone, 40 x 30 mm x 10 mm / 3 = 4 cm^3."""
    v, f = _box()
    top = trimesh.Trimesh(v, f, process=False).triangles_center[:, 2] > 0.0099
    assert top.sum() == 2
    with pytest.raises(MeshError) as exc:
        repair_mesh(v, f[~top], "open_box.stl")
    msg = str(exc.value)
    assert "\n" not in msg
    # sampled: a lower bound within one sampling step of the true 15 mm
    assert re.search(r"^open_box.stl: the repair moves the surface by up to 1[45](\.\d)? mm", msg)
    assert "bound 0.539 mm" in msg and "--max-repair 16" in msg
    v2, f2, rep, _ = repair_mesh(v, f[~top], max_distance=0.016)
    assert _closed(v2, f2) and len(f2) == 12  # the top, triangulated again
    assert rep.operations == ("filled 1 holes (4 open edges)",)
    assert rep.open_edges == 4 and rep.nonmanifold_edges == 0
    assert rep.removed == pytest.approx(0.0, abs=1e-9)
    assert 0.015 - 1e-9 <= rep.added + rep.step and rep.added <= 0.015 + 1e-9
    assert rep.hausdorff == rep.added and rep.step < 0.001
    assert rep.volume_before == pytest.approx(24e-6 - 4e-6, rel=1e-9)
    assert rep.volume_after == pytest.approx(24e-6, rel=1e-9)
    assert rep.volume_change == pytest.approx(4 / 24, rel=1e-9)


def test_small_hole_is_accepted_by_default():
    b = trimesh.creation.box([0.1, 0.1, 0.1]).subdivide_to_size(0.007)
    v, f = np.asarray(b.vertices), np.asarray(b.faces)
    v2, f2, rep, _ = repair_mesh(v, f[1:])
    assert _closed(v2, f2)
    assert rep.operations == ("filled 1 holes (3 open edges)",)
    # the patch's farthest point from the hole's rim: under the 1.73 mm default bound
    assert 0.0005 < rep.hausdorff < 0.01 * np.sqrt(3) * 0.1
    assert rep.volume_after == pytest.approx(1e-3, rel=1e-9)


def test_duplicate_vertices_are_merged():
    v, f = _box()
    soup_v, soup_f = v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)
    v2, f2, rep, _ = repair_mesh(soup_v, soup_f)
    assert _same_as_box(v2, f2)
    assert rep.operations == ("merged 28 duplicate vertices",) and rep.hausdorff == 0
    # STL stores every corner separately: there merging is the format, not a repair.
    assert not repair_mesh(soup_v, soup_f, soup=True)[2].changed


def test_near_duplicate_vertices_are_welded():
    v, f = _box()
    soup_v = v[f].reshape(-1, 3) + np.random.default_rng(0).uniform(-2e-7, 2e-7, (36, 3))
    v2, f2, rep, _ = repair_mesh(soup_v, np.arange(36).reshape(-1, 3), soup=True)
    assert _closed(v2, f2)
    assert rep.operations == ("welded 28 vertices closer than 1 um",)
    assert rep.hausdorff < 1e-6


def test_flipped_faces_and_inverted_mesh():
    v, f = _box()
    some = f.copy()
    some[[0, 3, 7]] = some[[0, 3, 7]][:, ::-1]
    v2, f2, rep, _ = repair_mesh(v, some)
    assert _same_as_box(v2, f2)
    assert rep.operations == ("made the winding consistent (3 faces flipped)",)
    assert rep.hausdorff == 0 and rep.volume_after == pytest.approx(24e-6)
    v3, f3, rep3, _ = repair_mesh(v, f[:, ::-1])
    assert _same_as_box(v3, f3) and rep3.operations == ("inverted inward-facing normals",)
    assert rep3.volume_before == pytest.approx(-24e-6) and rep3.volume_change == pytest.approx(2)


def test_degenerate_faces_are_removed():
    v, f = _box()
    bad = np.array([[0, 0, 1], [2, 5, 5], [0, 1, 0]])
    v2, f2, rep, _ = repair_mesh(v, np.vstack([f, bad]))
    assert _same_as_box(v2, f2)
    assert rep.operations == ("removed 3 degenerate faces",) and rep.hausdorff == 0


def test_crack_t_junction_is_closed():
    """A face split on one side of an edge only (the other side keeps the long edge):
    3 open edges, a zero-width crack, closed without moving anything."""
    v, f = _box()
    m = trimesh.Trimesh(v, f, process=False)
    fi = 0
    a, b, c = f[fi]
    mid = (v[a] + v[b]) / 2
    v = np.vstack([v, mid])
    p = len(v) - 1
    f = np.vstack([np.delete(f, fi, axis=0), [[a, p, c], [p, b, c]]])
    assert not trimesh.Trimesh(v, f, process=False).is_watertight
    v2, f2, rep, _ = repair_mesh(v, f)
    assert _closed(v2, f2) and rep.open_edges == 3
    assert rep.operations == ("closed cracks (T-junctions) by splitting 1 faces",)
    assert rep.hausdorff < 1e-9 and rep.volume_after == pytest.approx(m.volume)


def test_self_intersection_overlapping_bodies_are_united():
    """Two overlapping boxes in one file: their union, exactly (manifold3d); the walls of
    each inside the other bound no material and do not count as moved surface."""
    a = trimesh.creation.box([0.04, 0.04, 0.04])
    b = trimesh.creation.box([0.04, 0.04, 0.04])
    b.apply_translation([0.02, 0.01, 0.005])
    m = trimesh.util.concatenate([a, b])
    v2, f2, rep, _ = repair_mesh(m.vertices, m.faces)
    assert _closed(v2, f2)
    union = 2 * 64e-6 - 0.02 * 0.03 * 0.035
    assert rep.volume_after == pytest.approx(union, rel=1e-9)
    assert rep.volume_before == pytest.approx(128e-6, rel=1e-9)
    assert rep.operations[-1].startswith("united 2 shells with manifold3d (overlap 21 cm^3)")
    assert rep.hausdorff < 1e-9


def test_self_intersection_within_one_shell_is_removed():
    """A box with one corner pushed through the opposite face: the crossing faces are
    removed and the gap filled; the spike's 5 mm beyond that face is measured."""
    b = trimesh.creation.box([0.04, 0.04, 0.04]).subdivide_to_size(0.02)
    v = np.asarray(b.vertices).copy()
    v[np.argmax(v.sum(axis=1))] = [-0.025, 0.0, 0.0]
    v2, f2, rep, _ = repair_mesh(v, b.faces, max_distance=0.01)
    assert _closed(v2, f2)
    assert rep.operations[0].startswith("removed ") and "self-intersecting" in rep.operations[0]
    assert rep.removed == pytest.approx(0.005, abs=1e-3)
    with pytest.raises(MeshError, match=r"moves the surface by up to .* --max-repair"):
        repair_mesh(v, b.faces)


def test_non_manifold_edges_split_into_sheets():
    """A box with an open-bottomed box on top, on the same rim vertices (three faces on
    each rim edge, like robosuite's bottle): split into sheets, the open one closed, the
    bodies united; the shared wall ends inside and nothing moved."""
    lo = trimesh.creation.box(bounds=[[0, 0, 0], [0.02, 0.02, 0.02]])
    hi = trimesh.creation.box(bounds=[[0, 0, 0.02], [0.02, 0.02, 0.04]])
    hi = trimesh.Trimesh(hi.vertices, hi.faces[hi.triangles_center[:, 2] > 0.0201])
    m = trimesh.util.concatenate([lo, hi])
    m.merge_vertices()
    v2, f2, rep, _ = repair_mesh(m.vertices, m.faces)
    assert _closed(v2, f2)
    assert rep.nonmanifold_edges == 4
    # the lower box's walls, its top (the shared wall) and the upper box
    assert rep.operations[0] == "split 4 non-manifold edges into 3 sheets"
    assert "dropped 1 sheets that enclose no volume" in rep.operations
    assert rep.volume_after == pytest.approx(0.02 * 0.02 * 0.04, rel=1e-9)
    assert rep.hausdorff < 1e-9


def test_report_json_round_trip():
    v, f = _box()
    _, _, rep, _ = repair_mesh(v, f[1:], max_distance=0.05)
    back = RepairReport.from_json(rep.to_json())
    assert back == rep and json.loads(rep.to_json())["operations"] == list(rep.operations)


def test_repair_is_deterministic():
    for name in ("milk", "bottle"):
        a = load_part(THIRD / f"{name}.stl")
        b = load_part(THIRD / f"{name}.stl")
        assert a.geometry_sha256 == b.geometry_sha256
        assert a.repair.to_json() == b.repair.to_json()


# ------------------------------------------------------------------ third-party meshes

# robosuite 1.5.2's object meshes (MIT): open edges as counted by a viewer, the repair's
# operations and its measured change (the README's third-party table).
THIRD_PARTY = {
    "cereal": (3, 0, ("degenerate", "T-junctions")),
    "milk": (17, 0, ("degenerate", "T-junctions")),
    "bottle": (0, 6, ("non-manifold", "filled", "united 2 shells")),
    "can": (92, 0, ("welded",)),
}


@pytest.mark.parametrize("name", sorted(THIRD_PARTY))
def test_third_party_meshes_are_repaired(name):
    open_edges, nonmanifold, words = THIRD_PARTY[name]
    raw = trimesh.load(THIRD / f"{name}.stl", force="mesh", process=False)
    assert not trimesh.Trimesh(raw.vertices, raw.faces, validate=True).is_watertight
    part = load_part(THIRD / f"{name}.stl")
    rep = part.repair
    assert part.mesh.is_watertight and part.mesh.is_winding_consistent and part.volume > 0
    assert rep.open_edges == open_edges and rep.nonmanifold_edges == nonmanifold
    ops = "; ".join(rep.operations)
    assert all(w in ops for w in words), ops
    assert rep.hausdorff < 1e-6  # nothing real was moved: cracks, float32 gaps, a shared wall
    if name == "bottle":  # the open input's volume counts the internal wall's cone
        assert rep.volume_change == pytest.approx(-0.049, abs=0.005)
    else:
        assert abs(rep.volume_change) < 1e-3


# ------------------------------------------------------------------ through the CLI


def _rows(db):
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT name, repair_json FROM parts ORDER BY name").fetchall()


def test_cli_refuses_beyond_the_bound_then_accepts_with_the_flag(tmp_path):
    v, f = _box()
    top = trimesh.Trimesh(v, f, process=False).triangles_center[:, 2] > 0.0099
    path = tmp_path / "open_box.obj"
    trimesh.Trimesh(v, f[~top], process=False).export(path)
    db = tmp_path / "g.sqlite"
    runner = CliRunner()
    ok = runner.invoke(cli, ["build", str(ASSETS / "parts" / "block.stl"), "--db", str(db)])
    assert ok.exit_code == 0, ok.output
    before = _rows(db)
    res = runner.invoke(cli, ["build", str(path), "--db", str(db), "--samples", "300"])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "moves the surface by up to 14.9 mm" in lines[0]
    assert "--max-repair 16" in lines[0]
    assert _rows(db) == before
    res = runner.invoke(
        cli, ["build", str(path), "--db", str(db), "--samples", "300", "--max-repair", "16"]
    )
    assert res.exit_code == 0, res.output
    assert "open_box: built" in res.output and "filled 1 holes" in res.output
    assert re.search(r"Hausdorff 14\.\d+ mm, volume \+16\.67 %", res.output)
    d = json.loads(runner.invoke(cli, ["show", "open_box", "--db", str(db), "--json"]).output)
    assert d["repair"]["operations"] == ["filled 1 holes (4 open edges)"]
    assert d["repair"]["hausdorff"] == pytest.approx(0.015, abs=d["repair"]["step"])
    text = runner.invoke(cli, ["show", "open_box", "--db", str(db)]).output
    assert "repair: filled 1 holes (4 open edges); 4 open and 0 non-manifold edges" in text
    assert "(+16.67 %)" in text
    block = runner.invoke(cli, ["show", "block", "--db", str(db)]).output
    assert "repair: none" in block
    bad = runner.invoke(cli, ["build", str(path), "--db", str(db), "--max-repair", "nan"])
    assert bad.exit_code == 2 and "--max-repair" in bad.output


def test_build_task_passes_the_flag(tmp_path):
    """--max-repair reaches the task's meshes: the open box is refused, then accepted."""
    v, f = _box()
    top = trimesh.Trimesh(v, f, process=False).triangles_center[:, 2] > 0.0099
    v = v + [0, 0, 0.01]  # resting on z = 0
    trimesh.Trimesh(v, f[~top], process=False).export(tmp_path / "open_box.obj")
    block = trimesh.load(ASSETS / "parts" / "block.stl")
    block.export(tmp_path / "block.stl")
    task = tmp_path / "t.toml"
    task.write_text(
        'format = "graspdb-task/1"\n[robot]\nmodel = "panda"\n'
        "[table]\nheight = 0.0\ncenter = [0.5, 0.0]\nsize = [1.0, 1.2]\n"
        '[parts.A]\nmesh = "block.stl"\ninitial = { xyz = [0.45, -0.25, 0.0], rpy = [0, 0, 0] }\n'
        '[parts.B]\nmesh = "open_box.obj"\n'
        "initial = { xyz = [0.45, 0.25, 0.0], rpy = [0, 0, 0] }\n"
        "[assembly]\nrelative = { xyz = [0.0, 0.0, 0.04], rpy = [0, 0, 0] }\nat = [0.5, 0.0]\n"
    )
    db = tmp_path / "g.sqlite"
    runner = CliRunner()
    res = runner.invoke(cli, ["build", "--task", str(task), "--db", str(db)])
    assert res.exit_code == 2 and "--max-repair 16" in res.output, res.output
    assert not db.exists() or _rows(db) == []
    res = runner.invoke(cli, ["build", "--task", str(task), "--db", str(db), "--max-repair", "16"])
    assert res.exit_code == 0, res.output
    assert [r[0] for r in _rows(db)] == ["block", "open_box"]


# ------------------------------------------------------------------ the bundled task


def test_cereal_task_repaired_box_into_our_holder(tmp_path):
    """assets/tasks/cereal.toml: robosuite's cereal box (3 open edges, repaired when
    loaded) stands on the floor of our holder's pocket; built, planned, and checked."""
    import subprocess

    import planner
    from graspdb.parts.task import load_task
    from graspdb.store import Database, get_part
    from planner import Options
    from planner.robot.build import build_for_task
    from tests.conftest import CHECK_PLAN, TASKS

    with Database(tmp_path / "c.sqlite", create=True) as db:
        rep = build_for_task(db, load_task(TASKS / "cereal.toml"))
        assert rep.pair.accepted >= 1
        cereal = next(r for r in rep.parts if r.name == "cereal")
        assert cereal.repair.open_edges == 3 and cereal.repair.hausdorff < 1e-6
        with db.session() as s:
            stored = get_part(s, "cereal")
        assert stored.repair["open_edges"] == 3
        plan = planner.plan(db, load_task(TASKS / "cereal.toml"), Options(seed=0)).document
    assert plan["status"] == "found", json.dumps(plan.get("search", {}))[:2000]
    assert plan["parts"]["B"]["mesh"].endswith("cereal.stl")  # the file as given
    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    proc = subprocess.run(
        [str(CHECK_PLAN), str(path), "--require-found"],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]


def _folded_tube(depth: float) -> tuple[np.ndarray, np.ndarray]:
    """A socket-like tube (bore 5.1 mm, wall 1.4 mm, 10 mm tall, 64 facets, rings of
    vertices up its outer wall) whose outer wall is pushed in by ``depth`` [m] over a
    patch: one shell whose outer wall crosses its bore (a fold). Our repair gives up."""
    import manifold3d as m3d

    r_in, r_out, h, rings = 5.1, 6.5, 10.0, 6
    prof = [(r_in, 0.0), (r_out, 0.0)] + [(r_out, h * k / rings) for k in range(1, rings)]
    prof += [(r_out, h), (r_in, h)] + [(r_in, h * k / rings) for k in range(rings - 1, 0, -1)]
    man = m3d.Manifold.revolve(m3d.CrossSection([np.asarray(prof)]), circular_segments=64)
    out = man.to_mesh64()
    v = np.asarray(out.vert_properties, dtype=np.float64)[:, :3] * 1e-3
    f = np.asarray(out.tri_verts, dtype=np.int64)
    r, th = np.linalg.norm(v[:, :2], axis=1), np.arctan2(v[:, 1], v[:, 0])
    sel = (r > 6e-3) & (np.abs(th) < 0.15) & (v[:, 2] > 1e-3) & (v[:, 2] < 9e-3)
    v[sel, :2] *= ((r[sel] - depth) / r[sel])[:, None]
    return v, f


def test_a_folded_shell_is_repaired_by_meshfix_and_measured():
    from graspdb.parts.mesh_ops import crossing_faces, is_closed, remove_crossings

    v, f = _folded_tube(1.5e-3)
    assert len(crossing_faces(v, f)) > 0
    # ours alone gives up on it (it leaves the shell open)
    cv, cf, _ = remove_crossings(v, f, "fold")
    assert not is_closed(cf)
    v2, f2, rep, _ = repair_mesh(v, f, "fold", max_distance=1.3e-3)
    assert _closed(v2, f2) and len(crossing_faces(v2, f2)) == 0
    assert any(op.startswith("MeshFix removed the self-intersections") for op in rep.operations)
    # the fold (1.5 mm deep, 0.1 mm through the bore) is gone: measured as ever
    assert 0.8e-3 < rep.hausdorff <= 1.3e-3 and rep.step > 0
    a = repair_mesh(v, f, "fold", max_distance=1.3e-3)
    assert geometry_sha256(a[0], a[1]) == geometry_sha256(v2, f2)  # deterministic
    with pytest.raises(MeshError, match=r"moves the surface by up to .* --max-repair 1\.\d"):
        repair_mesh(v, f, "fold")  # the default bound: 1 % of the diagonal, 0.21 mm


def test_without_pymeshfix_the_fold_is_refused_naming_it(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pymeshfix", None)  # import fails
    v, f = _folded_tube(1.5e-3)
    with pytest.raises(MeshError, match=r"intersects itself .* pip install pymeshfix"):
        repair_mesh(v, f, "fold", max_distance=np.inf)


def test_cli_builds_a_folded_socket_and_refuses_one_that_moves_too_far(tmp_path):
    runner = CliRunner()
    db = tmp_path / "g.sqlite"
    for name, depth in (("fold_small", 1.5e-3), ("fold_deep", 3e-3)):
        v, f = _folded_tube(depth)
        trimesh.Trimesh(v, f, process=False).export(tmp_path / f"{name}.stl")
    args = ["--db", str(db), "--samples", "300", "--max-repair", "1.3"]
    ok = runner.invoke(cli, ["build", str(tmp_path / "fold_small.stl"), *args])
    assert ok.exit_code == 0, ok.output
    assert "fold_small: built" in ok.output and "MeshFix removed" in ok.output
    assert re.search(r"Hausdorff 1\.\d+ mm", ok.output)
    before = _rows(db)
    bad = runner.invoke(cli, ["build", str(tmp_path / "fold_deep.stl"), *args])
    assert bad.exit_code == 2
    lines = [ln for ln in bad.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "moves the surface by up to 1.5" in lines[0]
    assert _rows(db) == before
