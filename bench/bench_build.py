"""Offline builder benchmark: per bundled part and pair, seconds and counts.

    python -m bench.bench_build [--repeat 3]

Times are medians of ``--repeat`` builds into fresh temporary databases; the
machine is noisy, so compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from graspdb.build import BuildParams, build_pair, build_parts, part_rows
from graspdb.gripper import panda_hand
from graspdb.parts import load_part
from graspdb.store import Database
from graspdb.task import load_task

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("l_block", "block", "peg", "socket")
PAIRS = (("paper", "l_block", "block"), ("regrasp", "socket", "peg"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    gripper, params = panda_hand(), BuildParams()
    print("part       seconds  (pieces  grasps  placements)  grasps/s  n_grasps  n_placements")
    for name in PARTS:
        part = load_part(ROOT / "assets" / "parts" / f"{name}.stl")
        runs = [part_rows(part, gripper, params) for _ in range(args.repeat)]
        sec = statistics.median(r.build_seconds for r in runs)
        t = {k: statistics.median(r.timings[k] for r in runs) for k in runs[0].timings}
        rows = runs[0]
        print(
            f"{name:9s}  {sec:6.2f}   ({t['convex_pieces']:5.2f}  {t['grasps']:5.2f}  "
            f"{t['placements']:5.2f})        {len(rows.grasp_width) / sec:8.0f}  "
            f"{len(rows.grasp_width):8d}  {len(rows.placement_margin):12d}"
        )
    print("\npair              seconds  accepted  rejected")
    with tempfile.TemporaryDirectory() as tmp:
        db = Database(Path(tmp) / "bench.sqlite", create=True)
        build_parts(db, [load_part(ROOT / "assets" / "parts" / f"{n}.stl") for n in PARTS])
        for task, a, b in PAIRS:
            rel = load_task(ROOT / "assets" / "tasks" / f"{task}.toml").relative
            secs, rep = [], None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                rep = build_pair(db, a, b, rel, force=True)
                secs.append(time.perf_counter() - t0)
            print(
                f"{a + '+' + b:16s}  {statistics.median(secs):7.2f}  {rep.accepted:8d}  "
                f"{rep.rejected:8d}"
            )
        db.close()


if __name__ == "__main__":
    main()
