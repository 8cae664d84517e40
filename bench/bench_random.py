"""Randomised tasks: each bundled pair in random stable initial poses at a random spot.

    python -m bench.bench_random [--per-pair 20] [--seed 1] [--no-check]

Builds the bundled tasks into a temporary database, makes ``--per-pair`` random variants
of each (``assets/random_tasks.py``), plans each warm in this process (one untimed plan
of the pair first, so the stored parts and the robot are loaded), and checks every
found plan with ../shared/tools/check-plan --require-timed. Prints a table per pair:
found / infeasible / invalid, the median and p95 planning time, the slowest infeasible
answer; the median and p95 of the found plans alone; and the distinct causes of the
infeasible ones. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import planner
from assets.random_tasks import PAIRS, TASKS, random_tasks
from graspdb.parts.task import load_task, parse_task
from graspdb.store import Database
from planner import Options
from planner.robot.build import build_for_task

CHECK = Path(__file__).resolve().parents[2] / "shared" / "tools" / "check-plan"


def _check(plan: dict, tmp: Path) -> bool:
    path = tmp / "plan.json"
    path.write_text(json.dumps(plan))
    args = [str(CHECK), str(path), "--require-timed"]
    return subprocess.run(args, capture_output=True, timeout=1800).returncode == 0


def _p95(xs: list[float]) -> float:
    return sorted(xs)[max(0, round(0.95 * len(xs)) - 1)] if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-pair", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-check", action="store_true", help="skip check-plan")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="graspdb-random-"))
    rows, all_times, found_times, found_cpu, causes = [], [], [], [], {}
    with Database(tmp / "db.sqlite", create=True) as db:
        for name in PAIRS:
            build_for_task(db, load_task(TASKS / f"{name}.toml"))
        for name in PAIRS:
            planner.plan(db, load_task(TASKS / f"{name}.toml"), Options(seed=args.seed))  # warm
            times, inf_times = [], []
            found = infeasible = invalid = 0
            for i, data in enumerate(random_tasks(db, name, args.per_pair, args.seed)):
                task = parse_task(data, base_dir=TASKS, source=f"{name}_{i:02d}")
                t0, c0 = time.perf_counter(), time.process_time()
                plan = planner.plan(db, task, Options(seed=args.seed)).document
                dt, cpu = time.perf_counter() - t0, time.process_time() - c0
                times.append(dt)
                if plan["status"] == "found":
                    found += 1
                    found_times.append(dt)
                    found_cpu.append(cpu)
                    if not args.no_check and not _check(plan, tmp):
                        invalid += 1
                else:
                    infeasible += 1
                    inf_times.append(dt)
                    for c in plan["search"]["causes"][:1]:
                        key = f"{name}: {c['part']}: {c['cause']}".replace(": :", ":")
                        causes[key] = causes.get(key, 0) + 1
            all_times += times
            rows.append((name, found, infeasible, invalid, times, inf_times))
    head = f"{'pair':8s} {'found':>5s} {'infeas.':>7s} {'invalid':>7s} "
    print(head + f"{'median s':>8s} {'p95 s':>6s} {'slowest infeasible s':>20s}")
    for name, f, i, bad, times, inf in rows:
        slow = f"{max(inf):.2f}" if inf else "-"
        print(
            f"{name:8s} {f:5d} {i:7d} {bad:7d} {statistics.median(times):8.2f} "
            f"{_p95(times):6.2f} {slow:>20s}"
        )
    n = len(all_times)
    print(
        f"all      {sum(r[1] for r in rows):5d} {sum(r[2] for r in rows):7d} "
        f"{sum(r[3] for r in rows):7d} {statistics.median(all_times):8.2f} "
        f"{_p95(all_times):6.2f}   ({n} tasks, seed {args.seed}, warm, in-process)"
    )
    if found_times:  # issue 25's target (p95 <= 1.0 s warm) is over the found plans
        print(
            f"  found plans: median {statistics.median(found_times):.2f} s, p95 "
            f"{_p95(found_times):.2f} s (target <= 1.0 s); CPU median "
            f"{statistics.median(found_cpu):.2f} s, p95 {_p95(found_cpu):.2f} s (load "
            f"{os.getloadavg()[0]:.1f})"
        )
    for k, v in sorted(causes.items(), key=lambda kv: -kv[1]):
        print(f"  infeasible: {v} x {k}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
