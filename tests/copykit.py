"""Generated assemblies of identical parts (tests/test_copies.py): an L-block, a plate
with a 2 x 2 grid of blind square holes and its peg, a table top and its leg, each a
watertight mesh made with manifold3d from its dimensions, and the tasks that use any
number of copies of one of them.

Sizes fit the Franka Hand (jaw up to 80 mm); every initial pose stands the part on one
of its faces on the table in reach of a Panda at the origin (the table's centre at
x = 0.5 m).
"""

from __future__ import annotations

from pathlib import Path

import manifold3d as m3d
import numpy as np
import trimesh


def _box(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _write(man: m3d.Manifold, path: Path) -> Path:
    out = man.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    mesh.merge_vertices()
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(path)
    return path


def l_block(path: Path, length=0.07, width=0.036, foot=0.018, post=0.018, height=0.06) -> Path:
    """An L: a ``length`` x ``width`` x ``foot`` foot along x and a ``post`` thick upright
    at its -x end, ``height`` tall [m]; standing on z = 0, centred in x and y."""
    h, w = length / 2, width / 2
    man = _box([-h, -w, 0.0], [h, w, foot]) + _box([-h, -w, 0.0], [-h + post, w, height])
    return _write(man, path)


def grid_plate(path: Path, holes, size=(0.11, 0.064, 0.016), half_hole=0.0085, depth=0.011):
    """A plate ``size`` [m] centred on the origin, resting on z = 0, with a blind square
    hole of half width ``half_hole`` and ``depth`` at each (x, y) of ``holes``."""
    sx, sy, sz = size[0] / 2, size[1] / 2, size[2]
    man = _box([-sx, -sy, 0.0], [sx, sy, sz])
    for x, y in holes:
        h = half_hole
        man = man - _box([x - h, y - h, sz - depth], [x + h, y + h, sz + 0.01])
    return _write(man, path)


def bar(path: Path, size) -> Path:
    """A box ``size`` [m] standing on z = 0, centred in x and y (a peg or a table leg)."""
    sx, sy, sz = size
    return _write(_box([-sx / 2, -sy / 2, 0.0], [sx / 2, sy / 2, sz]), path)


def _pose(xyz, yaw=0.0) -> str:
    x, y, z = (float(v) for v in xyz)
    return f"{{ xyz = [{x!r}, {y!r}, {z!r}], rpy = [0.0, 0.0, {float(yaw)!r}] }}"


HEAD = """format = "{fmt}"

[robot]
model = "panda"

[table]
height = 0.0
center = [0.5, 0.0]
size   = [1.0, 1.2]
"""


def task_1(path: Path, mesh: Path, names, initial, relative, at=(0.5, 0.0)) -> Path:
    """A graspdb-task/1 file of two copies of ``mesh``: initial (2) (xyz, yaw), B's
    ``relative`` (xyz) in A's frame."""
    lines = [HEAD.format(fmt="graspdb-task/1")]
    for n, (xyz, yaw) in zip(names, initial, strict=True):
        lines += [f"[parts.{n}]", f'mesh    = "{mesh}"', f"initial = {_pose(xyz, yaw)}", ""]
    lines += ["[assembly]", f"relative = {_pose(relative)}", f"at = [{at[0]!r}, {at[1]!r}]", ""]
    path.write_text("\n".join(lines))
    return path


def task_2(path: Path, parts, at=(0.5, 0.0)) -> Path:
    """A graspdb-task/2 file; parts: (name, mesh, (initial xyz, yaw), assembled xyz)."""
    lines = [HEAD.format(fmt="graspdb-task/2")]
    for n, mesh, (xyz, yaw), asm in parts:
        lines += [
            f"[parts.{n}]",
            f'mesh      = "{mesh}"',
            f"initial   = {_pose(xyz, yaw)}",
            f"assembled = {_pose(asm)}",
            "",
        ]
    lines += ["[assembly]", f"at = [{at[0]!r}, {at[1]!r}]", ""]
    path.write_text("\n".join(lines))
    return path
