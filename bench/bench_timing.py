"""Timed plans: execution time of the bundled tasks, and what timing costs the planner.

    python -m bench.bench_timing [--repeat 7]

Per found task, the sum over its moves of:

- ``stop at every waypoint``: each path segment on its own, rest to rest, with the
  same jerk-limited profiles (planner.timing.trajectory, stop_all);
- ``ours``: the plan's trajectories (search.execution.duration_s);
- ``bound``: the time-optimal duration along each path with the velocity and
  acceleration limits only (no jerk limit, corners passed at whatever speed the two
  segments allow; planner.timing.profile.lower_bound): no trajectory that follows the paths
  can be faster. The target is ours <= 1.3 x bound.

Then the planner's cost: the time parameterisation of the whole plan (collision
checks of the rounded parts included) against the warm in-process planning time,
medians over ``--repeat`` queries.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import planner
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.timing.profile import lower_bound
from planner.timing.timeplan import robot_limits
from planner.timing.trajectory import time_path

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("paper", "regrasp")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    lim = robot_limits(Robot(robot_spec("panda")))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        db = Database(path)
        print(
            "task      moves stops  stop-at-every-waypoint s  ours s  bound s  ours/bound"
            "  planning s  timing ms  timing/planning"
        )
        for name in TASKS:
            task = load_task(ROOT / "assets" / "tasks" / f"{name}.toml")
            planner.plan(db, task, Options(seed=0))  # warm: robot model, caches
            plans, secs = [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                plans.append(planner.plan(db, task, Options(seed=0)).document)
                secs.append(time.perf_counter() - t0)
            doc = plans[0]
            if doc["status"] != "found":
                print(f"{name:9s} {doc['status']}")
                continue
            ex = doc["search"]["execution"]
            base = bound = 0.0
            moves = [s for s in doc["steps"] if s["type"] == "move"]
            for st in moves:
                P = np.array(st["path"])
                base += time_path(P, lim, ex["dt"], stop_all=True).duration
                bound += lower_bound(P, lim)
            timing = statistics.median(p["search"]["execution"]["seconds"] for p in plans)
            planning = statistics.median(secs) - timing
            print(
                f"{name:9s} {len(moves):5d} {ex['stops']:5d}  {base:24.2f}  "
                f"{ex['duration_s']:6.2f}  {bound:7.2f}  {ex['duration_s'] / bound:10.2f}"
                f"  {planning:10.3f}  {timing * 1e3:9.1f}  {timing / planning:15.1%}"
            )
        db.close()


if __name__ == "__main__":
    main()
