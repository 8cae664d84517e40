"""Generated task families (issue 21): found / valid / infeasible rates and times.

    python -m bench.bench_families [--n 42] [--seed 1] [--time-limit 60] [--cli]
                                   [--family plug_socket ...] [--robot panda ...]
                                   [--out DIR] [--no-check]

Generates ``--n`` tasks (``assets/families.py``: the families in turn, each task's robot
drawn from ``--robot``, default the Panda and the Gen3), builds each into
one fresh database and plans it (in this process through the library functions the CLI
calls, or ``--cli``: ``python -m cli build --task`` / ``python -m cli plan``, slower by
the imports), checks every found plan with ../shared/tools/check-plan --require-timed,
and prints per family: how many were found and valid, invalid, infeasible with a
complete search, not found within the limits, refused, errors; the found rate among the
tasks feasible by construction against issue 21's targets; the median build and plan
times; then every task not found with its cause and the features it is expected to
need. Nothing is asserted here (tests/test_families.py plans a small fixed sample).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from assets.families import FAMILIES, ROBOTS, sample
from bench.family_harness import blockers, by_tag, run_tasks, table
from graspdb import tolerances as tol
from planner import Options


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=42, help="tasks (default: 7 rounds of the 6)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--time-limit", type=float, default=tol.PLAN_TIME_LIMIT, help="[s] per plan")
    ap.add_argument("--family", action="append", choices=FAMILIES)
    ap.add_argument("--robot", action="append", choices=ROBOTS, help="default: both, drawn")
    ap.add_argument("--cli", action="store_true", help="through python -m cli (exit codes)")
    ap.add_argument("--no-check", action="store_true", help="skip check-plan")
    ap.add_argument("--out", default=None, help="keep the tasks, plans and database here")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="graspdb-families-"))
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    robots = tuple(args.robot or ROBOTS)
    tasks = sample(out / "tasks", args.n, args.seed, tuple(args.family or FAMILIES), robots=robots)

    def log(o) -> None:
        print(f"  {o.task.name} ({o.task.robot}): {o.result} (build {o.build_s:.1f} s, "
              f"plan {o.plan_s:.1f} s)", flush=True)  # fmt: skip

    def checked(o, verdict) -> None:
        valid, why = verdict
        what = {True: "valid", False: f"INVALID {why[:300]}", None: why}[valid]
        print(f"  {o.task.name}: check-plan {what}", flush=True)

    results = run_tasks(
        tasks,
        out / "db.sqlite",
        Options(seed=args.seed, time_limit=args.time_limit),
        out,
        check=not args.no_check,
        cli=args.cli,
        log=log,
        checked=checked,
    )
    print(table(results))
    print(blockers(results))
    print(by_tag(results))
    print(
        f"{len(results)} tasks, seed {args.seed}, time limit {args.time_limit:g} s, "
        f"{'CLI' if args.cli else 'in process'}; total {time.perf_counter() - t0:.0f} s; in {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
