"""Sequence planning benchmark: time against the number of parts N, and the disassembly
search against the random-order baseline of ASAP (Tian et al., ICRA 2024).

    python -m bench.bench_sequence [--repeat 3] [--seeds 5] [--quick]

Two families, made here in a temporary folder: plates with 2, 4, 6 and 8 pegs in a row
of blind holes (N = 3 to 9 parts) and stacks of 3 to 6 blocks. For each assembly:

- offline: the disassembly graph's build time (the parts are built first, not counted),
  its size (sub-assemblies, removals checked) and the removal checks our best-first
  search needed to reach a first sequence;
- the random baseline (ASAP's ``planner/random.py``): random permutations of the parts
  as disassembly orders, each removal checked once and remembered (a removal met again
  is free), until accepted removals join the whole assembly to a base; the same removal
  check as ours (exact sweep, gravity, grasps), the same stance, fresh caches, median
  over ``--seeds`` seeds (capped at 20,000 checks);
- online: ``planner.plan`` in process, warm (database open, robot loaded, one
  warm-up query), median over ``--repeat`` queries.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import planner
from graspdb.build.builder import build_sequence_task
from graspdb.build.sequence_build import stored_parts
from graspdb.grippers.gripper import panda_hand
from graspdb.parts.task import load_task
from graspdb.sequences.assembled import canonical_order
from graspdb.sequences.disassembly import Disassembler
from graspdb.sequences.disassembly_search import search_stance
from graspdb.sequences.standing import members
from graspdb.store import CandidateStatus, Database
from planner.query.context import Options
from planner.robot.build import task_gripper

ROOT = Path(__file__).resolve().parents[1]
RANDOM_CAP = 20000  # removal checks at most per random run

HEAD = """format = "graspdb-task/2"
[robot]
model = "panda"
[table]
height = 0.0
center = [0.5, 0.0]
size = [1.0, 1.2]
"""
SLOTS = [(0.32 + 0.1 * (k % 4), 0.26 + 0.1 * (k // 4)) for k in range(8)]  # pegs' initial xy
BLOCKS = [(0.35 + 0.15 * (k % 3), -0.3 if k < 3 else 0.3) for k in range(6)]


def _part(name, mesh, xy, assembled_z, assembled_x=0.0) -> str:
    return (
        f'[parts.{name}]\nmesh = "{mesh}"\n'
        f"initial = {{ xyz = [{xy[0]:.3f}, {xy[1]:.3f}, 0.0], rpy = [0.0, 0.0, 0.0] }}\n"
        f"assembled = {{ xyz = [{assembled_x:.4f}, 0.0, {assembled_z:.4f}], "
        "rpy = [0.0, 0.0, 0.0] }\n"
    )


def plate_task(tmp: Path, n: int) -> Path:
    from assets.parts.make_parts import PEG_PITCH, PLATE_HOLE_DEPTH, PLATE_THICKNESS, peg_plate

    peg_plate(n).export(tmp / f"peg_plate_{n}.stl")
    shutil.copy(ROOT / "assets" / "parts" / "peg.stl", tmp / "peg.stl")
    floor = PLATE_THICKNESS - PLATE_HOLE_DEPTH
    text = HEAD + _part("plate", f"peg_plate_{n}.stl", (0.45, -0.35), 0.0)
    for k in range(n):
        x = (k - (n - 1) / 2) * PEG_PITCH
        text += _part(f"peg{k + 1}", "peg.stl", SLOTS[k], floor, x)
    path = tmp / f"plate_{n}.toml"
    path.write_text(text + "[assembly]\nat = [0.5, 0.0]\n")
    return path


def stack_task(tmp: Path, n: int) -> Path:
    shutil.copy(ROOT / "assets" / "parts" / "block.stl", tmp / "block.stl")
    text = HEAD + "".join(_part(f"b{k}", "block.stl", BLOCKS[k], 0.0405 * k) for k in range(n))
    path = tmp / f"stack_{n}.toml"
    path.write_text(text + "[assembly]\nat = [0.5, 0.0]\n")
    return path


def random_orders(parts, poses, seed: int) -> tuple[int, float, bool]:
    """ASAP's random baseline (module doc): (removal checks, seconds, found)."""
    t0 = time.perf_counter()
    dis = Disassembler(parts, poses, panda_hand())
    stance = next(s for s in dis.stances() if s.status is CandidateStatus.OK)
    bases = {j for j, _ in stance.bases}
    rng = np.random.default_rng(seed)
    known: dict[tuple[int, int], bool] = {}
    checks = 0
    while checks < RANDOM_CAP:
        mask = dis.full
        for p in rng.permutation(dis.n).tolist()[:-1]:
            if (mask, p) not in known:
                known[(mask, p)] = dis.edge(stance.idx, mask, p).status is CandidateStatus.OK
                checks += 1
            if not known[(mask, p)]:
                break
            mask &= ~(1 << p)
        if _joined(known, dis.full, bases):
            return checks, time.perf_counter() - t0, True
    return checks, time.perf_counter() - t0, False


def _joined(known, full: int, bases: set[int]) -> bool:
    """Do accepted removals join the whole assembly to a one-part base?"""
    todo, seen = [full], set()
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        if m & (m - 1) == 0 and members(m)[0] in bases:
            return True
        todo += [m & ~(1 << p) for (mm, p), ok in known.items() if ok and mm == m]
    return False


def ours(parts, poses) -> tuple[int, float]:
    """Our best-first search on the same stance: (checks, seconds) to the first sequence."""
    t0 = time.perf_counter()
    dis = Disassembler(parts, poses, panda_hand())
    stance = next(s for s in dis.stances() if s.status is CandidateStatus.OK)
    stats: dict = {}
    search_stance(dis, stance, stats)
    first = stats["first_sequence"] or {}
    return first.get("checks", -1), first.get("seconds", 0.0) + (
        time.perf_counter() - t0 - stats["seconds"]
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="plates 2, 4 and stacks 3, 4 only")
    args = ap.parse_args(argv)
    plates, stacks = ((2, 4), (3, 4)) if args.quick else ((2, 4, 6, 8), (3, 4, 5, 6))
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        db = Database(tmp / "seq.sqlite", create=True)
        cases = [(f"plate, {n} pegs", plate_task(tmp, n)) for n in plates]
        cases += [(f"stack of {n}", stack_task(tmp, n)) for n in stacks]
        print(
            "assembly         N  build s  nodes  removals  | to 1st sequence: ours checks   s"
            "   | random checks    s  (found)  | plan s (median, min)  status"
        )
        warm = False
        for label, path in cases:
            task = load_task(path)
            hand = task_gripper(task)  # the task's robot's gripper (its data names it)
            rep = build_sequence_task(db, task, gripper=hand)  # parts first; then the graph alone
            rep = build_sequence_task(db, task, gripper=hand, force=True)
            parts, poses = stored_parts(db, task)
            order = canonical_order([p.record.geometry_sha256 for p in parts], poses)
            parts, poses = [parts[i] for i in order], [poses[i] for i in order]
            c_ours, s_ours = ours(parts, poses)
            rnd = [random_orders(parts, poses, seed) for seed in range(args.seeds)]
            c_rnd = statistics.median(r[0] for r in rnd)
            s_rnd = statistics.median(r[1] for r in rnd)
            found = sum(r[2] for r in rnd)
            if not warm:
                planner.plan(db, task, Options(seed=0))
                warm = True
            secs, doc = [], None
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                doc = planner.plan(db, task, Options(seed=0)).document
                secs.append(time.perf_counter() - t0)
            d = rep.disassembly
            print(
                f"{label:15s} {len(parts):2d}  {d.seconds:6.2f}  {d.nodes:5d}  {d.edges:8d}  |"
                f"          {c_ours:6d} {s_ours:6.2f}  | {c_rnd:10.0f} {s_rnd:6.2f}  "
                f"({found}/{len(rnd)})  | {statistics.median(secs):6.2f} {min(secs):6.2f}  "
                f"{doc['status']}",
                flush=True,
            )
        db.close()


if __name__ == "__main__":
    main()
