"""A physics replay's part poses beside the plan's: the report's pose track
(planner/sim/report.PoseTrack), its mapping onto the plan's frames
(planner/viz/simulated.py), ``graspdb render --simulated`` and ``view --simulated``."""

from __future__ import annotations

import json
import shutil
import socket

import numpy as np
import pytest

import planner
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.plans.planfile import PlanFileError
from planner.sim.replay import simulate_plan
from planner.viz.render import render_frame, render_keyframes
from planner.viz.scene import PlanScene
from planner.viz.simulated import load_report
from tests.conftest import TASKS, TEST_DB, run_check_plan


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    """(plan path, report path, plan doc, report dict) of the paper task (checked)."""
    tmp = tmp_path_factory.mktemp("viz_simulated")
    shutil.copy(TEST_DB, tmp / "demo.sqlite")
    with Database(tmp / "demo.sqlite") as db:
        doc = planner.plan(db, load_task(TASKS / "paper.toml"), Options(seed=0)).document
        rep = run_check_plan(doc, tmp, require_timed=True)
        assert rep["exit"] == 0 and rep["valid"], rep
        report = simulate_plan(doc, db).to_dict()
    plan_path, report_path = tmp / "plan.json", tmp / "report.json"
    plan_path.write_text(json.dumps(doc))
    report_path.write_text(json.dumps(report))
    return plan_path, report_path, doc, report


def _T(pose) -> np.ndarray:
    return np.asarray(pose, dtype=float).reshape(4, 4)


def test_the_report_tracks_every_part_from_its_initial_to_its_final_pose(replayed):
    _, _, doc, rep = replayed
    track = rep["poses"]
    t = np.array(track["t"])
    assert t[0] == 0.0 and (np.diff(t) > 0).all() and t[-1] == pytest.approx(rep["sim_seconds"])
    assert np.diff(t).max() <= track["period_s"] + 1e-3  # sampled throughout
    for name, rows in track["parts"].items():
        rows = np.array(rows)
        assert rows.shape == (len(t), 7)
        assert np.allclose(np.linalg.norm(rows[:, 3:], axis=1), 1.0, atol=1e-4)
        init = _T(doc["parts"][name]["initial"])
        # the body frame is the mesh frame: the first row is the initial pose (settled)
        assert np.abs(rows[0, :3] - init[:3, 3] * 1e3).max() < 0.1
        # the part moved (it was carried) and ended at its final pose (the replay works)
        final = _T(doc["parts"][name]["final"])
        assert np.abs(rows[-1, :3] - final[:3, 3] * 1e3).max() < 2.0
        assert np.abs(rows[:, :3] - rows[0, :3]).max() > 50.0


def test_simulated_poses_follow_the_plan_frames(replayed):
    plan_path, report_path, doc, rep = replayed
    scene = PlanScene(doc)
    sim = load_report(report_path, scene)
    assert (np.diff(sim.frame_times) >= -1e-9).all()
    assert sim.frame_times[-1] == pytest.approx(rep["sim_seconds"])
    assert sim.works and sim.failure is None
    # at every frame the simulated part is where the plan has it, within the replay's
    # thresholds (the paper plan works: slip, unheld motion and final error < 2 mm); a
    # grasp's or release's frames are the fingers' time, so 5 mm there
    worst = 0.0
    for k in range(0, len(scene.frames), 5):
        for name, T in sim.at_frame(k).items():
            worst = max(worst, float(np.linalg.norm(T[:3, 3] - scene.frames[k].parts[name][:3, 3])))
    assert worst < 0.005, worst
    for name, T in sim.final().items():
        assert np.linalg.norm(T[:3, 3] - scene.finals[name][:3, 3]) < 0.002


def test_render_draws_the_simulated_final_state(replayed, tmp_path):
    """(``graspdb render --simulated`` passes the report to render_keyframes.)"""
    plan_path, report_path, doc, _ = replayed
    pics = render_keyframes(plan_path, tmp_path / "pics", (160, 120), report_path)
    assert len(pics) == len(PlanScene(doc).keyframes) + 1
    last = pics[-1]
    assert last.kind == "simulated" and last.title == "the simulated final state (works)"
    assert last.path.name.endswith("_simulated_final.png")
    assert last.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the replay ends within 2 mm of the plan's final poses: the same picture but for a
    # few pixels at the parts' edges; a part drawn 5 cm away is another picture
    scene = PlanScene(doc)
    sim = load_report(report_path, scene)
    k = len(scene.frames) - 1
    planned = render_frame(scene, k, (160, 120))
    same = render_frame(scene, k, (160, 120), parts=sim.final())
    off = {n: T.copy() for n, T in sim.final().items()}
    off["B"][0, 3] += 0.05
    moved = render_frame(scene, k, (160, 120), parts=off)
    differ = lambda img: float((np.abs(img.astype(int) - planned).sum(axis=2) > 30).mean())  # noqa: E731
    assert differ(same) < 0.01 < differ(moved)


@pytest.mark.parametrize("case", ["format", "no poses", "other plan"])
def test_a_report_that_is_not_of_the_plan_is_refused(replayed, tmp_path, case):
    plan_path, report_path, doc, rep = replayed
    bad = json.loads(json.dumps(rep))
    if case == "format":
        bad["format"] = "graspdb-plan/1"
    elif case == "no poses":
        del bad["poses"]
    else:
        bad["poses"]["parts"]["C"] = bad["poses"]["parts"].pop("B")
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(bad))
    want = {"format": "not a graspdb-sim/1", "no poses": "no part poses", "other plan": "not of"}
    with pytest.raises(PlanFileError, match=want[case]):
        load_report(path, PlanScene(doc))


def test_viewer_shows_the_simulated_parts_as_ghosts(replayed):
    from planner.viz.viewer import open_viewer

    plan_path, report_path, _, _ = replayed
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    v = open_viewer(plan_path, "127.0.0.1", port, report_path)
    try:
        assert set(v.ghost_nodes) == {"A", "B"}
        k = len(v.scene.frames) // 2
        v.show(k)
        for name, T in v.sim.at_frame(k).items():
            assert np.allclose(v.ghost_nodes[name].position, T[:3, 3])
    finally:
        v.stop()
