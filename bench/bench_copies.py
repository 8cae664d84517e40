"""Identical parts benchmark: random families of assemblies of copies of one mesh.

    python -m bench.bench_copies [--seed 0] [--rounds 4] [--out DIR]

Each round makes four tasks (meshes generated with ``tests/copykit.py``, random sizes a
Franka Hand can grasp, random yaws at random reachable spots, none overlapping):

- ``ell``: two copies of an L-block, the upper on the lower's foot (graspdb-task/1);
- ``boxes``: 2 to 4 copies of a box stacked 0.5 mm apart (graspdb-task/2);
- ``pegs``: a plate with a 2 x 2 grid of blind holes and four copies of its peg;
- ``table``: a table top resting on four copies of its leg.

Every task is built (``build_tasks``, default parameters, one database for all) and
planned (seed 0); every plan found is checked with check-plan --require-timed. Prints
one JSON line per task, then the rates and the median times per family.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import planner
from graspdb.build.builder import build_tasks
from graspdb.errors import GraspdbError
from graspdb.grippers.gripper import panda_hand
from graspdb.parts.task import load_task
from graspdb.store import Database
from planner.query.context import Options
from tests import copykit as kit
from tests.conftest import CHECK_PLAN

GAP = 0.0005  # [m] between stacked parts, and per side around a peg


class Family:
    """Random tasks of copies; ``rng`` draws everything, so a seed gives the same tasks."""

    def __init__(self, rng: random.Random, out: Path):
        self.rng, self.out = rng, out

    def spots(self, n: int, side: int | None = None, r: float = 0.075) -> list:
        """n (xyz, yaw) on the table at least ``r`` [m] apart, |y| in 0.2..0.36 m (on
        ``side``'s half if given), x in 0.34..0.6 m: in the Panda's reach."""
        got: list = []
        u = self.rng.uniform
        while len(got) < n:
            x, y = u(0.34, 0.6), (side or self.rng.choice([-1, 1])) * u(0.2, 0.36)
            if all(math.hypot(x - a, y - b) > r for (a, b, _), _ in got):
                got.append(((x, y, 0.0), u(-math.pi, math.pi)))
        return got

    def base_spot(self) -> tuple:
        u = self.rng.uniform
        return (u(0.4, 0.55), -u(0.25, 0.33), 0.0), u(-0.5, 0.5)

    def ell(self, k: int) -> Path:
        u = self.rng.uniform
        d = dict(length=u(0.06, 0.08), width=u(0.03, 0.045), foot=u(0.015, 0.022))
        d.update(post=u(0.015, 0.022), height=u(0.045, 0.07))
        mesh = kit.l_block(self.out / f"ell{k}.stl", **d)
        rel = (d["post"] + GAP, 0.0, d["foot"] + GAP)
        path = self.out / f"ell{k}.toml"
        return kit.task_1(path, mesh, ["lower", "upper"], self.spots(2), rel)

    def boxes(self, k: int) -> Path:
        u = self.rng.uniform
        n = self.rng.randint(2, 4)
        size = (u(0.03, 0.06), u(0.025, 0.05), u(0.02, 0.035))
        mesh = kit.bar(self.out / f"box{k}.stl", size)
        at = self.spots(n)
        parts = [(f"b{i}", mesh, at[i], (0.0, 0.0, i * (size[2] + GAP))) for i in range(n)]
        return kit.task_2(self.out / f"boxes{k}.toml", parts)

    def pegs(self, k: int) -> Path:
        u = self.rng.uniform
        peg = u(0.012, 0.02)
        px, py = peg + u(0.03, 0.04), peg + u(0.012, 0.02)
        holes = [(sx * px / 2, sy * py / 2) for sy in (-1, 1) for sx in (-1, 1)]
        size = (px + peg + 0.03, min(py + peg + 0.016, 0.07), 0.016)
        plate = kit.grid_plate(self.out / f"plate{k}.stl", holes, size, peg / 2 + GAP, 0.011)
        mesh = kit.bar(self.out / f"peg{k}.stl", (peg, peg, u(0.045, 0.06)))
        at = self.spots(4, side=1)
        parts = [("plate", plate, self.base_spot(), (0.0, 0.0, 0.0))]
        parts += [(f"peg{i}", mesh, at[i], (x, y, 0.005)) for i, (x, y) in enumerate(holes)]
        return kit.task_2(self.out / f"pegs{k}.toml", parts)

    def table(self, k: int) -> Path:
        u = self.rng.uniform
        leg, h = u(0.01, 0.016), u(0.04, 0.06)
        top = (u(0.12, 0.16), u(0.055, 0.068), u(0.022, 0.03))
        lx = top[0] / 2 - leg / 2 - u(0.0, 0.01)
        ly = top[1] / 2 - leg / 2 - u(0.002, 0.008)
        tm = kit.bar(self.out / f"top{k}.stl", top)
        lm = kit.bar(self.out / f"leg{k}.stl", (leg, leg, h))
        at = self.spots(4, side=1)
        legs = [(sx * lx, sy * ly) for sy in (-1, 1) for sx in (-1, 1)]
        parts = [("top", tm, self.base_spot(), (0.0, 0.0, h + GAP))]
        parts += [(f"leg{i}", lm, at[i], (x, y, 0.0)) for i, (x, y) in enumerate(legs)]
        return kit.task_2(self.out / f"table{k}.toml", parts)


def run_task(db: Database, path: Path) -> dict:
    """Build, plan and check one task; a row of what happened."""
    row: dict = dict(task=path.stem)
    t = time.perf_counter()
    try:
        build_tasks(db, [load_task(path)], gripper=panda_hand())
    except GraspdbError as exc:
        return dict(row, result="refused", why=str(exc)[:300])
    row["build_s"] = round(time.perf_counter() - t, 2)
    task = load_task(path)
    t = time.perf_counter()
    try:
        plan = planner.plan(db, task, Options(seed=0)).document
    except GraspdbError as exc:
        return dict(row, result="error", why=str(exc)[:300])
    row["plan_s"] = round(time.perf_counter() - t, 2)
    row["result"] = plan["status"]
    if plan["status"] != "found":
        return dict(row, why=json.dumps(plan["search"].get("causes"))[:300])
    out = path.with_suffix(".json")
    out.write_text(json.dumps(plan))
    res = subprocess.run([str(CHECK_PLAN), str(out), "--require-timed"], capture_output=True)
    row["valid"] = res.returncode == 0
    return row


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_copies-"))
    out.mkdir(parents=True, exist_ok=True)
    fam = Family(random.Random(args.seed), out)
    rows = []
    with Database(out / "copies.sqlite", create=True) as db:
        for k in range(args.rounds):
            for make in (fam.ell, fam.boxes, fam.pegs, fam.table):
                rows.append(run_task(db, make(k)))
                print(json.dumps(rows[-1]), flush=True)
    found = [r for r in rows if r["result"] == "found"]
    valid = sum(r.get("valid", False) for r in found)
    print(f"copies: {len(found)}/{len(rows)} found, {valid}/{len(found)} valid by check-plan")
    for name in ("ell", "boxes", "pegs", "table"):
        fr = [r for r in rows if r["task"].rstrip("0123456789") == name]
        ok = [r for r in fr if r["result"] == "found" and r.get("valid")]
        med = {
            k: statistics.median([r[k] for r in fr if k in r] or [math.nan])
            for k in ("build_s", "plan_s")
        }
        print(
            f"  {name:6s} {len(ok)}/{len(fr)} found and valid; median build "
            f"{med['build_s']:.1f} s, plan {med['plan_s']:.2f} s"
        )
    for r in rows:
        if r["result"] != "found" or not r.get("valid"):
            print(f"  not found or invalid: {r['task']}: {r['result']}: {r.get('why', '')}")


if __name__ == "__main__":
    main()
