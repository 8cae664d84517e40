"""Physics replay benchmark: how many found plans work in MuJoCo, and how fast.

    python -m bench.bench_simulate [--random 20] [--seed 1] [--skip-nparts]

Plans each bundled two-part task (both robots where a task exists for them), the
bundled N-part tasks (built first) and ``--random`` random stable-pose variants of the
two-part tasks (``assets/random_tasks.py``), checks every found plan with
../shared/tools/check-plan --require-timed, and simulates it (``graspdb simulate``'s
library call). Prints one row per plan: check-plan's verdict, the simulation's verdict,
its first failure, simulated and wall seconds and the real-time factor (on the wall clock
and per CPU second); then the rates and the machine's load.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import planner
from assets.random_tasks import PAIRS, TASKS, random_tasks
from graspdb.parts.task import load_task, parse_task
from graspdb.store import Database
from planner import Options
from planner.robot.build import build_for_task
from planner.sim.replay import simulate_plan

ROOT = Path(__file__).resolve().parents[1]
CHECK_PLAN = ROOT.parent / "shared" / "tools" / "check-plan"
GEN3 = ("paper_gen3", "regrasp_gen3")
OTHER = ("carton",)  # bundled two-part tasks with no random variants (bolt: threads, not simulated)
NPARTS = ("stack", "plate", "box", "frame")


def _checked(plan: dict, tmp: Path) -> bool:
    path = tmp / "plan.json"
    path.write_text(json.dumps(plan))
    proc = subprocess.run([str(CHECK_PLAN), str(path), "--require-timed"], capture_output=True)
    return proc.returncode == 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=20, help="random stable-pose tasks in all")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skip-nparts", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        path = tmp / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", path)
        db = Database(path)
        tasks = []
        for name in (*(() if args.skip_nparts else NPARTS), *PAIRS, *OTHER, *GEN3):
            task_path = TASKS / f"{name}.toml"
            tasks.append((name, load_task(task_path)))
            build_for_task(db, tasks[-1][1])
        per = max(1, -(-args.random // len(PAIRS))) if args.random else 0
        n_random = 0
        for name in PAIRS:
            for i, data in enumerate(random_tasks(db, name, per, args.seed)):
                if n_random >= args.random:
                    break
                tasks.append((f"{name}_{i:02d}", parse_task(data, TASKS, f"{name}_{i:02d}")))
                n_random += 1
        print(
            "task             check-plan  simulation  sim s   wall s  x real time  x per CPU s  "
            "first failure"
        )
        rows = []
        for label, task in tasks:
            if task.multi:  # graspdb-task/2: a sequence
                plan = planner.plan(db, task, Options(seed=args.seed)).document
            else:
                plan = planner.plan(db, task, Options(seed=args.seed)).document
            if plan["status"] != "found":
                print(f"{label:16s} {'not found':10s}")
                rows.append((label, None, None, None, None))
                continue
            valid = _checked(plan, tmp)
            rep = simulate_plan(plan, db, where=label)
            fail = rep.failure.text(rep.steps) if rep.failure else ""
            print(
                f"{label:16s} {'valid' if valid else 'INVALID':10s}  {rep.verdict.value:10s} "
                f"{rep.sim_seconds:6.1f} {rep.wall_seconds:7.1f}  {rep.realtime_factor:8.1f}x  "
                f"{rep.cpu_realtime_factor:10.1f}x  {fail}",
                flush=True,
            )
            rows.append(
                (label, valid, rep.failure is None, rep.realtime_factor, rep.cpu_realtime_factor)
            )
        found = [r for r in rows if r[1] is not None]
        works = [r for r in found if r[2]]
        accepted_fail = [r for r in found if r[1] and not r[2]]
        print(
            f"\n{len(found)} of {len(rows)} tasks planned; {len(works)} of {len(found)} found "
            f"plans work in simulation; {len(accepted_fail)} accepted by check-plan fail in it"
        )
        # the wall-clock factor depends on what else runs: the 5x target is for the 2-core
        # machine, so the load it ran under is printed with it
        print(f"load average (1 min) at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
        if found:
            rtf, cpu = sorted(r[3] for r in found), sorted(r[4] for r in found)
            print(
                f"real-time factor: min {rtf[0]:.1f}x, median {rtf[len(rtf) // 2]:.1f}x "
                f"(per CPU second: min {cpu[0]:.1f}x, median {cpu[len(cpu) // 2]:.1f}x)"
            )
        db.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
