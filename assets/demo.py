"""The bundled demo (``make demo``): build the database, plan the bundled tasks, check them.

    python -m assets.demo [--db graspdb.sqlite] [--out out]

1. ``graspdb db upgrade`` (creates the database, or migrates an older one), then
   ``graspdb build --task`` for each bundled task (parts and pairs, for the task's
   robot's gripper; a no-op when the database already has them);
2. ``graspdb plan assets/tasks/paper.toml --out out/paper.json``, the same task for
   the Kinova Gen3 (``paper_gen3.toml``, ``out/paper_gen3.json``), and the two threaded
   tasks for the Panda: a bolt screwed into a block (``bolt.toml``) and a four-legged
   table (``table.toml``), turned in along their helices with regrasps;
3. the independent checker ../shared/tools/check-plan on the plans (each must be timed),
   when present.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "assets" / "tasks"
CHECKER = ROOT.parent / "shared" / "tools" / "check-plan"
BUILT = ("paper", "regrasp", "paper_gen3", "bolt", "table")  # assets/tasks/<name>.toml
PLANNED = ("paper", "paper_gen3", "bolt", "table")  # each plan checked
# The table's four legs, each turned in with regrasps, need more than the default 60 s
# search (measured: found in 225 s at load 7 on 2 cores, infeasible at 60 s).
TIME_LIMIT = {"table": 600.0}  # [s] graspdb plan --time-limit, by task


def graspdb(*args: str) -> int:
    cmd = [sys.executable, "-m", "cli", *args]
    print("$ graspdb " + " ".join(args), flush=True)
    return subprocess.run(cmd, cwd=ROOT).returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=str(ROOT / "graspdb.sqlite"))
    ap.add_argument("--out", default=str(ROOT / "out"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    # A demo database left by an older checkout is migrated, not refused.
    if graspdb("db", "upgrade", "--db", args.db):
        return 1
    for task in BUILT:
        if graspdb("build", "--task", str(TASKS / f"{task}.toml"), "--db", args.db):
            return 1
    plans = []
    for task in PLANNED:
        plan = out / f"{task}.json"
        limit = ("--time-limit", str(TIME_LIMIT[task])) if task in TIME_LIMIT else ()
        rc = graspdb(
            "plan", str(TASKS / f"{task}.toml"), "--db", args.db, "--out", str(plan), *limit
        )
        if rc != 0:
            print(f"demo: the {task} task was not planned", file=sys.stderr)
            return 1
        plans.append(plan)
    if CHECKER.exists():
        for plan in plans:
            print(f"$ {CHECKER.relative_to(ROOT.parent)} {plan} --require-timed", flush=True)
            if subprocess.run([str(CHECKER), str(plan), "--require-timed"]).returncode != 0:
                print("demo: the checker rejected the plan", file=sys.stderr)
                return 1
    else:
        print(f"(the checker {CHECKER} is not here; skipped)")
    print(f"demo done in {time.perf_counter() - t0:.1f} s: plans in {', '.join(map(str, plans))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
