"""Distributed build benchmark: a seeded catalogue of 40 parts and 20 pairs, built
serially, on a local cluster of 1 and 2 workers, and on a ``dask scheduler`` with 1 and
2 ``dask worker`` processes (started here on 127.0.0.1 before the build is timed, as a
running cluster is, and stopped at the end).

    python -m bench.bench_distributed [--repeat 1] [--seed 0] [--keep DIR]

The corpus (manifold3d, like assets/parts/make_parts.py; random dimensions from
``--seed``): 8 boxes, 8 L-blocks, 8 cylinders, 8 sockets with square through-holes and
8 square pegs; pairs: each peg in its socket (1.5 mm clearance per side), standing on
the table through the hole (gravity: a peg above the table would fall through), 4 boxes
in an L's corner, 4 cylinders standing on a box and 4 on an L's horizontal leg, 0.5 mm
above what holds them. Reported per configuration: wall time of the whole catalogue
(median of ``--repeat``), parts/s (40 parts / wall time, the pairs included), the
ratio to one worker, on a cluster the compute span (the first task's start to the
last one's end: the rate without the fixed costs) and its ratio, and whether the
database holds exactly the serial build's rows (ids and build_seconds aside:
bench/dbcontent.py). Nothing is asserted; the machine is
shared, so the load average is printed with each run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import manifold3d as m3d
import numpy as np
import trimesh

from bench.dbcontent import digests

ROOT = Path(__file__).resolve().parents[1]
DASK = Path(sys.executable).parent / "dask"
GAP = 0.0005  # [m] between assembled parts
CLEARANCE = 0.0015  # [m] per side, peg in socket


def _box(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def _write(man: m3d.Manifold, path: Path) -> None:
    out = man.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    mesh.merge_vertices()
    assert mesh.is_watertight and mesh.volume > 0, path
    mesh.export(path)


def make_corpus(folder: Path, seed: int = 0) -> Path:
    """Write 40 meshes and a graspdb-pairs/1 file into ``folder``; returns the file."""
    parts, pairs = corpus_items(np.random.default_rng(seed))
    return write_catalogue(folder, parts, pairs)


def corpus_items(
    rng: np.random.Generator, prefix: str = ""
) -> tuple[dict[str, m3d.Manifold], list[tuple[str, str, list[float]]]]:
    """40 solids by name (``prefix`` before each) and 20 pairs (a, b, b's offset [m])."""
    u = rng.uniform
    parts: dict[str, m3d.Manifold] = {}
    pairs: list[tuple[str, str, list[float]]] = []
    ls = []
    for i in range(8):  # L-blocks: length, width, leg thickness, height
        L, W, t, H = u(0.07, 0.09), u(0.03, 0.045), u(0.015, 0.022), u(0.05, 0.085)
        parts[f"ell{i}"] = _box([-L / 2, -W / 2, 0], [L / 2, W / 2, t]) + _box(
            [-L / 2, -W / 2, 0], [-L / 2 + t, W / 2, H]
        )
        ls.append((L, W, t, H))
    boxes = []
    for i in range(8):
        if i < 4:  # fits in ell{i}'s corner
            L, W, t, _ = ls[i]
            bx = u(0.025, L - t - 2 * GAP - 0.004)
        else:
            bx = u(0.03, 0.06)
        by, bz = u(0.025, 0.05), u(0.02, 0.05)
        parts[f"box{i}"] = _box([-bx / 2, -by / 2, 0], [bx / 2, by / 2, bz])
        boxes.append((bx, by, bz))
    for i in range(8):
        r, h = u(0.012, 0.022), u(0.03, 0.07)
        if i >= 4:  # stands on ell{i}'s horizontal leg
            L, _, t, _ = ls[i]
            r = min(r, (L - t) / 2 - 0.002)
        parts[f"cyl{i}"] = m3d.Manifold.cylinder(h, r, r, 48)
    for i in range(8):
        s, length = u(0.014, 0.024), u(0.07, 0.11)
        outer, height = u(s + 0.03, s + 0.045), u(0.03, 0.05)
        hole = s + 2 * CLEARANCE
        parts[f"peg{i}"] = _box([-s / 2, -s / 2, 0], [s / 2, s / 2, length])
        parts[f"socket{i}"] = _box([-outer / 2, -outer / 2, 0], [outer / 2, outer / 2, height]) - (
            _box([-hole / 2, -hole / 2, -0.01], [hole / 2, hole / 2, height + 0.01])
        )
        pairs.append((f"socket{i}", f"peg{i}", [0.0, 0.0, 0.0]))  # both on the table
    for i in range(4):
        L, _, t, _ = ls[i]
        pairs.append((f"ell{i}", f"box{i}", [-L / 2 + t + GAP + boxes[i][0] / 2, 0.0, t + GAP]))
        pairs.append((f"box{i + 4}", f"cyl{i}", [0.0, 0.0, boxes[i + 4][2] + GAP]))
        L, _, t, _ = ls[i + 4]
        pairs.append((f"ell{i + 4}", f"cyl{i + 4}", [(t + GAP) / 2 + 0.001, 0.0, t + GAP]))
    named = {prefix + k: v for k, v in parts.items()}
    return named, [(prefix + a, prefix + b, xyz) for a, b, xyz in pairs]


def write_catalogue(
    folder: Path, parts: dict[str, m3d.Manifold], pairs: list[tuple[str, str, list[float]]]
) -> Path:
    """Write the solids as STL and a graspdb-pairs/1 file naming them into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = ['format = "graspdb-pairs/1"', "", "[parts]"]
    for name, man in parts.items():
        _write(man, folder / f"{name}.stl")
        lines.append(f'{name} = "{name}.stl"')
    for a, b, xyz in pairs:
        lines += ["", "[[pairs]]", f'a = "{a}"', f'b = "{b}"']
        lines.append(
            f"relative = {{ xyz = {json.dumps([round(v, 6) for v in xyz])}, rpy = [0, 0, 0] }}"
        )
    path = folder / "pairs.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@contextlib.contextmanager
def scheduler_with_workers(tmp: Path, n: int):
    """A ``dask scheduler`` and ``n`` ``dask worker`` processes on loopback; its address."""
    from graspdb.build.fanout import worker_environ

    # the workers get the environment `graspdb build --workers` gives (docs/cluster-builds.md)
    env = dict(
        os.environ,
        PYTHONPATH=str(ROOT),
        DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON=repr(worker_environ()),
    )
    file = tmp / "scheduler.json"
    procs = []
    loopback = ["--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    try:
        procs.append(
            subprocess.Popen(
                [str(DASK), "scheduler", "--port", "0", "--preload", "graspdb.build.fanout",
                *loopback,
                 "--scheduler-file", str(file)],
                cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
        )  # fmt: skip
        t_end = time.monotonic() + 120
        while not (file.exists() and file.read_text().strip().endswith("}")):
            if time.monotonic() > t_end:
                raise RuntimeError("the Dask scheduler did not start")
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        for _ in range(n):
            procs.append(
                subprocess.Popen(
                    # as docs/cluster-builds.md starts them: one thread, the builder preloaded
                    [str(DASK), "worker", address, "--nthreads", "1", "--preload",
                     "graspdb.build.fanout", *loopback],
                    cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )
            )  # fmt: skip
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(n, timeout=240)
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()


def run_build(
    cat: Path, db: Path, workers=None, scheduler=None
) -> tuple[float, float, float, float | None]:
    """(wall seconds of the whole build, of it waiting for a local cluster to start, the
    sum of the items' own compute seconds (more than the serial sum: the items competed
    for the cores), and, on a cluster, the compute span: from the first task's start to
    the last one's end on the workers, the build's rate without its fixed costs)."""
    from graspdb.build.builder import build
    from graspdb.build.catalogue import load_catalogue
    from graspdb.build.localpool import open_executor
    from graspdb.store import Database

    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)
    t0 = time.perf_counter()
    catalogue = load_catalogue(cat)
    span = None
    with open_executor(workers, scheduler) as ex, Database(db, create=True) as database:
        waited = [0.0]
        if hasattr(ex, "client"):
            # A local cluster starts in the background from __enter__: measured, how long
            # the build then waits for it (a fixed cost, not a rate); and the tasks' times.
            start = ex._start

            def timed_start() -> None:
                t = time.perf_counter()
                start()
                waited[0] += time.perf_counter() - t
                if not waited[1:]:
                    waited.append(time.time())
                    ex.client.get_task_stream()  # starts recording

            ex._start = timed_start
        summary = build(database, catalogue.parts, catalogue.pairs, executor=ex)
        if hasattr(ex, "client") and ex.client is not None:
            computed = [
                (x["start"], x["stop"])
                for task in ex.client.get_task_stream(start=waited[1] - 60)
                for x in task["startstops"]
                if x["action"] == "compute"
            ]
            span = max(b for _, b in computed) - min(a for a, _ in computed)
        t_start = waited[0]
    work = sum(r.seconds for r in summary.reports)
    return time.perf_counter() - t0, t_start, work, span


def machine_check(cat: Path) -> float:
    """How much two processes gain over one on this machine right now: the same part
    built by one process, then by two at once; 2 x t(one) / t(two), 2.0 at best."""
    mesh = next(cat.parent.glob("socket*.stl"))
    code = (
        "from graspdb.build.partrows import BuildParams, part_rows; from graspdb.grippers.gripper "
        "import "
        f"panda_hand; from graspdb.parts.part import load_part; p = load_part({str(mesh)!r}); "
        "g = panda_hand(); import time; t = time.perf_counter(); "
        "[part_rows(p, g, BuildParams()) for _ in range(3)]; print(time.perf_counter() - t)"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")

    def timed(n: int) -> float:
        procs = [
            subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE)
            for _ in range(n)
        ]
        return max(float(p.communicate()[0]) for p in procs)

    one = timed(1)
    return 2 * one / timed(2)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--keep", type=Path, default=None, help="keep the corpus and databases here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = args.keep or Path(tmp_name)
        tmp.mkdir(parents=True, exist_ok=True)
        cat = make_corpus(tmp / "corpus", args.seed)
        n_parts = sum(1 for _ in (tmp / "corpus").glob("*.stl"))
        print(f"corpus: {n_parts} parts, 20 pairs (seed {args.seed}); {os.cpu_count()} cores")
        print(
            f"machine check: 2 processes do {machine_check(cat):.2f}x the work of 1 right now "
            "(other load on the machine lowers this)",
            flush=True,
        )
        configs = [
            ("serial (no flag)", dict()),
            ("--workers 1", dict(workers=1)),
            ("--workers 2", dict(workers=2)),
            ("--scheduler, 1 worker", dict(scheduler=1)),
            ("--scheduler, 2 workers", dict(scheduler=2)),
        ]
        ref = tmp / "serial.sqlite"
        runs: dict[str, list[tuple]] = {c[0]: [] for c in configs}
        # Configurations interleaved, so that the machine's load falls on all of them.
        for _ in range(args.repeat):
            for label, kw in configs:
                db = ref if not kw else tmp / f"{next(iter(kw))}-{next(iter(kw.values()))}.sqlite"
                load = os.getloadavg()[0]
                if "scheduler" in kw:
                    with scheduler_with_workers(tmp, kw["scheduler"]) as address:
                        wall, start, work, span = run_build(cat, db, scheduler=address)
                else:
                    wall, start, work, span = run_build(cat, db, **kw)
                same = not kw or digests(db) == digests(ref)
                runs[label].append((wall, start, work, same, span))
                print(
                    f"  {label}: {wall:6.1f} s, items' own time {work:6.1f} s"
                    + ("" if span is None else f", compute span {span:5.1f} s")
                    + f" (load average before: {load:.1f})",
                    flush=True,
                )
        med = statistics.median
        results = {
            label: (
                med(r[0] for r in rs),
                min(r[0] for r in rs),
                med(r[1] for r in rs),
                med(r[2] for r in rs),
                all(r[3] for r in rs),
                None if rs[0][4] is None else med(r[4] for r in rs),
            )
            for label, rs in runs.items()
        }
        one, one_best = results["--workers 1"][:2]
        one_span = results["--workers 1"][5]
        print(
            "\nmedians (and best) of the runs; parts/s = 40 parts / wall time, pairs included;"
            "\ncompute s: first task's start to last task's end (no start-up, loading or "
            "planning)\n"
            "configuration             wall s (best)  start s  items' s  parts/s  "
            "vs 1 worker (best)  compute s  vs 1 worker  rows"
        )
        for label, (wall, best, start, work, same, span) in results.items():
            rows = "reference" if label.startswith("serial") else ("same" if same else "DIFFER")
            sp = (
                "        -            -"
                if span is None
                else f"{span:9.1f}  {one_span / span:10.2f}x"
            )
            print(
                f"{label:24s}  {wall:6.1f} ({best:5.1f})  {start:7.1f}  {work:8.1f}  "
                f"{n_parts / wall:7.2f}  {one / wall:10.2f}x ({one_best / best:4.2f}x)  {sp}  "
                f"{rows}"
            )
        s1, s2 = results["--scheduler, 1 worker"], results["--scheduler, 2 workers"]
        print(
            f"\non a running scheduler (no cluster start): 2 workers are {s1[0] / s2[0]:.2f}x "
            f"1 worker for the whole build, {s1[5] / s2[5]:.2f}x while computing"
        )


if __name__ == "__main__":
    main()
