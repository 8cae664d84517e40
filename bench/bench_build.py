"""Offline builder benchmark: both robots' grippers side by side, per bundled part and pair.

    python -m bench.bench_build [--repeat 3]

The Panda's Franka Hand and the Gen3's Robotiq 2F-85 build the same parts (convex
pieces, placements, grasps: ``part_rows``) and pairs (``build_pair``) in one process,
the two grippers alternating build by build so that the machine's load falls on both
alike. Figures are medians of ``--repeat`` builds, in CPU seconds of this process
(``time.process_time``: what the builds cost, whatever else the machine runs) with the
wall seconds beside them; the ratio Gen3 / Panda is the figure to compare across runs.
A gripper's first build in a process also fills its caches (the 2F-85's swept finger
hulls and lowest-point tables): ``cold``. The load average is printed at the start
and the end.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from graspdb.build.builder import build_pair, build_parts
from graspdb.build.partrows import BuildParams, part_rows
from graspdb.grippers import lowest
from graspdb.grippers.gripper import load_gripper
from graspdb.parts.part import load_part
from graspdb.parts.task import load_task
from graspdb.store import Database

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("l_block", "block", "peg", "socket")
PAIRS = (("paper", "l_block", "block"), ("regrasp", "socket", "peg"))
GRIPPERS = (("panda", "panda_hand"), ("gen3", "robotiq_2f85"))


def _load() -> str:
    return "load average {:.2f} / {:.2f} / {:.2f} (1 / 5 / 15 min, 2 cores)".format(
        *os.getloadavg()
    )


def _timed(fn, *args, **kw):
    """(result, CPU seconds, wall seconds) of fn(*args, **kw)."""
    c, w = time.process_time(), time.perf_counter()
    out = fn(*args, **kw)
    return out, time.process_time() - c, time.perf_counter() - w


def _med(xs) -> float:
    return statistics.median(xs)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(_load())
    params = BuildParams()
    parts = {n: load_part(ROOT / "assets" / "parts" / f"{n}.stl") for n in PARTS}
    grippers = {}
    for robot, name in GRIPPERS:
        grippers[robot], cpu, _ = _timed(load_gripper, name)
        print(f"{robot}: gripper {name} (record from its URDF in {cpu:.2f} s CPU)")
    kernel = "compiled" if lowest._lowest is not None else "numpy (not built: setup.py)"
    print(f"the linkage's lowest-point kernel: {kernel}")
    # part builds: cold (the first in this process), then --repeat rounds, alternating
    cold = {
        (r, p): _timed(part_rows, parts[p], grippers[r], params)[1:]
        for p in PARTS
        for r in grippers
    }
    runs = {k: [] for k in cold}
    for _ in range(args.repeat):
        for p in PARTS:
            for r, g in grippers.items():
                runs[r, p].append(_timed(part_rows, parts[p], g, params))
    print("\npart builds, CPU s (wall s): pieces + placements + grasps + grasps on the table")
    print(f"{'part':9s}  {'panda':>13s}  {'gen3':>13s}  gen3/panda  grasps panda/gen3  cold gen3")
    cpu_ratio = []
    for p in PARTS:
        P, G = runs["panda", p], runs["gen3", p]
        cp, cg = _med([x[1] for x in P]), _med([x[1] for x in G])
        wp, wg = _med([x[2] for x in P]), _med([x[2] for x in G])
        cpu_ratio.append(cg / cp)
        print(
            f"{p:9s}  {cp:5.2f} ({wp:5.2f})  {cg:5.2f} ({wg:5.2f})  {cg / cp:10.2f}  "
            f"{len(P[0][0].grasp_sets[0]):6d} / {len(G[0][0].grasp_sets[0]):6d}  "
            f"{cold['gen3', p][0]:9.2f}"
        )
    # pair builds: each gripper's parts in its own database, then alternating rounds
    print("\npair builds (build_pair, force), CPU s (wall s)")
    print(f"{'pair':16s}  {'panda':>13s}  {'gen3':>13s}  gen3/panda  accepted panda/gen3")
    with tempfile.TemporaryDirectory() as tmp:
        dbs = {}
        for r, g in grippers.items():
            dbs[r] = Database(Path(tmp) / f"{r}.sqlite", create=True)
            build_parts(dbs[r], list(parts.values()), gripper=g)
        for task, a, b in PAIRS:
            rel = load_task(ROOT / "assets" / "tasks" / f"{task}.toml").relative
            pr = {r: [] for r in grippers}
            for _ in range(args.repeat):
                for r, g in grippers.items():
                    pr[r].append(_timed(build_pair, dbs[r], a, b, rel, gripper=g, force=True))
            cp, cg = _med([x[1] for x in pr["panda"]]), _med([x[1] for x in pr["gen3"]])
            wp, wg = _med([x[2] for x in pr["panda"]]), _med([x[2] for x in pr["gen3"]])
            cpu_ratio.append(cg / cp)
            print(
                f"{a + '+' + b:16s}  {cp:5.2f} ({wp:5.2f})  {cg:5.2f} ({wg:5.2f})  "
                f"{cg / cp:10.2f}  "
                f"{pr['panda'][0][0].accepted:8d} / {pr['gen3'][0][0].accepted}"
            )
        for db in dbs.values():
            db.close()
    print(f"\nlargest gen3/panda CPU ratio: {max(cpu_ratio):.2f}")
    print(_load())


if __name__ == "__main__":
    main()
