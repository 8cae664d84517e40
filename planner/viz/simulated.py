"""A physics replay's part poses beside a plan's (``graspdb view --simulated``,
``graspdb render --simulated``): the report's ``poses`` track (planner.sim.report.PoseTrack)
mapped onto the plan scene's frames.

The simulated clock differs from the plan's: a grasp or a release takes no time in the
plan and the time of the fingers in the replay. Frame k of plan step i is shown with the
simulated poses at the same fraction of step i's simulated span (the report's
``steps[i].t``); the start at t = 0, the scene's last frame at the end of the replay
(after its settling)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from graspdb.parts.inputs import read_capped
from graspdb.tolerances import PLAN_MAX_BYTES
from planner.plans.planfile import PlanFileError
from planner.viz.scene import PlanScene

SIM_FORMAT = "graspdb-sim/1"  # planner.sim.report's; not imported (viz does not load MuJoCo)


def _matrix(row) -> np.ndarray:
    """(4, 4) from a track row x, y, z [mm], qw, qx, qy, qz."""
    x, y, z, w, a, b, c = (float(v) for v in row)
    n = w * w + a * a + b * b + c * c
    w, a, b, c = np.array([w, a, b, c]) / np.sqrt(n)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (b * b + c * c), 2 * (a * b - c * w), 2 * (a * c + b * w)],
        [2 * (a * b + c * w), 1 - 2 * (a * a + c * c), 2 * (b * c - a * w)],
        [2 * (a * c - b * w), 2 * (b * c + a * w), 1 - 2 * (a * a + b * b)],
    ]
    T[:3, 3] = np.array([x, y, z]) * 1e-3
    return T


def load_report(path: str | Path, scene: PlanScene) -> SimulatedPoses:
    """The report at ``path`` (``graspdb simulate --out``) for the plan of ``scene``;
    PlanFileError when it is not a report with part poses, or not of this plan."""
    where = str(path)
    data = read_capped(Path(path), PLAN_MAX_BYTES, "the simulation report", PlanFileError)
    try:
        rep = json.loads(data)
    except (ValueError, RecursionError):
        raise PlanFileError(f"{where}: not JSON") from None
    if not isinstance(rep, dict) or rep.get("format") != SIM_FORMAT:
        raise PlanFileError(f"{where}: not a {SIM_FORMAT} report (graspdb simulate --out)")
    track = rep.get("poses")
    if not isinstance(track, dict) or not track.get("t"):
        raise PlanFileError(f"{where}: the report has no part poses (made by an older graspdb)")
    steps = rep.get("steps") or []
    if set(track.get("parts", {})) != set(scene.part_names) or not 0 < len(steps) <= len(
        scene.step_frames
    ):
        raise PlanFileError(f"{where}: the report is not of this plan (its parts or steps differ)")
    return SimulatedPoses(scene, rep, where)


class SimulatedPoses:
    """The simulated part poses at each frame of a plan scene. works: the replay's
    verdict; failure: its first failure's text (or None)."""

    def __init__(self, scene: PlanScene, rep: dict, where: str) -> None:
        track = rep["poses"]
        try:
            self.t = np.asarray(track["t"], dtype=np.float64)  # (n,)
            self.rows = {
                n: np.asarray(v, dtype=np.float64) for n, v in track["parts"].items()
            }  # name -> (n, 7)
            spans = [tuple(float(x) for x in s["t"]) for s in rep["steps"]]
            # a replay that diverged stops early: its later steps at its end
            spans += [(float(self.t[-1]),) * 2] * (len(scene.step_frames) - len(spans))
        except (KeyError, TypeError, ValueError):
            raise PlanFileError(f"{where}: the report's poses are malformed") from None
        if any(r.shape != (len(self.t), 7) or not np.isfinite(r).all() for r in self.rows.values()):
            raise PlanFileError(f"{where}: the report's poses are malformed")
        self.works = bool(rep.get("works"))
        self.failure = (rep.get("failure") or {}).get("text")
        n = len(scene.frames)
        times = np.zeros(n)
        clock = 0.0  # the plan's execution time at the step's start [s]
        for i, (a, b) in enumerate(scene.step_frames):
            t0, t1 = spans[i]
            k = np.arange(a, b + 1)
            ft = [scene.frames[j].time for j in k]
            if scene.doc["steps"][i]["type"] == "move" and None not in ft:
                # a move lasts as long simulated as planned: the frame's own time
                times[a : b + 1] = t0 + np.clip(np.array(ft) - clock, 0.0, t1 - t0)
                clock = float(ft[-1])
            else:  # the fingers' time (or an untimed plan): the frame's share of the step
                times[a : b + 1] = t0 + (k - a + 1) / (b - a + 1) * (t1 - t0)
        times[-1] = self.t[-1]
        self.frame_times = times  # (frames,) [s] simulated time shown at each frame

    def at_time(self, t: float) -> dict[str, np.ndarray]:
        """name -> (4, 4) the pose at ``t`` [s], interpolated between the samples
        (positions linearly, quaternions normalised linearly: samples are close)."""
        j = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))
        j1 = min(j + 1, len(self.t) - 1)
        span = self.t[j1] - self.t[j]
        u = 0.0 if span <= 0 else float(np.clip((t - self.t[j]) / span, 0.0, 1.0))
        out = {}
        for n, r in self.rows.items():
            q0, q1 = r[j, 3:], r[j1, 3:]
            q1 = q1 if q0 @ q1 >= 0 else -q1  # the same rotation's nearer sign
            out[n] = _matrix(
                np.concatenate([(1 - u) * r[j, :3] + u * r[j1, :3], (1 - u) * q0 + u * q1])
            )
        return out

    def at_frame(self, k: int) -> dict[str, np.ndarray]:
        return self.at_time(float(self.frame_times[k]))

    def final(self) -> dict[str, np.ndarray]:
        return self.at_time(float(self.t[-1]))
