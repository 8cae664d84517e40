"""Generated format-2 tasks for the scale bench: a plate with n pegs, a stack of n blocks.

Extends bench/bench_sequence.py's families (8 pegs and 6 blocks at most there) to any n
the table holds: the pegs' initial spots are a grid on the +y side of the table, the
plate starts on the -y side; the blocks start on both sides. The meshes are the
project's own (assets/parts/make_parts.peg_plate, peg.stl, block.stl); the assembled
poses are those of bench_sequence (holes at 40 mm pitch along x, blocks 40.5 mm apart).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from bench.bench_sequence import HEAD, ROOT, _part

MAX_PEGS = 16
MAX_BLOCKS = 12
SPOT_PITCH = 0.09  # [m] between initial spots: a 20 mm peg or 40 mm block and a hand's room
AT = (0.5, 0.0)  # [m] the assembly's spot on the table


def peg_spots(n: int) -> list[tuple[float, float]]:
    """n initial (x, y) [m]: rows of 4 on the +y side, nearest the robot first."""
    return [(0.32 + SPOT_PITCH * (k % 4), 0.24 + SPOT_PITCH * (k // 4)) for k in range(n)]


def block_spots(n: int) -> list[tuple[float, float]]:
    """n initial (x, y) [m]: rows of 3 alternating between the -y and +y sides."""
    out = []
    for k in range(n):
        side, row = (-1.0, 1.0)[k % 2], k // 2
        out.append((0.33 + 0.13 * (row % 3), side * (0.27 + 0.13 * (row // 3))))
    return out


def plate_task(tmp: Path, n: int) -> Path:
    """A plate with n pegs (n + 1 parts) as a format-2 task file in tmp."""
    from assets.parts.make_parts import PEG_PITCH, PLATE_HOLE_DEPTH, PLATE_THICKNESS, peg_plate

    if not 1 <= n <= MAX_PEGS:
        raise ValueError(f"pegs must be in [1, {MAX_PEGS}], got {n}")
    peg_plate(n).export(tmp / f"peg_plate_{n}.stl")
    shutil.copy(ROOT / "assets" / "parts" / "peg.stl", tmp / "peg.stl")
    floor = PLATE_THICKNESS - PLATE_HOLE_DEPTH
    text = HEAD + _part("plate", f"peg_plate_{n}.stl", (0.5, -0.33), 0.0)
    for k, xy in enumerate(peg_spots(n)):
        x = (k - (n - 1) / 2) * PEG_PITCH
        text += _part(f"peg{k + 1}", "peg.stl", xy, floor, x)
    path = tmp / f"plate_{n}.toml"
    path.write_text(text + "[assembly]\nat = [0.5, 0.0]\n")
    return path


def grid_spots(n: int) -> list[tuple[float, float]]:
    """n initial (x, y) [m] around a grid plate lying at (0.5, 0): rows of 4 at
    y = +-0.20 and +-0.29, taking turns between the sides, nearest the robot first."""
    out = []
    for k in range(n):
        side, j = (1.0, -1.0)[k % 2], k // 2
        out.append((0.30 + SPOT_PITCH * (j % 4), side * (0.20 + SPOT_PITCH * (j // 4))))
    return out


def grid_task(tmp: Path, n: int) -> Path:
    """A fixture plate with n pegs in a grid (n + 1 parts) as a format-2 task file in tmp:
    the plate lies in place at the assembly's spot (it is wider than the jaw and never
    moves), the pegs stand around it (``grid_spots``)."""
    from assets.parts.make_parts import (
        PLATE_HOLE_DEPTH,
        PLATE_THICKNESS,
        grid_hole,
        grid_plate,
    )

    if not 1 <= n <= MAX_PEGS:
        raise ValueError(f"pegs must be in [1, {MAX_PEGS}], got {n}")
    grid_plate(n).export(tmp / f"grid_plate_{n}.stl")
    shutil.copy(ROOT / "assets" / "parts" / "peg.stl", tmp / "peg.stl")
    floor = PLATE_THICKNESS - PLATE_HOLE_DEPTH
    text = HEAD + _placed("plate", f"grid_plate_{n}.stl", AT, (0.0, 0.0, 0.0))
    for k, xy in enumerate(grid_spots(n)):
        x, y = grid_hole(n, k)
        text += _placed(f"peg{k + 1}", "peg.stl", xy, (x, y, floor))
    path = tmp / f"grid_{n}.toml"
    path.write_text(text + f"[assembly]\nat = [{AT[0]}, {AT[1]}]\n")
    return path


def _placed(name: str, mesh: str, xy, assembled) -> str:
    """A part's table: upright at ``xy`` [m] on the table, at ``assembled`` (x, y, z) [m]."""
    a = ", ".join(f"{v:.4f}" for v in assembled)
    return (
        f'[parts.{name}]\nmesh = "{mesh}"\n'
        f"initial = {{ xyz = [{xy[0]:.3f}, {xy[1]:.3f}, 0.0], rpy = [0.0, 0.0, 0.0] }}\n"
        f"assembled = {{ xyz = [{a}], rpy = [0.0, 0.0, 0.0] }}\n"
    )


def stack_task(tmp: Path, n: int) -> Path:
    """A stack of n blocks (n parts) as a format-2 task file in tmp."""
    if not 2 <= n <= MAX_BLOCKS:
        raise ValueError(f"blocks must be in [2, {MAX_BLOCKS}], got {n}")
    shutil.copy(ROOT / "assets" / "parts" / "block.stl", tmp / "block.stl")
    spots = block_spots(n)
    text = HEAD + "".join(_part(f"b{k}", "block.stl", spots[k], 0.0405 * k) for k in range(n))
    path = tmp / f"stack_{n}.toml"
    path.write_text(text + "[assembly]\nat = [0.5, 0.0]\n")
    return path
