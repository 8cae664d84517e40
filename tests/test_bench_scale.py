"""bench/scale_tasks.py and bench/plotkit.py: the scale bench's generated tasks parse as
format-2 tasks with the asked number of parts, their initial spots are apart and on the
table, and the chart is drawn and written as a PNG (no timing here)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from assets.parts.make_parts import (
    GRID_CLEARANCE,
    PLATE_HOLE_DEPTH,
    PLATE_THICKNESS,
    grid_hole,
    grid_plate,
)
from bench.plotkit import Panel, chart
from bench.scale_tasks import (
    MAX_BLOCKS,
    MAX_PEGS,
    block_spots,
    grid_spots,
    grid_task,
    peg_spots,
    plate_task,
    stack_task,
)
from graspdb.parts.task import TASK_FORMAT_2, load_task
from planner.viz.raster import read_png, write_png


@pytest.mark.parametrize(
    ("make", "n", "parts"),
    [
        (plate_task, 2, 3),
        (plate_task, 3, 4),
        (grid_task, 3, 4),
        (grid_task, 15, 16),
        (stack_task, 3, 3),
        (stack_task, 5, 5),
    ],
)
def test_generated_tasks_parse_as_format_2(tmp_path, make, n, parts):
    task = load_task(make(tmp_path, n))
    assert task.format == TASK_FORMAT_2 and task.multi
    assert len(task.parts) == parts
    assert len({p.name for p in task.parts}) == parts
    assembled = task.assembled
    assert set(assembled) == {p.name for p in task.parts}
    # distinct assembled poses: no two parts in the same place
    xyz = [tuple(np.round(T[:3, 3], 4)) for T in assembled.values()]
    assert len(set(xyz)) == parts


def test_bad_counts_are_refused(tmp_path):
    with pytest.raises(ValueError, match="pegs"):
        plate_task(tmp_path, MAX_PEGS + 1)
    with pytest.raises(ValueError, match="blocks"):
        stack_task(tmp_path, 1)
    with pytest.raises(ValueError, match="pegs"):
        grid_task(tmp_path, 0)


@pytest.mark.parametrize("spots", [peg_spots(MAX_PEGS), block_spots(MAX_BLOCKS)])
def test_initial_spots_apart_and_on_the_table(spots):
    # the table of bench_sequence.HEAD: centre (0.5, 0), size (1.0, 1.2); block side 40 mm
    for (ax, ay), (bx, by) in itertools.combinations(spots, 2):
        assert max(abs(ax - bx), abs(ay - by)) >= 0.08
    for x, y in spots:
        assert 0.05 <= x <= 0.95 and abs(y) <= 0.55
        assert abs(y) >= 0.2  # clear of the assembly spot (0.5, 0) and its swept room
    assert len(set(spots)) == len(spots)


def test_grid_spots_clear_of_the_plate_and_apart():
    plate = grid_plate(MAX_PEGS)
    half = plate.extents[:2] / 2
    spots = grid_spots(MAX_PEGS)
    assert len(set(spots)) == MAX_PEGS
    for (ax, ay), (bx, by) in itertools.combinations(spots, 2):
        assert max(abs(ax - bx), abs(ay - by)) >= 0.08
    for x, y in spots:
        assert 0.05 <= x <= 0.95 and abs(y) <= 0.55
        # a 20 mm peg and a finger's room (30 mm) outside the plate lying at (0.5, 0)
        assert abs(x - 0.5) >= half[0] + 0.04 or abs(y) >= half[1] + 0.04


@pytest.mark.parametrize("n", [1, 3, 4, 7, MAX_PEGS])
def test_grid_plate_has_its_holes_where_grid_hole_says(n):
    plate = grid_plate(n)
    assert plate.is_watertight and plate.volume > 0
    assert np.allclose(plate.bounds[:, :2].sum(axis=0), 0.0)  # centred on the origin
    assert np.isclose(plate.bounds[0, 2], 0.0) and np.isclose(plate.bounds[1, 2], PLATE_THICKNESS)
    floor = PLATE_THICKNESS - PLATE_HOLE_DEPTH
    holes = np.array([grid_hole(n, k) for k in range(n)])
    assert len({tuple(np.round(h, 6)) for h in holes}) == n
    z_hole = np.full((n, 1), floor + PLATE_HOLE_DEPTH / 2)
    # the hole's centre and a point 0.5 mm inside its wall are empty (the peg's 10 mm half
    # and the clearance), the floor under it and the wall 0.5 mm past it are solid
    wall = 0.01 + GRID_CLEARANCE
    empty = np.vstack([np.hstack([holes, z_hole]), np.hstack([holes + [wall - 5e-4, 0.0], z_hole])])
    solid = np.vstack(
        [
            np.hstack([holes, np.full((n, 1), floor / 2)]),
            np.hstack([holes + [wall + 5e-4, 0.0], z_hole]),
        ]
    )
    assert not plate.contains(empty).any()
    assert plate.contains(solid).all()


def test_plate_task_rejects_nothing_at_the_limit(tmp_path):
    task = load_task(plate_task(tmp_path, MAX_PEGS))
    assert len(task.parts) == MAX_PEGS + 1


def test_chart_draws_and_writes_png(tmp_path):
    panels = [
        Panel("A", "N", "S", [("one", [1, 2, 4], [0.1, 1.0, None])], hlines=[("T", 10.0)]),
        Panel("B", "C", "P", [("two", [1, 2], [3.0, 4.0])], log_y=False),
    ]
    img = chart(panels, width=300, height=200)
    assert img.shape == (200, 600, 3) and img.dtype == np.uint8
    assert (img != 255).any(axis=2).mean() > 0.01  # something was drawn
    path = tmp_path / "c.png"
    write_png(path, img)
    assert np.array_equal(read_png(path), img)
