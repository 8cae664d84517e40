"""Planner benchmark: time to plan each bundled task (the Panda's, and the Gen3's: *_gen3).

    python -m bench.bench_plan [--repeat 5]

In-process: the database open and the robot model loaded (one warm-up query
first), median over ``--repeat`` queries, with where the time goes (IK, RRT,
straight moves, graph bookkeeping). As a whole CLI process: ``graspdb plan``
timed from the outside, median over 3 runs.
"""

from __future__ import annotations

import argparse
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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        db = Database(path)
        print(
            "task         status      in-process s (median, min)  ik    rrt   lines graph"
            "  CLI process s  execution s"
        )
        for name in TASKS:
            task = load_task(ROOT / "assets" / "tasks" / f"{name}.toml")
            planner.plan(db, task, Options(seed=0))  # warm: robot model, caches
            secs, docs = [], []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                docs.append(planner.plan(db, task, Options(seed=0)).document)
                secs.append(time.perf_counter() - t0)
            s = docs[0]["search"]["seconds"]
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


if __name__ == "__main__":
    main()
