"""Cost as the work grows (issue 25, item 5): N parts, and the service against clients.

    python -m bench.bench_scale [--max-n 16] [--quick] [--repeat 2] [--no-service]
                                [--clients 1,2,4,8] [--requests 24] [--png docs/scale.png]

- N parts (bench/scale_tasks.py), in one fresh database: fixture plates with 2..``--max-n``
  pegs in a grid (N = pegs + 1 parts; the plate lies in place, the pegs go in: the family
  check-plan can verify at every size, its holes' clearance above the checker's convex
  pieces' error), long plates with 2..8 pegs in a row (the plate moved too; check-plan
  rejects 6 or more, see docs/limitations.md) and stacks of 3..min(12, max-n) blocks.
  For each: the
  offline build (parts, then the disassembly graph: ``graspdb build`` in process, its
  graph seconds apart), the warm plan (``planner.plan`` with the database open, one
  warm-up query of that task first, median over ``--repeat``), and whether the plan found
  passes /work/shared/tools/check-plan --require-timed. Targets: 16 parts planned in
  at most 10 s warm, the graph built in at most 60 s.
- Service: ``graspdb serve`` with 2 workers on the paper task (bench/bench_service.py's
  server and clients), plans per second against 1, 2, 4 and 8 concurrent clients.

Prints the machine's load, the date and the commit, and writes the curves to ``--png``
(bench/plotkit.py: numpy alone). Nothing is asserted; the machine is shared.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import planner
from bench import bench_service as svc
from bench.plotkit import Panel, chart
from bench.scale_tasks import MAX_BLOCKS, grid_task, plate_task, stack_task
from graspdb.build.builder import build_sequence_task
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.query.context import Options
from planner.robot.build import task_gripper
from planner.viz.raster import write_png

ROOT = Path(__file__).resolve().parents[1]
CHECK_PLAN = Path("/work/shared/tools/check-plan")
if not CHECK_PLAN.exists():  # the repository's copy when not on the project machine
    CHECK_PLAN = ROOT.parent / "shared" / "tools" / "check-plan"
PLAN_TARGET = 10.0  # [s] warm, 16 parts (issue 25)
GRAPH_TARGET = 60.0  # [s] the disassembly graph's build, 16 parts (issue 25)


@dataclass
class Row:
    family: str
    n: int  # parts
    build_s: float  # parts + graph, this task's call
    graph_s: float
    nodes: int
    edges: int
    plan_s: float  # warm median, found or not (wall)
    plan_cpu: float  # the same plans' CPU median (this process: wall inflates under load)
    status: str
    valid: str  # "valid", "INVALID", "-"
    phases: dict  # the plan's search.seconds: setup, ik, rrt, cartesian, graph, total [s]
    truncated: bool  # the graph's search stopped at its build budget in some stance


def machine() -> str:
    """Date, commit and load, one line."""
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout.strip()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"{now}, commit {commit}{' (dirty)' if dirty else ''}, {os.cpu_count()} CPUs, load {load}"
    )


class Checks:
    """check-plan --require-timed on the found plans, after the timed runs (so that the
    checker does not share the CPU with a timed plan), ``jobs`` at a time: ``start``
    keeps a plan, ``wait`` checks them all. An invalid plan is kept in ``keep`` and the
    checker's first lines are printed."""

    def __init__(self, keep: Path, jobs: int = 2):
        self.keep, self.jobs, self.queue = keep, jobs, []

    def start(self, doc: dict, name: str) -> None:
        self.keep.mkdir(parents=True, exist_ok=True)
        path = self.keep / f"{name}.plan.json"
        path.write_text(json.dumps(doc))
        self.queue.append((name, path))

    def wait(self) -> dict[str, str]:
        verdicts: dict[str, str] = {}
        running: list[tuple[str, Path, subprocess.Popen]] = []
        todo = list(self.queue)
        while todo or running:
            while todo and len(running) < self.jobs:
                name, path = todo.pop(0)
                cmd = [str(CHECK_PLAN), str(path), "--require-timed"]
                out = subprocess.PIPE
                running.append((name, path, subprocess.Popen(cmd, stdout=out, text=True)))
            name, path, proc = running.pop(0)
            text = proc.communicate()[0]
            if proc.returncode == 0:
                path.unlink()
                verdicts[name] = "valid"
            else:
                verdicts[name] = "INVALID"
                lines = "\n    ".join(text.splitlines()[:3])
                print(f"  check-plan on {path}:\n    {lines}", flush=True)
        return verdicts


def one(db: Database, checks: Checks | None, family: str, path: Path, repeat: int) -> Row:
    task = load_task(path)
    t0 = time.perf_counter()
    rep = build_sequence_task(db, task, gripper=task_gripper(task))
    build_s = time.perf_counter() - t0
    d = rep.disassembly
    planner.plan(db, task, Options(seed=0))  # warm-up: this task's first query
    secs, cpus, doc = [], [], {}
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        doc = planner.plan(db, task, Options(seed=0)).document
        secs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    found = doc.get("status") == "found"
    if found and checks is not None:
        checks.start(doc, path.stem)
    valid = "?" if found and checks is not None else "-"  # set when the checks are done
    search = doc.get("search", {})
    cut = search.get("disassembly", {}).get("stats", {}).get("stances", [])
    return Row(
        family,
        len(task.parts),
        build_s,
        d.seconds,
        d.nodes,
        d.edges,
        statistics.median(secs),
        statistics.median(cpus),
        doc.get("status", "?"),
        valid,
        dict(search.get("seconds", {})),
        any(st.get("truncated") for st in cut),
    )


def parts_curve(max_n: int, repeat: int, quick: bool, checked: bool, keep: Path) -> list[Row]:
    pegs = [2, 4] if quick else [p for p in (2, 4, 6, 8, 12, 15, 16) if p <= max_n]
    row = [2, 4] if quick else [p for p in (2, 4, 6, 8) if p <= max_n]
    top = min(MAX_BLOCKS, max_n)
    blocks = [3, 4] if quick else [b for b in (3, 4, 6, 8, 10, 12) if b <= top]
    rows = []
    checks = Checks(keep) if checked else None
    print("family   N  build s  graph s  nodes  removals  plan s (warm median)  CPU s  status")
    with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmpdir:
        tmp = Path(tmpdir)
        db = Database(tmp / "scale.sqlite", create=True)
        try:
            jobs = [("grid", grid_task(tmp, p)) for p in pegs]
            jobs += [("row", plate_task(tmp, p)) for p in row]
            jobs += [("stack", stack_task(tmp, b)) for b in blocks]
            for family, path in jobs:
                r = one(db, checks, family, path, repeat)
                rows.append(r)
                plan = f"{r.plan_s:8.2f}"
                print(
                    f"{r.family:6s} {r.n:3d}  {r.build_s:7.2f}  {r.graph_s:7.2f}  {r.nodes:5d}"
                    f"  {r.edges:8d}  {plan}              {r.plan_cpu:6.2f}  {r.status:7s}"
                    f"{'  (graph cut at its budget)' if r.truncated else ''}",
                    flush=True,
                )
        finally:
            db.close()
        if checks is not None:  # before the task files go
            print("check-plan --require-timed on the found plans (the last ones) ...", flush=True)
            verdicts = checks.wait()
            for r, (_, path) in zip(rows, jobs, strict=True):
                r.valid = verdicts.get(path.stem, r.valid)
    print("family   N  status   check-plan")
    for r in rows:
        print(f"{r.family:6s} {r.n:3d}  {r.status:8s} {r.valid}")
    names = ("setup", "ik", "cartesian", "rrt", "graph")
    # the planner's timers nest (its IK runs inside the regrasp-graph search), so the
    # phases do not add up to the total
    print("where a warm plan's time goes (the plan's search.seconds, last run; nested) [s]:")
    print("family   N  " + "  ".join(f"{k:>9s}" for k in names) + "     total")
    for r in rows:
        ph = r.phases
        print(
            f"{r.family:6s} {r.n:3d}  "
            + "  ".join(f"{ph.get(k, 0.0):9.2f}" for k in names)
            + f"  {ph.get('total', 0.0):8.2f}"
        )
    for r in (r for r in rows if r.n >= 16):
        print(
            f"{r.family} of {r.n} parts: plan {r.plan_s:.2f} s ({r.plan_cpu:.2f} s CPU), "
            f"{r.status}, check-plan "
            f"{r.valid} (target <= {PLAN_TARGET:g} s warm), graph {r.graph_s:.1f} s "
            f"(target <= {GRAPH_TARGET:g} s)"
        )
    for fam in dict.fromkeys(r.family for r in rows):
        rs = [r for r in rows if r.family == fam]
        found = [r for r in rs if r.status == "found"]
        valid = [r for r in found if r.valid == "valid"]
        print(
            f"{fam}: {len(found)} of {len(rs)} found, {len(valid)} of {len(found)} check-plan valid"
        )
    return rows


def service_curve(clients: list[int], requests: int, workers: int) -> list[tuple[int, float]]:
    """Plans per second of the paper task against each client count (one server)."""
    out = []
    with tempfile.TemporaryDirectory(prefix="bench-scale-svc-") as tmpdir:
        tmp = Path(tmpdir)
        db = tmp / "s.sqlite"
        subprocess.run(
            [sys.executable, "-m", "cli", "build", "--task", str(svc.PAPER), "--db", str(db)],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        proc, url = svc._start(db, workers, max(clients), tmp / "serve.log", None)
        try:
            target = svc.Target("scale", url, [{}])
            task = svc.paper_request()
            svc.throughput(target, task, workers, 2 * workers)  # warm both workers
            for c in clients:
                rate = svc.throughput(target, task, c, max(requests, 2 * c))
                out.append((c, rate))
                print(f"service, {workers} workers, {c} clients: {rate:.2f} plans/s", flush=True)
        finally:
            svc._stop(proc)
    return out


def found_s(r: Row, valid: bool = True) -> float | None:
    """A row's plan time on the chart: a plan not found is a gap, not a point; a found
    plan goes on the valid or the check-plan-invalid series."""
    if r.status != "found":
        return None
    return r.plan_s if (r.valid != "INVALID") == valid else None


def plot(rows: list[Row], service: list[tuple[int, float]], png: Path, stamp: str) -> None:
    fam = {f: [r for r in rows if r.family == f] for f in dict.fromkeys(r.family for r in rows)}
    panels = [
        Panel(
            "DISASSEMBLY GRAPH BUILD",
            "PARTS N",
            "S",
            [(f"{f} graph s", [r.n for r in rs], [r.graph_s for r in rs]) for f, rs in fam.items()],
            hlines=[("TARGET 60 S", GRAPH_TARGET)],
        ),
        Panel(
            "WARM PLAN",
            "PARTS N",
            "S",
            [
                (f"{f} plan s (valid)", [r.n for r in rs], [found_s(r) for r in rs])
                for f, rs in fam.items()
            ]
            + [
                (
                    f"{f} found, check-plan invalid",
                    [r.n for r in rs],
                    [found_s(r, False) for r in rs],
                )
                for f, rs in fam.items()
                if any(found_s(r, False) for r in rs)
            ],
            hlines=[("TARGET 10 S", PLAN_TARGET)],
        ),
        Panel(
            "GRAPH SIZE",
            "PARTS N",
            "REMOVALS",
            [(f"{f} removals", [r.n for r in rs], [r.edges for r in rs]) for f, rs in fam.items()],
        ),
    ]
    if service:
        panels.append(
            Panel(
                "SERVICE, 2 WORKERS",
                "CLIENTS",
                "PLANS/S",
                [("paper task plans/s", [c for c, _ in service], [r for _, r in service])],
                log_y=False,
            )
        )
    img = chart(panels)
    from bench.plotkit import text

    text(img, 6, img.shape[0] - 10, stamp[:90])
    png.parent.mkdir(parents=True, exist_ok=True)
    write_png(png, img)
    print(f"wrote {png}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-n", type=int, default=16, help="most pegs (and blocks, up to 12)")
    ap.add_argument(
        "--quick", action="store_true", help="plates of 2, 4 pegs (both kinds), stacks of 3, 4"
    )
    ap.add_argument("--repeat", type=int, default=2, help="warm plans per task (median)")
    ap.add_argument("--no-check", action="store_true", help="skip check-plan on the plans")
    ap.add_argument("--no-service", action="store_true")
    ap.add_argument("--clients", default="1,2,4,8")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--requests", type=int, default=24, help="plans per client count")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "scale.png")
    keep = Path(tempfile.gettempdir()) / "bench-scale-invalid"
    ap.add_argument("--keep", type=Path, default=keep, help="where invalid plans are kept")
    args = ap.parse_args(argv)
    stamp = machine()
    print(stamp)
    rows = parts_curve(args.max_n, args.repeat, args.quick, not args.no_check, args.keep)
    service = []
    if not args.no_service:
        clients = [int(c) for c in args.clients.split(",")]
        service = service_curve([1, 2] if args.quick else clients, args.requests, args.workers)
    print(f"after: load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    plot(rows, service, args.png, stamp)


if __name__ == "__main__":
    main()
