"""The build of a CAD-like plug and socket (10k triangles each), stage by stage.

    python -m bench.bench_cad_build [--segments 240] [--clearance 0.1] [--repeat 1]
                                    [--workers N | --jobs N] [--per-part] [--compare]

Generates the pair (``bench.cad_pair``: a headed pin through a block's chamfered bore,
0.1 mm clearance), runs the whole ``graspdb build --task`` on a fresh database under
cProfile (process time, so other load on a shared machine counts less), and prints
each stage's cumulative CPU seconds and its share of the build, then the wall and CPU
totals and the parts' piece counts and fidelity. With ``--workers N`` the parts (and
the pair) are built on a local Dask cluster of N processes (``graspdb build --workers``):
the profile then sees this process only (the task's checks), the wall time is the
build's. ``--per-part`` first builds each part
alone (load, repair, pieces, placements, grasps for the Panda's hand: what ``graspdb
build`` stores for it, no database, no pair) and prints its wall and CPU seconds, and
its stages' CPU seconds. The build runs as ``graspdb build`` does by default: the parts
on forked processes of this machine (``graspdb.build.localpool``), whose time the profile does
not see (only this process's); ``--jobs 1`` builds in this process. ``--compare`` builds
serially (``--jobs 1``) and by default, ``--repeat`` times, alternating, and prints each
wall time, the load average, the best walls' ratio and whether the two databases hold
the same rows (``bench.dbcontent``). Nothing asserts times.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sqlite3
import sys
import tempfile
import time
from pathlib import Path

from bench.cad_pair import write
from cli.main import main as cli_main

# (label, module file, function): cumulative times, so nested stages overlap their parents
STAGES = (
    ("load + repair (per part)", "graspdb/parts/part.py", "parse_part"),
    ("convex pieces: exact split", "graspdb/geometry/decompose.py", "exact_pieces"),
    ("convex pieces: coacd", "graspdb/geometry/decompose.py", "_coacd"),
    ("convex pieces: excess/deficit", "graspdb/geometry/piece_error.py", "piece_error"),
    ("stable placements", "graspdb/offers/placements.py", "stable_placements"),
    ("grasps (all)", "graspdb/offers/grasps.py", "plan_grasps"),
    ("  grasps: contact pairs", "graspdb/offers/grasps.py", "_contact_pairs"),
    ("  grasps: hand collision", "graspdb/offers/grasps.py", "_collision_free"),
    ("grasps clearing the table", "graspdb/offers/placements.py", "grasps_clearing_table"),
    ("task pose check: interference", "graspdb/geometry/sweep.py", "check_relative"),
    ("task pose check: support", "graspdb/pairs/assembly.py", "check_supported"),
    ("pair (all)", "graspdb/build/pairside.py", "pair_rows"),
    ("  pair: insertion sweep", "graspdb/geometry/sweep.py", "evaluate_directions"),
    ("  pair: gravity", "graspdb/offers/gravity.py", "rest"),
    ("imports", "<frozen importlib._bootstrap>", "_find_and_load"),
)


def _cumulative(stats: pstats.Stats, path: str, func: str) -> float:
    total = 0.0
    for (file, _, name), (_, _, _, ct, _) in stats.stats.items():
        if name == func and file.endswith(path):
            total = max(total, ct)  # recursive entries repeat the outermost time
    return total


def run_once(
    task: Path, db: Path, workers: int = 0, jobs: int | None = None
) -> tuple[pstats.Stats, float, float]:
    """Build the task into db under cProfile: (stats, wall s, CPU s of this process)."""
    argv = sys.argv
    sys.argv = ["graspdb", "build", "--db", str(db), "--task", str(task)]
    if workers:
        sys.argv += ["--workers", str(workers)]
    if jobs is not None:
        sys.argv += ["--jobs", str(jobs)]
    prof = cProfile.Profile(time.process_time)
    wall, cpu = time.perf_counter(), time.process_time()
    prof.enable()
    try:
        cli_main()
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    finally:
        prof.disable()
        sys.argv = argv
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return pstats.Stats(prof), wall, cpu


def per_part(task: Path) -> None:
    """Each part of the pair built alone: wall and CPU seconds, and per stage."""
    from graspdb.build import partrows
    from graspdb.geometry import decompose
    from graspdb.grippers.gripper import load_gripper
    from graspdb.offers import grasps, placements
    from graspdb.parts.part import load_part

    cpu: dict[str, float] = {}

    def timed(mod, name: str, label: str) -> None:
        fn = getattr(mod, name)

        def wrapper(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                cpu[label] = cpu.get(label, 0.0) + time.process_time() - t

        setattr(mod, name, wrapper)

    stages = (
        (decompose, "exact_pieces", "exact split"),
        (decompose, "piece_error", "piece error"),
        (partrows, "stable_placements", "placements"),
        (grasps, "_contact_pairs", "contact pairs"),
        (grasps, "_collision_free", "hand collision"),
        (partrows, "plan_grasps", "grasps"),
        (partrows, "grasps_clearing_table", "clearing table"),
    )
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in stages]
    for mod, name, label in stages:
        timed(mod, name, label)
    try:
        gripper = load_gripper("panda_hand")
        for name in ("plug", "socket"):
            cpu.clear()
            wall, c0 = time.perf_counter(), time.process_time()
            part = load_part(task.parent / f"{name}.stl", name)
            cpu["load + repair"] = time.process_time() - c0
            partrows.part_rows(part, gripper, partrows.BuildParams())
            wall, c = time.perf_counter() - wall, time.process_time() - c0
            split = ", ".join(f"{k} {v:.2f}" for k, v in cpu.items())
            print(f"part {name}: wall {wall:.1f} s, CPU {c:.1f} s ({split})")
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
        placements._RECENT.clear()  # the full build below computes its own


def compare(tmp: Path, task: Path, repeat: int) -> None:
    """Serial and default (parallel) builds of the task, alternating: walls, their ratio,
    and whether both databases hold the same rows (``bench.dbcontent``)."""
    from bench.dbcontent import digests

    walls: dict[str, list[float]] = {"serial": [], "default": []}
    for k in range(repeat):
        for label, jobs in (("serial", 1), ("default", None)):
            db = tmp / f"{label}{k}.sqlite"
            _, wall, _ = run_once(task, db, jobs=jobs)
            walls[label].append(wall)
            print(f"run {k + 1} {label}: wall {wall:.1f} s, load {os.getloadavg()[0]:.2f}")
        same = digests(tmp / f"serial{k}.sqlite") == digests(tmp / f"default{k}.sqlite")
        print(f"run {k + 1}: same rows: {same}")
    s, d = min(walls["serial"]), min(walls["default"])
    print(f"best wall: serial {s:.1f} s, default {d:.1f} s, ratio {d / s:.2f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--segments", type=int, default=240)
    ap.add_argument("--clearance", type=float, default=0.1, help="[mm]")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--workers", type=int, default=0, help="Dask workers (0: serial)")
    ap.add_argument(
        "--jobs", type=int, default=None, help="graspdb build --jobs (default: the CLI's)"
    )
    ap.add_argument(
        "--compare", action="store_true",
        help="build serially (--jobs 1) and with the default jobs, one after the other: "
        "wall ratio, and whether the databases hold the same rows",
    )  # fmt: skip
    ap.add_argument("--per-part", action="store_true", help="first build each part alone")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        task = write(Path(tmp), args.clearance, args.segments)
        if args.per_part:
            per_part(task)
        print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        if args.compare:
            compare(Path(tmp), task, args.repeat)
            return
        for k in range(args.repeat):
            db = Path(tmp) / f"g{k}.sqlite"
            stats, wall, cpu = run_once(task, db, args.workers, args.jobs)
            print(f"\nrun {k + 1}: wall {wall:.1f} s, CPU {cpu:.1f} s (this process)")
            print(f"{'stage':34s} {'CPU s':>8s} {'share':>7s}")
            for label, path, func in STAGES:
                t = _cumulative(stats, path, func)
                print(f"{label:34s} {t:8.2f} {100 * t / max(cpu, 1e-9):6.1f} %")
            with sqlite3.connect(db) as con:
                for name, method, ex, de, n in con.execute(
                    "select name, pieces_method, pieces_excess, pieces_deficit,"
                    " (select count(*) from convex_pieces c where c.part_id = p.id)"
                    " from parts p order by name"
                ):
                    print(
                        f"{name}: {n} pieces ({method}), excess {ex * 1e3:.4f} mm, "
                        f"deficit {de * 1e3:.4f} mm"
                    )


if __name__ == "__main__":
    main()
