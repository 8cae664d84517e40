"""Generated screw-joint tasks (issue 26): a bolt into a block or a nut, any hand and
number of turns, a four-legged table and a plate with 2-4 threaded studs, written as
``graspdb-task/2`` files with their meshes (assets.threads). Pure functions of their
arguments: the same bytes every run.

Used by the tests (tests/test_screw_steps.py) and the bench (bench/bench_screw.py); the
bundled ``assets/tasks/bolt.toml`` and ``table.toml`` are two of them.
"""

from __future__ import annotations

import os
from pathlib import Path

import manifold3d as m3d

from assets.threads import SEGMENTS_PER_TURN, Thread, _mesh, bolt, bore_block, nut

HEAD = 0.02  # [m] the bolt's head height
GAP = 5e-4  # [m] the head above its mate when seated


def _header(robot: str) -> str:
    """A task file's format, robot and table (the same for every screw task)."""
    return f"""format = "graspdb-task/2"

[robot]
model = "{robot}"

[table]
height = 0.0
center = [0.5, 0.0]
size   = [1.0, 1.2]
"""


def _write(mesh, path: Path) -> str:
    if not path.exists():
        mesh.export(path)
    return str(path)


def _screw(pitch: float, turns: float, hand: str, depth: float) -> str:
    """A task's screw key along the mesh's +z (the parts back out upwards)."""
    return (
        f'{{ axis = [0.0, 0.0, 1.0], pitch = {pitch}, turns = {turns}, hand = "{hand}", '
        f"depth = {depth} }}"
    )


def bolt_task(
    folder: Path, turns: float = 2.0, hand: str = "right", mate: str = "block",
    depth: float = 0.0015, task_hand: str | None = None, robot: str = "panda",
    overlap: float = 1e-3,
) -> Path:  # fmt: skip
    """A bolt with ``turns`` turns of a 4 mm pitch thread of ``hand`` screwed into a
    ``mate`` ('block': a plain bore its crests cut ``overlap`` into; 'nut': a threaded
    nut), the bolt standing on its shank. ``task_hand``: the hand the task's screw key
    says (default: the thread's own). Returns the task file."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    th = Thread(hand=hand)
    h = th.pitch * turns
    tag = f"{hand}_{turns:g}"
    b = _write(bolt(th, shank=h), folder / f"bolt_{tag}.stl")
    if mate == "nut":
        m = _write(nut(th, height=h, shift=GAP), folder / f"nut_{tag}.stl")
    else:
        m = _write(
            bore_block(th, overlap=overlap, height=h), folder / f"block_{tag}_{overlap:g}.stl"
        )
    key = f"{mate}_{tag}_{task_hand or hand}_{depth:g}_{robot}"
    path = folder / f"bolt_{key}.toml"
    path.write_text(
        _header(robot)
        + f"""
[parts.{mate}]
mesh      = "{m}"
initial   = {{ xyz = [0.45, -0.25, 0.0], rpy = [0.0, 0.0, 0.0] }}
assembled = {{ xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }}

[parts.bolt]
mesh      = "{b}"
initial   = {{ xyz = [0.40, 0.25, 0.0], rpy = [0.0, 0.0, 0.0] }}
assembled = {{ xyz = [0.0, 0.0, {GAP}], rpy = [0.0, 0.0, 0.0] }}
screw     = {_screw(th.pitch, turns, task_hand or hand, depth)}

[assembly]
at = [0.5, 0.0]
"""
    )
    return path


LEG_SPOT = 0.05  # [m] the legs' axes from the top's centre, along x and y
LEG_BODY = (0.013, 0.06)  # [m] a leg's round body: radius and height above its stud
LEG_CORNERS = ((-1, -1), (1, -1), (1, 1), (-1, 1))  # the legs' corners, in LEG_SPOT


def table_top(th: Thread, height: float, size: float = 0.14, overlap: float = 1e-3):
    """A square top ``size`` wide and ``height`` thick with four plain bores (their
    crests' overlap ``overlap``) at (+-LEG_SPOT, +-LEG_SPOT), upside down: the legs
    go in from above and the table is turned over when done."""
    body = m3d.Manifold.cube((size, size, height)).translate((-size / 2, -size / 2, 0.0))
    r = th.major - overlap
    sides = SEGMENTS_PER_TURN // 2  # four bores of 32 sides split into more exact pieces
    for x in (-LEG_SPOT, LEG_SPOT):
        for y in (-LEG_SPOT, LEG_SPOT):
            c = m3d.Manifold.cylinder(height + 0.02, r, r, sides)
            # its edges between the planes of the thread's profiles (assets.threads._cylinder)
            c = c.rotate((0.0, 0.0, 180.0 / SEGMENTS_PER_TURN)).translate((x, y, -0.01))
            body = body - c
    return _mesh(body)


def table_task(folder: Path, turns: float = 2.0, hand: str = "right", robot: str = "panda",
               depth: float = 0.0015, parts: Path | None = None, name: str | None = None,
               ) -> Path:  # fmt: skip
    """Four identical legs (a threaded stud under a round body) screwed into a top lying
    on the table where it is assembled; the legs stand on their studs around it. The
    meshes go to ``parts`` (default ``folder``), named by the task file relative to it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    parts = folder if parts is None else Path(parts)
    parts.mkdir(parents=True, exist_ok=True)
    th = Thread(hand=hand)
    h = th.pitch * turns
    tag = f"{hand}_{turns:g}"
    leg = _write(bolt(th, shank=h, head_radius=LEG_BODY[0], head_height=LEG_BODY[1]),
                 parts / f"leg_{tag}.stl")  # fmt: skip
    top = _write(table_top(th, h), parts / f"table_top_{tag}.stl")
    leg, top = (os.path.relpath(p, folder) for p in (leg, top))
    spots = [(0.36, 0.25), (0.5, 0.28), (0.64, 0.25), (0.36, -0.25)]  # the legs' starts
    assembled = [(f"{ax * LEG_SPOT}", f"{ay * LEG_SPOT}") for ax, ay in LEG_CORNERS]
    path = folder / (name or f"table_{tag}_{robot}.toml")
    screw = _screw(th.pitch, turns, hand, depth)
    path.write_text(_threaded_into(robot, ("top", top), ("leg", leg), spots, assembled, screw))
    return path


def _threaded_into(robot: str, base: tuple[str, str], copy: tuple[str, str], starts,
                   assembled, screw: str) -> str:  # fmt: skip
    """A task's text: ``base`` (name, mesh) lying where it is assembled and identical
    threaded copies (name prefix, mesh), numbered from 1, starting at ``starts`` [(x, y)]
    and screwed in at ``assembled`` [(x, y) as text] (GAP above the base) with the key
    ``screw``."""
    copies = ""
    for k, ((x, y), (ax, ay)) in enumerate(zip(starts, assembled, strict=False)):
        copies += f"""
[parts.{copy[0]}{k + 1}]
mesh      = "{copy[1]}"
initial   = {{ xyz = [{x}, {y}, 0.0], rpy = [0.0, 0.0, 0.0] }}
assembled = {{ xyz = [{ax}, {ay}, {GAP}], rpy = [0.0, 0.0, 0.0] }}
screw     = {screw}
"""
    return (
        _header(robot)
        + f"""
[parts.{base[0]}]
mesh      = "{base[1]}"
initial   = {{ xyz = [0.5, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }}
assembled = {{ xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }}
{copies}
[assembly]
at = [0.5, 0.0]
"""
    )


STUD_SPACING = 0.07  # [m] between a plate's bores: a turning hand clears the next stud
STUD_BODY = (0.012, 0.03)  # [m] a stud's round grip collar: radius and height above its thread
STUD_SPOTS = ((0.38, 0.25), (0.62, 0.25), (0.38, -0.25), (0.62, -0.25))  # [m] studs' starts


def stud_plate(th: Thread, studs: int, height: float, overlap: float = 1e-3):
    """A plate ``height`` thick with ``studs`` plain bores (their crests' overlap
    ``overlap``) in a row along x, STUD_SPACING apart about its centre, STUD_SPACING
    wide around them."""
    xs = _stud_xs(studs)
    lo = (xs[0] - STUD_SPACING / 2, -STUD_SPACING / 2, 0.0)
    body = m3d.Manifold.cube((xs[-1] - xs[0] + STUD_SPACING, STUD_SPACING, height))
    body = body.translate(lo)
    r = th.major - overlap
    for x in xs:
        c = m3d.Manifold.cylinder(height + 0.02, r, r, SEGMENTS_PER_TURN)
        # its edges between the planes of the thread's profiles (as table_top's)
        c = c.rotate((0.0, 0.0, 180.0 / SEGMENTS_PER_TURN)).translate((x, 0.0, -0.01))
        body = body - c
    return _mesh(body)


def _stud_xs(studs: int) -> list[float]:
    return [(k - (studs - 1) / 2) * STUD_SPACING for k in range(studs)]


def stud_plate_task(folder: Path, studs: int = 2, turns: float = 1.5, hand: str = "right",
                    robot: str = "panda", depth: float = 0.0015) -> Path:  # fmt: skip
    """``studs`` (2-4) identical threaded studs (a thread of ``turns`` turns under a round
    grip collar) screwed into the plain bores of a plate lying where it is assembled; the
    studs stand on their threads beside it. Returns the task file."""
    if not 2 <= studs <= len(STUD_SPOTS):
        raise ValueError(f"studs must be 2-{len(STUD_SPOTS)}, not {studs}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    th = Thread(hand=hand)
    h = th.pitch * turns
    tag = f"{hand}_{turns:g}"
    stud = _write(bolt(th, shank=h, head_radius=STUD_BODY[0], head_height=STUD_BODY[1]),
                  folder / f"stud_{tag}.stl")  # fmt: skip
    plate = _write(stud_plate(th, studs, h), folder / f"stud_plate_{studs}_{tag}.stl")
    assembled = [(f"{ax:g}", "0.0") for ax in _stud_xs(studs)]
    path = folder / f"stud_plate_{studs}_{tag}_{robot}.toml"
    screw = _screw(th.pitch, turns, hand, depth)
    path.write_text(
        _threaded_into(robot, ("plate", plate), ("stud", stud), STUD_SPOTS, assembled, screw)
    )
    return path


def main() -> None:
    """python -m assets.screw_tasks: write the bundled table (assets/tasks/table.toml and
    its meshes in assets/parts)."""
    here = Path(__file__).parent
    print(table_task(here / "tasks", parts=here / "parts", name="table.toml"))


if __name__ == "__main__":
    main()
