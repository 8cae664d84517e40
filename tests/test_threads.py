"""assets/threads.py: threaded parts are watertight, deterministic and handed as said."""

from __future__ import annotations

import math

import numpy as np
import pytest

from assets.threads import Thread, bolt, bore_block, bundled, nut, stud_plate
from graspdb.parts.task import load_task
from tests.conftest import PARTS, TASKS


@pytest.mark.parametrize("hand", ["right", "left"])
def test_thread_crests_follow_the_helix(hand):
    """The bolt's crest vertices (at the major radius) lie on one helix of its hand:
    z - sigma * pitch * angle / 2 pi is the same modulo the pitch."""
    th = Thread(pitch=0.003, minor=0.005, major=0.0065, hand=hand)
    m = bolt(th, shank=0.012)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    V = np.asarray(m.vertices)
    r = np.hypot(V[:, 0], V[:, 1])
    crest = V[(np.abs(r - th.major) < 1e-6) & (V[:, 2] < 0.012)]
    assert len(crest) > 20
    ang = np.arctan2(crest[:, 1], crest[:, 0])
    phase = (crest[:, 2] - th.sign * th.pitch * ang / (2 * math.pi)) / th.pitch
    spread = np.angle(np.exp(2j * math.pi * (phase - phase[0])))
    assert np.abs(spread).max() < 1e-3
    other = (crest[:, 2] + th.sign * th.pitch * ang / (2 * math.pi)) / th.pitch
    assert np.abs(np.angle(np.exp(2j * math.pi * (other - other[0])))).max() > 0.5


def test_parts_are_watertight_and_deterministic():
    for make in (lambda: nut(height=0.012), lambda: bore_block(), lambda: stud_plate(2)):
        a, b = make(), make()
        assert a.is_watertight and a.is_winding_consistent and a.volume > 0
        assert a.export(file_type="stl") == b.export(file_type="stl")
    assert bolt().export(file_type="stl") != bolt(Thread(hand="left")).export(file_type="stl")
    lo, hi = stud_plate(3).bounds
    assert np.isclose(hi[0] - lo[0], 0.16) and np.isclose(lo[2], 0.0)


def test_bundled_parts_are_the_generators_and_the_task_reads_its_screw():
    for name, mesh in bundled().items():
        assert mesh.is_watertight, name
        assert (PARTS / f"{name}.stl").read_bytes() == mesh.export(file_type="stl"), name
    task = load_task(TASKS / "bolt.toml")
    sc = task.screws["bolt"]
    assert sc.turns == 2.0 and sc.pitch == 0.004 and sc.depth == 0.0015
