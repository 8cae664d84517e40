"""bench/scale_tasks.py and bench/plotkit.py: the scale bench's generated tasks parse as
format-2 tasks with the asked number of parts, their initial spots are apart and on the
table, and the chart is drawn and written as a PNG (no timing here)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bench.plotkit import Panel, chart
from bench.scale_tasks import MAX_BLOCKS, MAX_PEGS, block_spots, peg_spots, plate_task, stack_task
from graspdb.parts.task import TASK_FORMAT_2, load_task
from planner.viz.raster import read_png, write_png


@pytest.mark.parametrize(
    ("make", "n", "parts"),
    [(plate_task, 2, 3), (plate_task, 3, 4), (stack_task, 3, 3), (stack_task, 5, 5)],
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


@pytest.mark.parametrize("spots", [peg_spots(MAX_PEGS), block_spots(MAX_BLOCKS)])
def test_initial_spots_apart_and_on_the_table(spots):
    # the table of bench_sequence.HEAD: centre (0.5, 0), size (1.0, 1.2); block side 40 mm
    for (ax, ay), (bx, by) in itertools.combinations(spots, 2):
        assert max(abs(ax - bx), abs(ay - by)) >= 0.08
    for x, y in spots:
        assert 0.05 <= x <= 0.95 and abs(y) <= 0.55
        assert abs(y) >= 0.2  # clear of the assembly spot (0.5, 0) and its swept room
    assert len(set(spots)) == len(spots)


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
