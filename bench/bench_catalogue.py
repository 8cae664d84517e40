"""Catalogue size (issue 25, item 5): a generated database of 1,000 parts and 500 pairs.

    python -m bench.bench_catalogue [--batches 25] [--queries 200] [--workers 2]
                                    [--time-limit 20] [--seed 0] [--keep DIR]

The catalogue is ``--batches`` copies of bench_distributed's corpus, each from its own
seed (40 parts: boxes, L-blocks, cylinders, sockets, pegs; 20 pairs), so 25 batches give
1,000 parts and 500 pairs. It is built by ``graspdb build --pairs FILE --workers N``
(Dask, as a user builds one; timed as a whole process) into a copy of the test database
tests/data/demo.sqlite, the "4-part database", so that both hold the paper task's parts
as the same rows. Reported:

- the build's wall time and parts/s, with the machine's load before and after;
- the database's size, and per catalogue part (the growth over the 4-part file);
- the paper task (assets/tasks/paper.toml) planned warm in both databases, interleaved
  in one process (medians of ``--repeat``), and their ratio (target: within 1.1x);
- ``--queries`` random queries against the catalogue: a random pair of it with each
  part in a random stored stable placement at a random yaw and spot in reach
  (assets.random_tasks.random_variants), planned warm with ``--time-limit`` [s]; the
  latency percentiles of all of them and of the found ones, found / infeasible /
  stopped (a time-out: not a proof, ``search.complete`` false), and every found plan
  checked by check-plan --require-timed (the invalid ones counted and named).

Nothing is asserted (tests/test_bench_catalogue.py runs one small batch); the machine
is shared, so its load is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import planner
from assets.random_tasks import random_variants, toml_text
from bench.bench_distributed import corpus_items, write_catalogue
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner import Options

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "assets" / "tasks" / "paper.toml"
SMALL_DB = ROOT / "tests" / "data" / "demo.sqlite"
CHECKER = ROOT.parent / "shared" / "tools" / "check-plan"
# the queries' robot and table: the paper task's
PAPER_SETUP = {
    "format": "graspdb-task/1",
    "robot": {"model": "panda", "base": {"xyz": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}},
    "table": {"height": 0.0, "center": [0.5, 0.0], "size": [1.0, 1.2]},
}


def make_catalogue(folder: Path, batches: int, seed: int) -> tuple[Path, list[tuple]]:
    """Write ``batches`` x 40 meshes and one pairs file into ``folder``: (file, pairs)."""
    parts: dict = {}
    pairs: list[tuple] = []
    for k in range(batches):
        p, q = corpus_items(np.random.default_rng([seed, k]), prefix=f"c{k:03d}_")
        parts.update(p)
        pairs += q
    return write_catalogue(folder, parts, pairs), pairs


def _load() -> str:
    return "load {:.1f}/{:.1f}/{:.1f}".format(*os.getloadavg())


def _size(db: Path) -> int:
    """The database's bytes with its write-ahead log folded in."""
    with Database(db) as d, d.engine.connect() as c:
        c.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    return db.stat().st_size


def build_catalogue(pairs_file: Path, db: Path, workers: int) -> tuple[float, str]:
    """``graspdb build --pairs`` as a process: its wall seconds and, where the builder
    refused some items (the others are stored, exit 1), its one-line error; raises on
    anything else."""
    cmd = [sys.executable, "-m", "cli", "build", "--pairs", str(pairs_file), "--db", str(db)]
    cmd += ["--workers", str(workers)] if workers else []
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    err = done.stderr.strip().splitlines()[-1:] or [""]
    if done.returncode != 0 and "items failed" not in err[0]:
        raise RuntimeError(f"the catalogue build failed: {done.stderr.strip()[-400:]}")
    return wall, err[0] if done.returncode else ""


def stored_pairs(db_path: Path, pairs: list[tuple]) -> list[tuple]:
    """The catalogue pairs the database holds (the builder may refuse some)."""
    with Database(db_path) as db, db.engine.connect() as c:
        rows = c.exec_driver_sql(
            "SELECT a.name, b.name FROM assemblies JOIN parts a ON a.id = part_a_id "
            "JOIN parts b ON b.id = part_b_id"
        ).fetchall()
    held = {(a, b) for a, b in rows}
    return [p for p in pairs if (p[0], p[1]) in held]


def paper_ratio(small: Path, big: Path, repeat: int) -> tuple[float, float]:
    """Median warm seconds of the paper task in the small and the big database,
    interleaved in this process (a warm-up plan in each first)."""
    task = load_task(PAPER)
    times: dict[Path, list[float]] = {small: [], big: []}
    with Database(small) as ds, Database(big) as dbig:
        dbs = {small: ds, big: dbig}
        for _ in range(repeat + 1):
            for path, db in dbs.items():
                t0 = time.perf_counter()
                res = planner.plan(db, task, Options(seed=0))
                times[path].append(time.perf_counter() - t0)
                if res.status != "found":
                    raise RuntimeError(f"the paper task was not planned in {path.name}")
    return statistics.median(times[small][1:]), statistics.median(times[big][1:])


def check(doc: dict, folder: Path, name: str) -> bool | None:
    """check-plan --require-timed on a plan (None: no checker beside the repository)."""
    if not CHECKER.exists():
        return None
    path = folder / f"{name}.json"
    path.write_text(json.dumps(doc))
    done = subprocess.run([str(CHECKER), str(path), "--require-timed"], capture_output=True)
    return done.returncode == 0


def queries(db_path: Path, folder: Path, pairs, n: int, seed: int, limit: float) -> dict:
    """``n`` random queries against the catalogue; latencies [s] and outcomes."""
    rng = np.random.default_rng(seed)
    out: dict = {"seconds": [], "found_s": [], "found": 0, "infeasible": 0, "stopped": 0}
    out["invalid"], out["unchecked"] = [], 0
    with Database(db_path) as db:
        for i in range(n):
            a, b, xyz = pairs[int(rng.integers(len(pairs)))]
            base = dict(PAPER_SETUP)
            base["parts"] = {"A": {"mesh": f"{a}.stl"}, "B": {"mesh": f"{b}.stl"}}
            base["assembly"] = {"relative": {"xyz": list(xyz), "rpy": [0.0, 0.0, 0.0]}}
            (task,) = random_variants(db, base, folder, 1, rng, f"{a}+{b}")
            path = folder / f"q{i:03d}.toml"
            path.write_text(toml_text(task))
            t0 = time.perf_counter()
            res = planner.plan(db, load_task(path), Options(seed=i, time_limit=limit))
            dt = time.perf_counter() - t0
            out["seconds"].append(dt)
            if res.status == "found":
                out["found"] += 1
                out["found_s"].append(dt)
                ok = check(res.document, folder, f"q{i:03d}")
                if ok is None:
                    out["unchecked"] += 1
                elif not ok:
                    out["invalid"].append(f"q{i:03d} ({a}+{b})")
            elif res.complete:
                out["infeasible"] += 1
            else:
                out["stopped"] += 1
    return out


def _pct(xs: list[float]) -> str:
    if not xs:
        return "-"
    p = np.percentile(xs, [50, 90, 95, 99])
    return "p50 {:.2f}  p90 {:.2f}  p95 {:.2f}  p99 {:.2f} s".format(*p)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=25, help="40 parts and 20 pairs each")
    ap.add_argument("--queries", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=20.0, help="[s] per random query")
    ap.add_argument("--repeat", type=int, default=7, help="paper task plans in each database")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the corpus and databases")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = args.keep or Path(tmp_name)
        tmp.mkdir(parents=True, exist_ok=True)
        corpus = tmp / "corpus"
        pairs_file, pairs = make_catalogue(corpus, args.batches, args.seed)
        n_parts = 40 * args.batches
        small, big = tmp / "small.sqlite", tmp / "catalogue.sqlite"
        for db in (small, big):
            shutil.copy(SMALL_DB, db)
        print(f"catalogue: {n_parts} parts, {len(pairs)} pairs; {os.cpu_count()} cores")
        print(f"  build with --workers {args.workers} ({_load()} before)", flush=True)
        wall, refused = build_catalogue(pairs_file, big, args.workers)
        print(f"  built in {wall:.1f} s: {n_parts / wall:.2f} parts/s ({_load()} after)")
        stored = stored_pairs(big, pairs)
        print(
            f"  pairs stored: {len(stored)} of {len(pairs)}" + (f" ({refused})" if refused else "")
        )
        s_small, s_big = _size(small), _size(big)
        print(
            f"  database {s_big / 2**20:.1f} MiB; per catalogue part "
            f"{(s_big - s_small) / n_parts / 1024:.1f} KiB (the 4-part file: "
            f"{s_small / 2**20:.1f} MiB)"
        )
        t_small, t_big = paper_ratio(small, big, args.repeat)
        print(
            f"paper task warm (medians of {args.repeat}, interleaved, {_load()}): 4-part "
            f"database {t_small:.3f} s, catalogue {t_big:.3f} s: {t_big / t_small:.3f}x "
            "(target <= 1.1x)",
            flush=True,
        )
        q = queries(big, corpus, stored, args.queries, args.seed, args.time_limit)
        print(
            f"{args.queries} random queries (time limit {args.time_limit:g} s, {_load()} "
            f"after): found {q['found']}, infeasible {q['infeasible']}, stopped "
            f"{q['stopped']} (a time-out is not a proof)"
        )
        print(f"  all:   {_pct(q['seconds'])}")
        print(f"  found: {_pct(q['found_s'])}")
        checked = q["found"] - q["unchecked"]
        print(
            f"  check-plan --require-timed: {checked - len(q['invalid'])} of {checked} valid"
            + (f"; INVALID: {', '.join(q['invalid'])}" if q["invalid"] else "")
            + (f"; {q['unchecked']} not checked (no checker)" if q["unchecked"] else "")
        )
        return 1 if q["invalid"] else 0


if __name__ == "__main__":
    sys.exit(main())
