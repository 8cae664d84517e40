"""The whole ``graspdb plan`` process against the floor (issue 25, item 1).

    python -m bench.bench_floor [--repeat 7]

The floor is a bare Python importing what any planner process must: numpy, sqlite3,
pinocchio and coal. Our time is ``graspdb plan`` of the paper task on a copy of the
test database, as a process timed from the outside (start, imports, the database read,
the search, the plan JSON written). Runs alternate (floor, ours, floor, ...) so that
both see the same load, printed with the ratio (wall time, and CPU time, which a loaded
machine inflates less); the target is at most 2x the floor.

Bytecode: with PYTHONDONTWRITEBYTECODE set (as in this project's sessions), every run
would compile the project's sources again, which an installed graspdb never does; the
runs here write bytecode into a temporary PYTHONPYCACHEPREFIX instead, warmed once.
Then where our time goes, beyond the floor: ``-X importtime`` of one run (the imports
beyond the floor's, own time by package), and one run of the same steps as
``graspdb plan`` with each step's CPU time (median of 3 runs, each a new process): the
imports, reading the task and the database, setting up the robot and world, the search,
the plan document (timing the trajectories) and its JSON; and the rest of the process's
CPU time (the interpreter's start, and its exit, which ``graspdb plan`` makes as soon as
the plan is written: cli.main.main).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOOR = "import numpy, sqlite3, pinocchio, coal"


def _run(cmd: list[str], env: dict) -> tuple[float, float]:
    """(wall s, CPU s: user + system) of one run of ``cmd``."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    secs = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"bench_floor: {' '.join(cmd[1:4])} failed: {done.stderr.strip()}")
    return secs, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


# The steps of ``graspdb plan`` (cli/plan.py, planner.assembly.entry.plan), one CPU
# time each: what a ``graspdb plan`` process spends beyond the floor's imports.
STEPS = """
import sys, time
T = [time.process_time()]
import numpy, sqlite3, pinocchio, coal
T.append(time.process_time())
from cli.main import cli
from cli.output import json_text
from cli.plan import _collector_spared  # as the command imports the planner
with _collector_spared():
    from graspdb.parts.task import load_task
    from graspdb.store import Database
    from planner import Options
    from planner.assembly.entry import stack_for
    from planner.query.setup import setup
T.append(time.process_time())
task = load_task(sys.argv[1])
with Database(sys.argv[2]) as db:
    stack = stack_for(task)
    problem = stack.load(db, task)
    T.append(time.process_time())
    ctx = setup(problem, Options())
    T.append(time.process_time())
    found = stack.search(ctx, problem)
    T.append(time.process_time())
    doc = stack.document(ctx, problem, found)
    T.append(time.process_time())
json_text(doc)
T.append(time.process_time())
print(" ".join(f"{b - a:.6f}" for a, b in zip(T, T[1:])), flush=True)
import os
os._exit(0)  # as cli.main.main ends a query's process: no interpreter teardown
"""
STEP_NAMES = ("floor's imports", "our imports", "reads", "setup", "search", "document", "JSON")
# and what the process spent outside them: the interpreter's start and the exit
OUTSIDE = "start and exit"


def _steps(task: Path, db: Path, env: dict, runs: int = 3) -> list[float]:
    """Median CPU seconds of each of STEP_NAMES, then OUTSIDE (the process's CPU time
    less its steps'), over ``runs`` new processes."""
    rows = []
    for _ in range(runs):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(
            [sys.executable, "-c", STEPS, str(task), str(db)],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
        )
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise SystemExit(f"bench_floor: the steps failed: {done.stderr.strip()[-300:]}")
        steps = [float(x) for x in done.stdout.split()]
        total = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
        rows.append([*steps, total - sum(steps)])
    return [statistics.median(col) for col in zip(*rows, strict=True)]


def _imports(cmd: list[str], env: dict) -> dict[str, int]:
    """Module -> its own import microseconds (``-X importtime``, self column)."""
    done = subprocess.run(
        [cmd[0], "-X", "importtime", *cmd[1:]], cwd=ROOT, env=env, capture_output=True, text=True
    )
    out: dict[str, int] = {}
    for line in done.stderr.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if len(parts) == 3 and parts[0].strip().isdigit():
            out[parts[2].strip()] = int(parts[0])
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "demo.sqlite"
        shutil.copy(ROOT / "tests" / "data" / "demo.sqlite", db)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = str(Path(tmp) / "pycache")
        floor = [sys.executable, "-c", FLOOR]
        ours = [sys.executable, "-m", "cli", "plan", "assets/tasks/paper.toml", "--db", str(db)]
        _run(floor, env), _run(ours, env)  # bytecode written, files cached
        t_floor, t_ours = [], []
        for _ in range(args.repeat):
            t_floor.append(_run(floor, env))
            t_ours.append(_run(ours, env))
        load = os.getloadavg()
        print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")
        print("process (median of runs)                       wall s   CPU s (user + system)")
        fw, fc = (statistics.median(x) for x in zip(*t_floor, strict=True))
        ow, oc = (statistics.median(x) for x in zip(*t_ours, strict=True))
        print(f"floor: python -c '{FLOOR}'  {fw:6.3f}  {fc:6.3f}")
        print(f"graspdb plan assets/tasks/paper.toml            {ow:6.3f}  {oc:6.3f}")
        print(f"ratio (target <= 2)                             {ow / fw:6.2f}  {oc / fc:6.2f}")
        floor_imports = _imports(floor, env)
        extra: dict[str, int] = {}
        for name, us in _imports(ours, env).items():
            if name not in floor_imports:
                top = name.split(".")[0]
                extra[top] = extra.get(top, 0) + us
        top = sorted(extra.items(), key=lambda kv: -kv[1])[:8]
        print(
            f"imports beyond the floor's: {sum(extra.values()) / 1000:.0f} ms "
            "(-X importtime, own time by package: "
            + ", ".join(f"{k} {v / 1000:.0f}" for k, v in top)
            + ")"
        )
        steps = _steps(ROOT / "assets" / "tasks" / "paper.toml", db, env)
        print(
            "our CPU by step (ms, median of 3 processes): "
            + ", ".join(
                f"{n} {1e3 * v:.0f}" for n, v in zip((*STEP_NAMES, OUTSIDE), steps, strict=True)
            )
        )


if __name__ == "__main__":
    main()
