"""Screw joints (issue 26): plan time against the number of turns, regrasps per turn,
and execution time against the time-optimal bound.

    python -m bench.bench_screw [--turns 1.5 2 3] [--table] [--gen3]

Generated tasks (assets.screw_tasks): a right-handed bolt into a plain-bore block with
each number of turns (Panda; with --gen3 also the Kinova Gen3, whose last joint turns
farther per grasp), and with --table the four-legged table (four identical 2-turn legs
into a top). Each is built into a copy of the test database (the build's time is shown,
not counted in the plan's), then planned once. Columns:

- ``plan s``: the planner's wall time (search.seconds.total) and, of it, ``screw s``:
  the threaded parts' screwing (turns, releases, regrasps; planner.assembly.screw_steps);
- ``regrasps``, ``per turn``: releases between turns (search.screw), over all threaded
  parts, and per turn of thread;
- ``screw exec s`` / ``bound s``: the screw moves' timed duration against their
  time-optimal bound along the same paths (velocity and acceleration limits only,
  planner.timing.profile.lower_bound, as bench_timing); ``plan exec s`` / ``bound s``:
  the same for the whole plan.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

import planner
from assets.screw_tasks import bolt_task, table_task
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options
from planner.robot.arm import Robot
from planner.robot.build import build_for_task
from planner.robot.robots import robot_spec
from planner.timing.profile import lower_bound
from planner.timing.timeplan import robot_limits

ROOT = Path(__file__).resolve().parents[1]


def _row(name: str, turns: float, build_s: float, doc: dict) -> str:
    if doc["status"] != "found":
        return f"{name:22s} {turns:5.1f}  {build_s:7.1f}  {doc['status']}"
    s = doc["search"]
    lim = robot_limits(Robot(robot_spec(doc["robot"]["model"])))
    screw = [st for st in doc["steps"] if st.get("label") == "screw"]
    moves = [st for st in doc["steps"] if st["type"] == "move"]
    dur = s["execution"]["move_durations_s"]
    screw_exec = sum(d for st, d in zip(moves, dur, strict=True) if st.get("label") == "screw")
    screw_bound = sum(lower_bound(np.array(st["path"]), lim) for st in screw)
    bound = sum(lower_bound(np.array(st["path"]), lim) for st in moves)
    info = s.get("screw", {})
    regrasps = sum(v["regrasps"] for v in info.values())
    total_turns = sum(v["turns"] for v in info.values())
    screw_s = sum(v["seconds"] for v in info.values())
    return (
        f"{name:22s} {turns:5.1f}  {build_s:7.1f}  {s['seconds']['total']:6.2f}  {screw_s:7.2f}"
        f"  {regrasps:8d}  {regrasps / total_turns:8.2f}  {screw_exec:12.2f}  {screw_bound:7.2f}"
        f"  {s['execution']['duration_s']:11.2f}  {bound:7.2f}"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--turns", type=float, nargs="+", default=[1.5, 2.0, 3.0])
    ap.add_argument("--table", action="store_true", help="also the four-legged table")
    ap.add_argument("--gen3", action="store_true", help="also the bolts with the Gen3")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "screw.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        tasks = [("bolt panda", t, bolt_task(Path(tmp), t)) for t in args.turns]
        if args.gen3:
            tasks += [("bolt gen3", t, bolt_task(Path(tmp), t, robot="gen3_robotiq_2f85"))
                      for t in args.turns]  # fmt: skip
        if args.table:
            tasks.append(("table (4 legs) panda", 2.0, table_task(Path(tmp))))
        print(
            "task                   turns  build s  plan s  screw s  regrasps  per turn"
            "  screw exec s  bound s  plan exec s  bound s"
        )
        with Database(path) as db:
            for name, turns, task_path in tasks:
                t0 = time.perf_counter()
                build_for_task(db, load_task(task_path))
                build_s = time.perf_counter() - t0
                doc = planner.plan(db, load_task(task_path), Options(seed=0)).document
                print(_row(name, turns, build_s, doc), flush=True)


if __name__ == "__main__":
    main()
