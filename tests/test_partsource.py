"""graspdb.build.partsource: a build's parts from files or the store, and the one check that
two different meshes are never stored as one part (issue 22: it was written four times)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from graspdb.build.partsource import check_one_mesh_per_name, load_parts, stored_parts
from graspdb.errors import BuildError, NotFoundError
from graspdb.parts.part import Part
from graspdb.store import Database
from tests.conftest import PARTS, TEST_DB

CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.02
CUBE_F = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
)  # fmt: skip


def _part(name: str, scale: float = 1.0, source: str = "a.stl") -> Part:
    return Part(name, CUBE_V * scale, CUBE_F, "0" * 64, source)


def test_one_mesh_per_name_refuses_two_geometries_under_one_name():
    check_one_mesh_per_name([_part("a"), _part("b", 2.0)], "rename one file")  # two names
    check_one_mesh_per_name([_part("a"), _part("a", source="copy.stl")], "x")  # one geometry
    with pytest.raises(BuildError) as exc:
        check_one_mesh_per_name([_part("a"), _part("b"), _part("a", 2.0, "b.stl")], "rename one")
    msg = str(exc.value)
    assert msg == (
        "two different meshes would both be stored as part 'a' (a.stl and b.stl): rename one"
    )


def test_load_parts_checks_every_mesh_before_returning(tmp_path):
    other = tmp_path / "block.stl"  # another shape under the stem of the bundled block
    shutil.copy(PARTS / "peg.stl", other)
    parts = load_parts([PARTS / "block.stl", PARTS / "peg.stl"])
    assert [p.name for p in parts] == ["block", "peg"]
    with pytest.raises(BuildError, match="two different meshes .* 'block'.*--name"):
        load_parts([PARTS / "block.stl", other])
    with pytest.raises(BuildError, match="part 'block' is given twice"):
        load_parts([PARTS / "block.stl", PARTS / "block.stl"])
    with pytest.raises(BuildError, match="got 1 --name values for 2 meshes"):
        load_parts([PARTS / "block.stl", other], names=["x"])


def test_stored_parts_are_the_stored_meshes(tmp_path):
    db_path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, db_path)
    with Database(db_path) as db:
        (block,) = stored_parts(db, ["block"])
        with pytest.raises(NotFoundError):
            stored_parts(db, ["no_such_part"])
    (fresh,) = load_parts([PARTS / "block.stl"])
    assert block.geometry_sha256 == fresh.geometry_sha256
    assert block.file_sha256 == fresh.file_sha256 and block.source_bytes  # the file as given
