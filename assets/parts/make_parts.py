"""Generate the bundled demo meshes (binary STL, metres, each resting on z = 0).

    python -m assets.parts.make_parts [OUTDIR]

- l_block: an L-shaped block like the paper's, 80 x 40 x 80 mm (a 20 mm thick
  horizontal leg and a 20 mm thick vertical leg), mesh origin at the centre of
  its footprint.
- block: 55 x 40 x 40 mm, sits in the L's inner corner.
- peg: a 20 x 20 x 100 mm square peg.
- socket: 60 x 60 x 40 mm with a 22 x 22 mm square through-hole (1 mm clearance
  per side around the peg).
- cereal_holder: 124 x 54 x 35 mm (graspable across: 54 + 2 x 10 mm <= the 80 mm
  jaw) with a blind 104 x 34 mm pocket 25 mm deep on a 10 mm floor: 2 mm
  clearance per side around robosuite's cereal box
  (``assets/thirdparty/robosuite/cereal.stl``, 100 x 30 x 150 mm), which stands
  on the pocket's floor when inserted (``assets/tasks/cereal.toml``).

- cup: a round cup, 50 mm across and 50 mm tall, a 48-sided blind bore 31 mm
  across and 40 mm deep on a 10 mm floor; round_peg: 30 mm across (48-sided),
  70 mm long: 0.5 mm radial clearance in the cup, standing on its floor
  (``assets/tasks/cup.toml``).
- wide_socket: 100 x 100 x 50 mm, wider than the Panda's 80 mm jaw every way, with a
  44 x 44 mm square through-hole: graspable only by a wall (one finger in the hole);
  wide_peg: 42 x 42 x 100 mm, 1 mm clearance per side (``assets/tasks/wall.toml``).
- channel: 60 x 60 x 40 mm with a 22 x 22 mm tunnel along x on an 8 mm floor,
  closed above; slider: 18 x 20 x 80 mm, which can only slide in along the tunnel
  (``assets/tasks/slider.toml``).

- milk_carton: 44 x 44 x 160 mm; carton_sleeve: a bottomless square tube 48 mm inside,
  4 mm walls (56 mm outside), 60 mm tall: 2 mm clearance per side; the carton is
  lowered into it onto the table, gripped above the sleeve's top
  (``assets/tasks/carton.toml``). ``carton_sleeve(floor)`` makes one with a floor.

``bore_block`` and ``round_peg`` make a blind bore and a peg of any clearance (the
tests build tight fits with them).

Assemblies of more than two parts (``graspdb-task/2``, ``assets/tasks/``):

- stack: three ``block``s on one another (``stack.toml``);
- peg_plate: 180 x 50 x 20 mm with a row of 4 blind square holes 21 x 21 mm, 15 mm
  deep, 40 mm apart: four ``peg``s stand on the holes' floors at 0.5 mm clearance per
  side (``plate.toml``); ``peg_plate(n)`` makes the plate for n pegs (the benchmark's
  family: 2, 4, 6, 8);
- grid_plate(n): a fixture plate for n pegs in rows of 4, 50 mm apart both ways, 1.5 mm
  clearance per side (above check-plan's convex pieces' error on a plate that size,
  about 1 mm), wider than the jaw: it lies in place while the pegs go in (the scale
  bench's family, ``bench/scale_tasks.grid_task``; not a bundled file);
- box: 80 x 56 x 40 mm, open at the top, 5 mm walls and floor; box_block: 30 x 20 x
  60 mm, standing on the box's floor and sticking out of it by 25 mm (the hand holds it
  above the rim); lid: a cap 80 x 56 x 35 mm, open below, that rests on the box's rim
  over the block: the block must go in before the lid (``box.toml``);
- post: 30 x 30 x 80 mm with a 14 x 14 x 15 mm pin on top; crossbar: 140 x 24 x 20 mm
  with two blind holes 15 x 15 mm from below, 100 mm apart, that go over two posts'
  pins: on one post it would tip over, so it goes on after both (``frame.toml``).

Booleans use manifold3d, so the outputs are watertight by construction and the
same bytes on every run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import manifold3d as m3d
import numpy as np
import trimesh


def _box(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _mesh(man: m3d.Manifold) -> trimesh.Trimesh:
    out = man.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    mesh.merge_vertices()
    return mesh


CEREAL_HALF = (0.05, 0.015)  # [m] half the cereal box's 100 x 30 mm footprint
CEREAL_CLEARANCE = 0.002  # [m] per side: above the convex pieces' error at a pocket (~1.5 mm)
HOLDER_WALL = 0.01  # [m]
HOLDER_FLOOR = 0.01  # [m] the pocket's floor above the holder's bottom


SEGMENTS = 48  # sides of the round parts' polygons


def _cylinder(radius: float, height: float, z0: float = 0.0) -> m3d.Manifold:
    return m3d.Manifold.cylinder(height, radius, radius, SEGMENTS).translate((0.0, 0.0, z0))


def bore_block(radius: float, depth: float = 0.03, size: float = 0.05, height: float = 0.04):
    """A size x size x height block with a blind round bore of ``radius`` [m], ``depth``
    deep, open at the top (its floor at height - depth)."""
    block = _box([-size / 2, -size / 2, 0.0], [size / 2, size / 2, height])
    return _mesh(block - _cylinder(radius, depth + 0.01, height - depth))


def round_peg(radius: float, length: float = 0.06) -> trimesh.Trimesh:
    """A round peg of ``radius`` [m], standing on its foot at z = 0."""
    return _mesh(_cylinder(radius, length))


PEG_PITCH = 0.04  # [m] between the holes of a peg plate
PLATE_WIDTH = 0.05  # [m] graspable across: 50 + 2 x 10 mm <= the 80 mm jaw
PLATE_THICKNESS = 0.02  # [m]
PLATE_HOLE = 0.0105  # [m] half the square hole: the 20 mm peg has 0.5 mm per side
PLATE_HOLE_DEPTH = 0.015  # [m] blind: the pegs stand on the floors, 5 mm above the bottom


CARTON = (0.044, 0.16)  # [m] the milk carton's side and height
SLEEVE = (0.048, 0.004, 0.06)  # [m] the sleeve's inside width, wall and height


def milk_carton() -> trimesh.Trimesh:
    """A milk carton: a 44 x 44 x 160 mm box, its origin at its bottom's centre."""
    a, h = CARTON
    return _mesh(_box([-a / 2, -a / 2, 0.0], [a / 2, a / 2, h]))


def carton_sleeve(floor: float = 0.0) -> trimesh.Trimesh:
    """A square sleeve around the carton (``SLEEVE``), bottomless, or with a ``floor``
    [m] thick closing its bottom; its origin at its bottom's centre."""
    i, w, h = SLEEVE
    o = i / 2 + w
    bottom = floor if floor > 0 else -0.01
    return _mesh(
        _box([-o, -o, 0.0], [o, o, h]) - _box([-i / 2, -i / 2, bottom], [i / 2, i / 2, h + 0.01])
    )


def peg_plate(n: int) -> trimesh.Trimesh:
    """A plate for ``n`` 20 mm square pegs in a row along x (module doc), its footprint
    centred on the origin, resting on z = 0; hole k is at x = (k - (n - 1) / 2) * 40 mm."""
    half = (n - 1) * PEG_PITCH / 2 + 0.03
    w = PLATE_WIDTH / 2
    plate = _box([-half, -w, 0.0], [half, w, PLATE_THICKNESS])
    for k in range(n):
        x = (k - (n - 1) / 2) * PEG_PITCH
        h = PLATE_HOLE
        z0 = PLATE_THICKNESS - PLATE_HOLE_DEPTH
        plate = plate - _box([x - h, -h, z0], [x + h, h, PLATE_THICKNESS + 0.01])
    return _mesh(plate)


GRID_COLS = 4  # holes per row of a grid plate
GRID_PITCH = 0.05  # [m] between a grid plate's holes, both ways: room for a finger between pegs
GRID_MARGIN = 0.02  # [m] from the outer holes' centres to the plate's edges, past the hole
GRID_CLEARANCE = 0.0015  # [m] per side around the 20 mm peg: above the checker's convex
# pieces' error on a plate of this size (about 1 mm; see grid_plate)


def grid_plate(n: int, clearance: float = GRID_CLEARANCE) -> trimesh.Trimesh:
    """A fixture plate for ``n`` 20 mm square pegs in rows of GRID_COLS (the last row
    shorter), GRID_PITCH apart both ways, blind square holes PLATE_HOLE_DEPTH deep with
    ``clearance`` [m] per side, PLATE_THICKNESS thick; its footprint centred on the origin,
    resting on z = 0. Hole k is at ``grid_hole(n, k)``. Wider than the jaw: it is planned
    lying in place (``bench/scale_tasks.py``). Compact where ``peg_plate(n)`` is long, so
    that a convex decomposition's error (relative to the part's size) stays below the
    clearance: 15 holes make a 210 x 210 mm plate, not a 620 mm one (its pieces stick out
    by 0.4-1.3 mm at 2-16 holes, measured by check-plan; the clearance is 1.5 mm)."""
    cols = min(n, GRID_COLS)
    rows = -(-n // GRID_COLS)
    hx = (cols - 1) * GRID_PITCH / 2 + GRID_MARGIN + 0.01
    hy = (rows - 1) * GRID_PITCH / 2 + GRID_MARGIN + 0.01
    plate = _box([-hx, -hy, 0.0], [hx, hy, PLATE_THICKNESS])
    h = 0.01 + clearance
    z0 = PLATE_THICKNESS - PLATE_HOLE_DEPTH
    for k in range(n):
        x, y = grid_hole(n, k)
        plate = plate - _box([x - h, y - h, z0], [x + h, y + h, PLATE_THICKNESS + 0.01])
    return _mesh(plate)


def grid_hole(n: int, k: int) -> tuple[float, float]:
    """(x, y) [m] of hole k of ``grid_plate(n)`` in the plate's frame: row-major, rows of
    GRID_COLS centred on the origin."""
    cols = min(n, GRID_COLS)
    rows = -(-n // GRID_COLS)
    return (
        (k % GRID_COLS - (cols - 1) / 2) * GRID_PITCH,
        (k // GRID_COLS - (rows - 1) / 2) * GRID_PITCH,
    )


def square_ring(size: float = 0.06, bar: float = 0.01) -> trimesh.Trimesh:
    """A square ring in the xz plane, standing on z = 0: ``size`` across, bars ``bar``
    square [m]. Two of them, the second turned 90 degrees about z and raised by
    ``bar`` + 0.5 mm, hang in each other like chain links: no translation separates them
    (the tests' locked assembly)."""
    h = size / 2
    ring = _box([-h, -bar / 2, 0.0], [h, bar / 2, size])
    ring = ring - _box([-h + bar, -bar, bar], [h - bar, bar, size - bar])
    return _mesh(ring)


def _assembly_parts() -> dict[str, m3d.Manifold]:
    """The parts of the multi-part assemblies (module doc), as solids."""
    box = _box([-0.04, -0.028, 0.0], [0.04, 0.028, 0.04]) - _box(
        [-0.035, -0.023, 0.005], [0.035, 0.023, 0.05]
    )
    box_block = _box([-0.015, -0.01, 0.0], [0.015, 0.01, 0.06])
    lid = _box([-0.04, -0.028, 0.0], [0.04, 0.028, 0.035]) - _box(
        [-0.035, -0.023, -0.01], [0.035, 0.023, 0.03]
    )
    post = _box([-0.015, -0.015, 0.0], [0.015, 0.015, 0.08]) + _box(
        [-0.007, -0.007, 0.0799], [0.007, 0.007, 0.095]
    )
    crossbar = _box([-0.07, -0.012, 0.0], [0.07, 0.012, 0.02])
    for x in (-0.05, 0.05):
        crossbar = crossbar - _box([x - 0.0075, -0.0075, -0.01], [x + 0.0075, 0.0075, 0.016])
    return dict(box=box, box_block=box_block, lid=lid, post=post, crossbar=crossbar)


def make_parts() -> dict[str, trimesh.Trimesh]:
    """The demo parts by name."""
    l_block = _box([-0.04, -0.02, 0.0], [0.04, 0.02, 0.02]) + _box(
        [-0.04, -0.02, 0.0], [-0.02, 0.02, 0.08]
    )
    block = _box([-0.0275, -0.02, 0.0], [0.0275, 0.02, 0.04])
    peg = _box([-0.01, -0.01, 0.0], [0.01, 0.01, 0.10])
    socket = _box([-0.03, -0.03, 0.0], [0.03, 0.03, 0.04]) - _box(
        [-0.011, -0.011, -0.01], [0.011, 0.011, 0.05]
    )
    px, py = (h + CEREAL_CLEARANCE for h in CEREAL_HALF)
    ox, oy = px + HOLDER_WALL, py + HOLDER_WALL
    cereal_holder = _box([-ox, -oy, 0.0], [ox, oy, 0.035]) - _box(
        [-px, -py, HOLDER_FLOOR], [px, py, 0.05]
    )
    cup = _cylinder(0.025, 0.05) - _cylinder(0.0155, 0.05, 0.01)
    round_peg_ = _cylinder(0.015, 0.07)
    wide_socket = _box([-0.05, -0.05, 0.0], [0.05, 0.05, 0.05]) - _box(
        [-0.022, -0.022, -0.01], [0.022, 0.022, 0.06]
    )
    wide_peg = _box([-0.021, -0.021, 0.0], [0.021, 0.021, 0.10])
    channel = _box([-0.03, -0.03, 0.0], [0.03, 0.03, 0.04]) - _box(
        [-0.04, -0.011, 0.008], [0.04, 0.011, 0.03]
    )
    slider = _box([-0.009, -0.01, 0.0], [0.009, 0.01, 0.08])
    parts = dict(
        l_block=l_block,
        block=block,
        peg=peg,
        socket=socket,
        cereal_holder=cereal_holder,
        cup=cup,
        round_peg=round_peg_,
        wide_socket=wide_socket,
        wide_peg=wide_peg,
        channel=channel,
        slider=slider,
        **_assembly_parts(),
    )
    out = {n: _mesh(m) for n, m in parts.items()}
    out["peg_plate"] = peg_plate(4)
    out["milk_carton"] = milk_carton()
    out["carton_sleeve"] = carton_sleeve()
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else Path(__file__).parent
    out.mkdir(parents=True, exist_ok=True)
    for name, mesh in make_parts().items():
        assert mesh.is_watertight and mesh.volume > 0, name
        mesh.export(out / f"{name}.stl")
        print(f"{name}: {len(mesh.faces)} faces, extents {np.round(mesh.extents, 4).tolist()}")


if __name__ == "__main__":
    main()
