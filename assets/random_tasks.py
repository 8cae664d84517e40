"""Randomised tasks: each bundled pair in random stable initial poses, at a random spot.

    python -m assets.random_tasks OUTDIR [--seed 1] [--per-pair 20]

For a bundled task (its parts, relative pose, table and robot), each random task puts
each part in one of its stable placements (as stored in the database: any placement,
uniformly), at a random yaw and a random xy within the arm's comfortable reach (an
annulus around the robot's base, on the table), the two parts apart, and the assembly
at a random spot within reach too. Deterministic for a seed. The bench
(``bench/bench_random.py``) and the tests (``tests/test_random_tasks.py``) plan them.
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path

import numpy as np

from graspdb.parts.task import pose_spec
from graspdb.store import Database, get_part, part_by_geometry, read_placements
from graspdb.transforms import rot_z, translation

TASKS = Path(__file__).parent / "tasks"
PAIRS = ("paper", "regrasp", "cup", "wall", "slider", "cereal")  # bundled two-part tasks
REACH = (0.35, 0.62)  # [m] radii of the annulus, around the robot base, parts are put in
SPREAD = math.radians(70)  # [rad] half the angle of that annulus either side of +x
SEPARATION = 0.03  # [m] between the parts' footprints (and the assembly's)


def _footprint_radius(vertices: np.ndarray, T: np.ndarray) -> float:
    v = vertices @ T[:3, :3].T
    return float(np.linalg.norm(v[:, :2] - v[:, :2].mean(axis=0), axis=1).max())


def _spot(rng: np.random.Generator) -> np.ndarray:
    r = rng.uniform(*REACH)
    a = rng.uniform(-SPREAD, SPREAD)
    return np.array([r * math.cos(a), r * math.sin(a)])


def random_tasks(db: Database, name: str, n: int, seed: int) -> list[dict]:
    """``n`` random variants of the bundled task ``name`` (TOML-ready dicts, mesh paths
    absolute); the task's parts must be stored in ``db`` (graspdb build --task)."""
    path = TASKS / f"{name}.toml"
    base = tomllib.loads(path.read_text())
    rng = np.random.default_rng([seed, sum(map(ord, name))])
    return random_variants(db, base, path.parent, n, rng, name)


def random_variants(
    db: Database, base: dict, folder: Path, n: int, rng: np.random.Generator, name: str = "task"
) -> list[dict]:
    """``n`` random variants of the task dict ``base`` (its mesh paths relative to
    ``folder``; its parts stored in ``db``), drawn from ``rng``; as ``random_tasks``."""
    names = list(base["parts"])
    stored = []
    from graspdb.parts.part import load_part

    with db.session() as s:
        for pn in names:
            mesh = (folder / base["parts"][pn]["mesh"]).resolve()
            rec = part_by_geometry(s, load_part(mesh, max_repair=math.inf).geometry_sha256)
            rec = rec or get_part(s, Path(mesh).stem)
            stored.append((str(mesh), rec, read_placements(s, rec.id)))
    out = []
    while len(out) < n:
        # the bundled obstacles belong to the bundled initial poses (the regrasp task's
        # slot): left out here
        task = {k: v for k, v in base.items() if k not in ("parts", "obstacles")}
        task["parts"], circles = {}, []
        for pn, (mesh, rec, pl) in zip(names, stored, strict=True):
            for _ in range(200):
                k = int(rng.integers(len(pl)))
                T = translation(*_spot(rng), 0.0) @ rot_z(rng.uniform(0, 2 * math.pi))
                T = T @ pl.part_in_table[k]
                r = _footprint_radius(rec.vertices, T)
                c = (rec.vertices @ T[:3, :3].T + T[:3, 3])[:, :2].mean(axis=0)
                if all(np.linalg.norm(c - c2) > r + r2 + SEPARATION for c2, r2 in circles):
                    circles.append((c, r))
                    break
            else:
                raise RuntimeError(f"{name}: no free spot for part {pn}")
            task["parts"][pn] = dict(mesh=mesh, initial=pose_spec(T))
        at = _spot(rng)
        assembly = dict(base["assembly"], at=[float(at[0]), float(at[1])])
        task["assembly"] = assembly
        out.append(task)
    return out


def toml_text(task: dict) -> str:
    """A task dict as TOML (the subset the tasks use: tables, arrays, inline poses)."""

    def val(v) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, str):
            return json.dumps(v)  # a TOML basic string
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"format = {val(task['format'])}"]
    for section in ("robot", "table"):
        if section in task:
            lines.append(f"\n[{section}]")
            lines += [f"{k} = {val(v)}" for k, v in task[section].items()]
    for pn, p in task["parts"].items():
        lines.append(f"\n[parts.{pn}]")
        lines += [f"{k} = {val(v)}" for k, v in p.items()]
    lines.append("\n[assembly]")
    lines += [f"{k} = {val(v)}" for k, v in task["assembly"].items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--db", default="graspdb.sqlite")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-pair", type=int, default=20)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with Database(args.db) as db:
        for name in PAIRS:
            for i, task in enumerate(random_tasks(db, name, args.per_pair, args.seed)):
                (out / f"{name}_{i:02d}.toml").write_text(toml_text(task))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
