"""Planner benchmark: time to plan each bundled task (the Panda's, and the Gen3's: *_gen3).

    python -m bench.bench_plan [--repeat 5]

In-process: the database open and the robot model loaded (one warm-up query
first), median over ``--repeat`` queries, with where the time goes (IK, RRT,
straight moves, graph bookkeeping). As a whole CLI process: ``graspdb plan``
timed from the outside, median over 3 runs. Then the Gen3's in-process medians against
the Panda's twins (issue 25's target: within 1.5x), and the machine's load (the ratios,
measured in the same run, are what to compare across runs: the machine is shared).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import planner
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("paper", "regrasp", "unreachable", "paper_gen3", "regrasp_gen3")
# issue 25's warm targets [s] (in-process median) and the Gen3's over the Panda's
TARGET_S = {"paper": 0.10, "regrasp": 0.5}
GEN3_RATIO = 1.5


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated bundled tasks")
    args = ap.parse_args(argv)
    medians: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        db = Database(path)
        print(
            "task         status      in-process s (median, min)  ik    rrt   lines graph"
            "  CLI process s  execution s"
        )
        for name in args.tasks.split(","):
            task = load_task(ROOT / "assets" / "tasks" / f"{name}.toml")
            planner.plan(db, task, Options(seed=0))  # warm: robot model, caches
            secs, docs = [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                docs.append(planner.plan(db, task, Options(seed=0)).document)
                secs.append(time.perf_counter() - t0)
            s = docs[0]["search"]["seconds"]
            medians[name] = statistics.median(secs)
            cli = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-m", "cli", "plan", str(task.source), "--db", str(path)],
                    cwd=ROOT,
                    capture_output=True,
                )
                cli.append(time.perf_counter() - t0)
            print(
                f"{name:12s} {docs[0]['status']:10s}  {statistics.median(secs):6.3f} "
                f"{min(secs):6.3f}          {s['ik']:5.2f} {s['rrt']:5.2f} "
                f"{s['cartesian']:5.2f} {s['graph']:5.2f}  {statistics.median(cli):6.2f}"
                f"         {docs[0]['search'].get('execution', {}).get('duration_s', '-')}"
            )
        db.close()
    for name, target in TARGET_S.items():
        if name in medians:
            print(f"{name}: {medians[name]:.3f} s warm (target <= {target} s)")
    for name in TARGET_S:
        if name in medians and f"{name}_gen3" in medians:
            ratio = medians[f"{name}_gen3"] / medians[name]
            print(f"{name}_gen3 / {name}: {ratio:.2f}x (target <= {GEN3_RATIO}x)")
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
