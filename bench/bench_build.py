"""Offline builder benchmark: per gripper, per bundled part and pair, seconds and counts.

    python -m bench.bench_build [--repeat 3]

For each robot's gripper (the Panda's Franka Hand, the Gen3's Robotiq 2F-85): each part
built whole (convex pieces, placements, grasps), and the pairs. Times are medians of
``--repeat`` builds; the 2F-85's first build in a process also fills its cache of swept
finger hulls (``cold``). The machine is noisy, so compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from graspdb.build.builder import build_pair, build_parts
from graspdb.build.partrows import BuildParams, part_rows
from graspdb.grippers.gripper import load_gripper
from graspdb.parts.part import load_part
from graspdb.parts.task import load_task
from graspdb.store import Database

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("l_block", "block", "peg", "socket")
PAIRS = (("paper", "l_block", "block"), ("regrasp", "socket", "peg"))


GRIPPERS = (("panda", "panda_hand"), ("gen3_robotiq_2f85", "robotiq_2f85"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    params = BuildParams()
    parts = {n: load_part(ROOT / "assets" / "parts" / f"{n}.stl") for n in PARTS}
    for robot, name in GRIPPERS:
        t0 = time.perf_counter()
        gripper = load_gripper(name)
        print(
            f"\n{robot}: gripper {name} (record from its URDF in {time.perf_counter() - t0:.2f} s)"
        )
        print(
            "part       seconds  (pieces  grasps  on table)  cold s  grasps/s  n_grasps  "
            "n_placements"
        )
        for pname, part in parts.items():
            t0 = time.perf_counter()
            part_rows(part, gripper, params)  # cold: the first in this process
            cold = time.perf_counter() - t0
            runs = [part_rows(part, gripper, params) for _ in range(args.repeat)]
            sec = statistics.median(r.build_seconds for r in runs)
            t = {k: statistics.median(r.timings[k] for r in runs) for k in runs[0].timings}
            n = len(runs[0].grasp_sets[0])
            print(
                f"{pname:9s}  {sec:6.2f}   ({t['convex_pieces']:5.2f}  {t['grasps']:5.2f}  "
                f"{t['grasps_on_table']:5.2f})    {cold:6.2f}  {n / sec:8.0f}  {n:8d}  "
                f"{len(runs[0].placement_margin):12d}"
            )
        print("pair              seconds  accepted  rejected")
        with tempfile.TemporaryDirectory() as tmp:
            db = Database(Path(tmp) / "bench.sqlite", create=True)
            build_parts(db, list(parts.values()), gripper=gripper)
            for task, a, b in PAIRS:
                rel = load_task(ROOT / "assets" / "tasks" / f"{task}.toml").relative
                secs, rep = [], None
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    rep = build_pair(db, a, b, rel, gripper=gripper, force=True)
                    secs.append(time.perf_counter() - t0)
                print(
                    f"{a + '+' + b:16s}  {statistics.median(secs):7.2f}  {rep.accepted:8d}  "
                    f"{rep.rejected:8d}"
                )
            db.close()


if __name__ == "__main__":
    main()
