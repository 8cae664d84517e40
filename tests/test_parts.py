"""Mesh loading and validation: every bad input is a one-line MeshError."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from graspdb.errors import MeshError
from graspdb.parts.part import convex_pieces, geometry_sha256, load_part, pieces_excess
from tests.conftest import PARTS


def _write(tmp_path, name, mesh):
    path = tmp_path / name
    mesh.export(path)
    return path


def test_demo_parts_load_and_rest_on_z0():
    for name in ("l_block", "block", "peg", "socket"):
        part = load_part(PARTS / f"{name}.stl")
        assert part.name == name
        assert part.mesh.is_watertight and part.volume > 0
        assert abs(part.vertices[:, 2].min()) < 1e-9
        assert len(part.file_sha256) == 64 and len(part.geometry_sha256) == 64


def test_l_block_mass_properties():
    part = load_part(PARTS / "l_block.stl")
    # 80x40x20 leg + 20x40x60 leg: volume 112 cm^3, com x = -0.036/2.8 * 1e-1 m.
    assert part.volume == pytest.approx(0.08 * 0.04 * 0.02 + 0.02 * 0.04 * 0.06, rel=1e-6)
    assert part.com[0] == pytest.approx(-0.03 * 0.0012 / 0.0028, abs=1e-6)
    assert part.com[2] == pytest.approx((0.0016 * 0.01 + 0.0012 * 0.05) / 0.0028, abs=1e-6)


def test_geometry_hash_ignores_file_format(tmp_path):
    stl = load_part(PARTS / "block.stl")
    obj = load_part(_write(tmp_path, "block.obj", stl.mesh))
    assert obj.geometry_sha256 == stl.geometry_sha256
    assert obj.file_sha256 != stl.file_sha256


def test_scale_changes_geometry(tmp_path):
    mm = trimesh.creation.box([40.0, 30.0, 20.0])
    path = _write(tmp_path, "box_mm.stl", mm)
    with pytest.raises(MeshError, match=r"looks like millimetres.*--scale 0.001"):
        load_part(path)
    part = load_part(path, scale=0.001)
    assert np.allclose(part.extents, [0.04, 0.03, 0.02])


@pytest.mark.parametrize(
    "content, match",
    [
        (b"", "the file is empty"),
        (b"this is not a mesh at all\n" * 5, "not a readable stl mesh|no triangles"),
        (b"solid x\nendsolid x\n", "no triangles|not a readable"),
    ],
)
def test_unreadable_files(tmp_path, content, match):
    path = tmp_path / "bad.stl"
    path.write_bytes(content)
    with pytest.raises(MeshError, match=match) as exc:
        load_part(path)
    assert "\n" not in str(exc.value)


def test_missing_file_and_wrong_suffix(tmp_path):
    with pytest.raises(MeshError, match="cannot read the file"):
        load_part(tmp_path / "nope.stl")
    txt = tmp_path / "part.txt"
    txt.write_text("hello")
    with pytest.raises(MeshError, match="not a mesh file"):
        load_part(txt)


def test_nan_vertices(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text(
        "v 0 0 0\nv 0.02 0 0\nv 0 nan 0\nv 0 0 0.02\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    with pytest.raises(MeshError, match="NaN or infinite"):
        load_part(path)


def test_degenerate_flat_mesh(tmp_path):
    path = tmp_path / "flat.obj"
    path.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0.05 0.05 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(MeshError, match="degenerate|not watertight"):
        load_part(path)


def test_too_small(tmp_path):
    path = _write(tmp_path, "tiny.stl", trimesh.creation.box([0.002, 0.002, 0.002]))
    with pytest.raises(MeshError, match="under 5 mm"):
        load_part(path)


def test_repairable_hole_is_repaired(tmp_path):
    """One missing triangle of a 40 x 30 mm face: the patch lies up to ~7 mm from the given
    surface, over the default bound (1 % of the diagonal); accepted with max_repair."""
    box = trimesh.creation.box([0.04, 0.03, 0.02])
    open_box = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    assert not open_box.is_watertight
    path = _write(tmp_path, "open_box.stl", open_box)
    with pytest.raises(MeshError, match=r"moves the surface by up to .* --max-repair"):
        load_part(path)
    part = load_part(path, max_repair=0.02)
    assert part.mesh.is_watertight
    assert part.repaired == ("filled 1 holes (3 open edges)",)
    assert part.repair.open_edges == 3 and 0.002 < part.repair.hausdorff < 0.02
    assert part.volume == pytest.approx(0.04 * 0.03 * 0.02, rel=1e-6)
    assert part.source_bytes == path.read_bytes()  # the file as given, for provenance


def test_unrepairable_is_refused(tmp_path):
    tube = trimesh.creation.annulus(r_min=0.01, r_max=0.02, height=0.03, sections=32)
    # Drop the top ring of faces: an annulus-shaped hole. Each of its two loops can be
    # filled, but the caps lie up to 10 mm from the given surface: refused by the bound.
    top = tube.triangles_center[:, 2] > 0.0149
    opened = trimesh.Trimesh(tube.vertices, tube.faces[~top], process=False)
    with pytest.raises(MeshError, match=r"tube.stl: the repair moves the surface by up to 9\.\d+ mm"
                       r" \(Hausdorff; bound 0\.64 mm\).*--max-repair \d+"):  # fmt: skip
        load_part(_write(tmp_path, "tube.stl", opened))
    with pytest.raises(MeshError, match="--max-repair must be a distance"):
        load_part(_write(tmp_path, "tube.stl", opened), max_repair=float("nan"))


def test_convex_pieces_cover_the_part_tightly():
    for name, expect_one in (("block", True), ("l_block", False), ("socket", False)):
        part = load_part(PARTS / f"{name}.stl")
        pieces = convex_pieces(part, seed=0)
        assert (len(pieces) == 1) == expect_one
        assert pieces_excess(part, pieces) < 0.5e-3
        vol = sum(trimesh.Trimesh(v, f).volume for v, f in pieces)
        assert vol == pytest.approx(part.volume, rel=0.05)


def test_convex_pieces_deterministic():
    part = load_part(PARTS / "socket.stl")
    a, b = convex_pieces(part, seed=3), convex_pieces(part, seed=3)
    assert [geometry_sha256(v, f) for v, f in a] == [geometry_sha256(v, f) for v, f in b]
