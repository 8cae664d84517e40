"""Screw joints (issue 26): plan time against the number of turns, regrasps per turn,
and execution time against the time-optimal bound.

    python -m bench.bench_screw [--turns 1.5 2 3] [--no-table] [--gen3] [--no-check]

Generated tasks (assets.screw_tasks): a right-handed bolt into a plain-bore block with
each number of turns (Panda; with --gen3 also the Kinova Gen3, whose last joint turns
farther per grasp), and the four-legged table (four identical 2-turn legs into a top;
not with --no-table). Each is built into a copy of the committed screw test database
(tests/data/screw.sqlite: what is current there is not rebuilt; the build's time is
shown, not counted in the plan's), then planned once (seed 0) and checked with
check-plan --require-timed (not with --no-check; an invalid plan makes the exit status
1). Columns:

- ``plan s``: the planner's wall time (search.seconds.total) and, of it, ``screw s``:
  the threaded parts' screwing (turns, releases, regrasps; planner.assembly.screw_steps);
- ``regr``, ``/turn``: releases between turns (search.screw), over all threaded parts,
  and per turn of thread;
- ``screw exec`` / ``bound``: the screw moves' timed duration [s] against their
  time-optimal bound along the same paths (velocity and acceleration limits only,
  planner.timing.profile.lower_bound, as bench_timing), ``ratio`` of the sums and
  ``worst`` the largest of any one screw move; ``stop-bound``: the same bound resting at
  each path's sharp corners (planner.timing.dense.stop_bound: where the wrist reaches
  its limit and the other joints take over, no trajectory along the path passes at
  speed) and ``worst/stop``, the largest ratio against it;
- ``plan exec`` / ``bound``: the whole plan's duration and bound [s]; ``valid``.

The machine's load average (1 min) is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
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
from planner.timing.dense import stop_bound
from planner.timing.profile import lower_bound
from planner.timing.timeplan import robot_limits

ROOT = Path(__file__).resolve().parents[1]
SCREW_DB = ROOT / "tests" / "data" / "screw.sqlite"
CHECK_PLAN = ROOT.parent / "shared" / "tools" / "check-plan"
HEADER = (
    "task                   turns  build s  plan s  screw s  regr  /turn  screw exec  bound"
    "  ratio  worst  stop-bound  worst/stop  plan exec  bound  valid"
)


def _valid(doc: dict, tmp: Path) -> str:
    """check-plan --require-timed on the plan: 'yes', 'NO' or 'n/a' (no checker here)."""
    if not CHECK_PLAN.exists():
        return "n/a"
    path = tmp / "plan.json"
    path.write_text(json.dumps(doc))
    res = subprocess.run([str(CHECK_PLAN), str(path), "--require-timed"], capture_output=True)
    return "yes" if res.returncode == 0 else "NO"


def _row(name: str, turns: float, build_s: float, doc: dict, valid: str) -> str:
    if doc["status"] != "found":
        return f"{name:22s} {turns:5.1f}  {build_s:7.1f}  {doc['status']}"
    s = doc["search"]
    lim = robot_limits(Robot(robot_spec(doc["robot"]["model"])))
    moves = [st for st in doc["steps"] if st["type"] == "move"]
    dur = s["execution"]["move_durations_s"]
    screw = [(np.array(st["path"]), d) for st, d in zip(moves, dur, strict=True)
             if st.get("label") == "screw"]  # fmt: skip
    b = np.array([lower_bound(P, lim) for P, _ in screw])
    bs = np.array([stop_bound(P, lim) for P, _ in screw])
    d = np.array([x for _, x in screw])
    bound = sum(lower_bound(np.array(st["path"]), lim) for st in moves)
    info = s.get("screw", {})
    regrasps = sum(v["regrasps"] for v in info.values())
    total_turns = sum(v["turns"] for v in info.values())
    screw_s = sum(v["seconds"] for v in info.values())
    ratio, worst, worst_stop = d.sum() / b.sum(), (d / b).max(), (d / bs).max()
    return (
        f"{name:22s} {turns:5.1f}  {build_s:7.1f}  {s['seconds']['total']:6.2f}  {screw_s:7.2f}"
        f"  {regrasps:4d}  {regrasps / total_turns:5.2f}  {d.sum():10.2f}  {b.sum():5.2f}"
        f"  {ratio:5.2f}  {worst:5.2f}  {bs.sum():10.2f}  {worst_stop:10.2f}"
        f"  {s['execution']['duration_s']:9.2f}  {bound:5.2f}  {valid}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--turns", type=float, nargs="+", default=[1.5, 2.0, 3.0])
    ap.add_argument("--no-table", action="store_true", help="not the four-legged table")
    ap.add_argument("--gen3", action="store_true", help="also the bolts with the Gen3")
    ap.add_argument("--no-check", action="store_true", help="do not run check-plan")
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "screw.sqlite"
        shutil.copy(SCREW_DB, path)
        tasks = [("bolt panda", t, bolt_task(Path(tmp), t)) for t in args.turns]
        if args.gen3:
            tasks += [("bolt gen3", t, bolt_task(Path(tmp), t, robot="gen3_robotiq_2f85"))
                      for t in args.turns]  # fmt: skip
        if not args.no_table:
            tasks.append(("table (4 legs) panda", 2.0, table_task(Path(tmp))))
        print(HEADER, flush=True)
        with Database(path) as db:
            for name, turns, task_path in tasks:
                t0 = time.perf_counter()
                build_for_task(db, load_task(task_path))
                build_s = time.perf_counter() - t0
                opts = Options(seed=0, time_limit=600)  # the table takes ~2 min here
                doc = planner.plan(db, load_task(task_path), opts).document
                found = doc["status"] == "found"
                valid = "-" if args.no_check or not found else _valid(doc, Path(tmp))
                bad += valid == "NO"
                print(_row(name, turns, build_s, doc, valid), flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
