"""Batched collision checking (issue 25, item 4): before / after side by side in one run.

    .venv/bin/python -m bench.bench_batch [--repeats N] [--plans N] [--mplib]

"before" is every configuration checked one at a time by coal (``World.batched`` False:
OMPL's own motion checks, the segment checks in order); "after" is the shipped batched
check (planner/world/batch_check.py: the compiled sphere pass, sphere_pass.c, proving
states free, coal for the rest; the numpy pass if the extension is not built, which the
header line says). Both run interleaved, seed by seed, so the shared machine's load falls
on both alike; the load average is printed. Figures:

- the bench_robot queries: RRTConnect + simplify + the 0.01 rad check, median wall ms
  and CPU ms per query, and whether the paths are identical (they must be: the check is
  exact, the search the same); with --mplib, MPlib's figures at the same two range
  settings (OMPL's automatic range, 0.1 rad) from bench_robot's MPlib side;
- the warm plan time of the paper and regrasp tasks (Panda and Gen3), median over
  --plans queries after a warm-up, and whether the plans are identical.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import planner
from bench import bench_robot as br
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world import batch_check
from planner.world.collision import World
from planner.world.motion import JointPlanner

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("paper", "regrasp", "paper_gen3", "regrasp_gen3")


def _timed(fn, *args):
    w, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, (time.perf_counter() - w) * 1e3, (time.process_time() - c) * 1e3


def bench_queries(robot: Robot, queries: list[dict], repeats: int, rrt_range=None) -> dict:
    """Per query: {before, after: (wall ms, cpu ms) medians, identical, cleared}."""
    out = {}
    for qd in queries:
        world = br.make_world(robot, qd["obstacles"])
        t = {False: ([], []), True: ([], [])}
        same = True
        for seed in range(repeats):
            paths = {}
            for batched in (False, True):
                World.batched = batched
                jp = (
                    JointPlanner(world)
                    if rrt_range is None
                    else br.FixedRangePlanner(world, rrt_range)
                )
                P, wall, cpu = _timed(jp.plan, qd["start"], qd["goal"], 0.04, seed)
                paths[batched] = P
                t[batched][0].append(wall)
                t[batched][1].append(cpu)
            same &= bool(np.array_equal(paths[False], paths[True]))
        World.batched = True
        s = world._batch.stats if world._batch is not None else dict(configs=0, cleared=0)
        out[qd["name"]] = dict(
            before=tuple(float(np.median(v)) for v in t[False]),
            after=tuple(float(np.median(v)) for v in t[True]),
            identical=same,
            cleared=s["cleared"] / max(s["configs"], 1),
        )
    return out


def _plan_key(doc: dict) -> str:
    """The plan without its wall-clock fields (search seconds, statistics)."""
    d = {k: v for k, v in doc.items() if k != "search"}
    return json.dumps(d, sort_keys=True)


def bench_tasks(plans: int) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        db = Database(path)
        for name in TASKS:
            task = load_task(ROOT / "assets" / "tasks" / f"{name}.toml")
            for batched in (False, True):  # warm-up of each: robot model, caches
                World.batched = batched
                planner.plan(db, task, Options(seed=0))
            t = {False: [], True: []}
            keys = {False: set(), True: set()}
            status = None
            for _ in range(plans):
                for batched in (False, True):
                    World.batched = batched
                    res, wall, _ = _timed(planner.plan, db, task, Options(seed=0))
                    doc = res.document
                    t[batched].append(wall / 1e3)
                    keys[batched].add(_plan_key(doc))
                    status = doc["status"]
            World.batched = True
            out[name] = dict(
                before=float(np.median(t[False])),
                after=float(np.median(t[True])),
                identical=keys[False] == keys[True] and len(keys[True]) == 1,
                status=status,
            )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10, help="seeds per RRTConnect query")
    ap.add_argument("--plans", type=int, default=5, help="warm plans per task")
    ap.add_argument("--mplib", action="store_true", help="also run MPlib (its own venv)")
    args = ap.parse_args(argv)
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores)")
    built = batch_check._sphere_pass is not None
    print(f"sphere pass: {'compiled (sphere_pass.c)' if built else 'numpy (extension not built)'}")
    robot = Robot(robot_spec("panda"))
    queries = br.query_configs(robot)
    auto = bench_queries(robot, queries, args.repeats)
    fixed = bench_queries(robot, queries, args.repeats, br.MPLIB_RANGE)
    theirs = br.bench_mplib(robot, queries, args.repeats) if args.mplib else None
    print(
        "RRTConnect + simplify + 0.01 rad check, ms per query (median; wall / CPU):\n"
        f"{'query':9s} {'range':6s} {'before':>13s} {'after':>13s} {'ratio':>6s}"
        f" {'cleared':>7s} {'same':>5s}" + ("  mplib" if theirs else "")
    )
    for label, res, key in (("auto", auto, "auto_range_ms"), ("0.1", fixed, "median_ms")):
        for name, o in res.items():
            line = (
                f"{name:9s} {label:6s} {o['before'][0]:6.1f}/{o['before'][1]:6.1f}"
                f" {o['after'][0]:6.1f}/{o['after'][1]:6.1f} {o['after'][0] / o['before'][0]:6.2f}"
                f" {o['cleared'] * 100:6.0f}% {str(o['identical']):>5s}"
            )
            if theirs:
                line += f"  {theirs[name][key]:6.1f}"
            print(line)
        b = np.median([o["before"][0] for o in res.values()])
        a = np.median([o["after"][0] for o in res.values()])
        tail = ""
        if theirs:
            m = np.median([theirs[n][key] for n in res])
            tail = f", MPlib {m:.1f} ms (ratio after/MPlib {a / m:.2f})"
        print(f"  median over queries, range {label}: before {b:.1f} ms, after {a:.1f} ms{tail}")
    tasks = bench_tasks(args.plans)
    print("warm plan time, s (median over the plans, interleaved):")
    print(
        f"{'task':14s} {'status':8s} {'before':>7s} {'after':>7s} {'ratio':>6s} {'same plan':>9s}"
    )
    for name, o in tasks.items():
        print(
            f"{name:14s} {o['status']:8s} {o['before']:7.3f} {o['after']:7.3f}"
            f" {o['after'] / o['before']:6.2f} {str(o['identical']):>9s}"
        )
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
