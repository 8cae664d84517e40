"""Robot-side benchmark: validity checks, IK and RRTConnect, then MPlib on the same queries.

    .venv/bin/python -m bench.bench_robot [--no-mplib] [--repeats N]

MPlib (PyPI ``mplib``, needs numpy < 2) runs in its own venv, built once under
~/.cache/graspdb-bench/mplib-venv (or $GRASPDB_MPLIB_PYTHON), with bench/mplib_side.py:
the same URDF/SRDF (example-robot-data's Panda, mesh URIs made absolute), the same
table and boxes, the same start and goal configurations. Figures are medians; the
machine is shared and noisy, so compare the ratio measured in one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from ompl import geometric as og

from planner.robot.arm import Robot
from planner.robot.robots import robot_spec
from planner.world.collision import World
from planner.world.ik import IK
from planner.world.motion import JointPlanner

TABLE = dict(center=[0.5, 0.0], size=[1.0, 1.2], height=0.0)
MPLIB_RANGE = 0.1  # [rad] MPlib's plan_qpos default rrt_range
MPLIB_VENV = Path.home() / ".cache" / "graspdb-bench" / "mplib-venv"


def _box(c, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = c
    return T


def _down(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    """Hand pose pointing down (z to -z world) at hand-origin position (x, y, z)."""
    T = _box([x, y, z], yaw)
    T[:3, :3] = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])
    return T


# (name, obstacles [(size, pose)], start hand pose, goal hand pose)
QUERIES = [
    (
        "wall",
        [(np.array([0.3, 0.04, 0.5]), _box([0.5, 0.0, 0.25]))],
        _down(0.5, -0.25, 0.15),
        _down(0.5, 0.25, 0.15),
    ),
    (
        "block",
        [(np.array([0.2, 0.2, 0.25]), _box([0.5, 0.0, 0.125], 0.3))],
        _down(0.45, -0.3, 0.2, 0.5),
        _down(0.55, 0.3, 0.2, -0.5),
    ),
    (
        "shelf",
        [
            (np.array([0.4, 0.6, 0.02]), _box([0.6, 0.0, 0.35])),
            (np.array([0.4, 0.02, 0.35]), _box([0.6, 0.0, 0.175])),
        ],
        _down(0.3, -0.2, 0.15),
        _down(0.6, 0.15, 0.5),
    ),
    (
        "pillars",
        [
            (np.array([0.06, 0.06, 0.35]), _box([0.45, -0.1, 0.175])),
            (np.array([0.06, 0.06, 0.35]), _box([0.45, 0.15, 0.175])),
        ],
        _down(0.3, -0.35, 0.25, 0.8),
        _down(0.6, 0.02, 0.25),
    ),
]


def make_world(robot: Robot, obstacles) -> World:
    return World(robot, TABLE["center"], TABLE["size"], TABLE["height"], obstacles)


def query_configs(robot: Robot, margin: float = 0.01) -> list[dict]:
    """Start/goal configurations of QUERIES (IK, collision-free with `margin`)."""
    ik = IK(robot)
    out = []
    for name, obstacles, Ts, Tg in QUERIES:
        w = make_world(robot, obstacles)
        qs = ik.solve(Ts, world=w, finger=0.04, margin=margin, rng=1)
        qg = ik.solve(Tg, seed=qs, world=w, finger=0.04, margin=margin, rng=2)
        if qs is None or qg is None:
            raise RuntimeError(f"bench query {name}: no collision-free IK for start/goal")
        out.append(dict(name=name, obstacles=obstacles, start=qs, goal=qg))
    return out


def _median_us(fn, n: int) -> float:
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return float(np.median(t)) * 1e6


def bench_validity(robot: Robot, n: int = 2000) -> dict:
    w = make_world(robot, QUERIES[0][1])
    Q = robot.random_q(np.random.default_rng(0), n)
    t0 = time.perf_counter()
    for q in Q:
        w.is_valid(q, 0.04, 0.01)
    per = (time.perf_counter() - t0) / n * 1e6
    return dict(us_per_check=per, configs=n)


def bench_ik(robot: Robot, n: int = 300) -> dict:
    ik = IK(robot)
    rng = np.random.default_rng(3)
    targets = [robot.fk(q) for q in robot.random_q(rng, n)]
    times, ok = [], 0
    for i, T in enumerate(targets):
        t0 = time.perf_counter()
        q = ik.solve(T, rng=i)
        times.append(time.perf_counter() - t0)
        ok += q is not None
    return dict(success=ok / n, median_ms=float(np.median(times)) * 1e3, targets=n)


class FixedRangePlanner(JointPlanner):
    """Our JointPlanner with RRTConnect's range set (rad, joint-space L2, as MPlib's
    ``rrt_range``) instead of OMPL's automatic 0.2 x the space's extent; bench only, to
    compare with MPlib at the same setting."""

    def __init__(self, world: World, rrt_range: float):
        super().__init__(world)
        self.rrt_range = rrt_range

    def _setup(self, finger, margin, tight):
        ss, space = super()._setup(finger, margin, tight)
        p = og.RRTConnect(ss.getSpaceInformation())
        p.setRange(self.rrt_range)
        ss.setPlanner(p)
        return ss, space


def bench_rrt(
    robot: Robot, queries: list[dict], repeats: int, rrt_range: float | None = None
) -> dict:
    """rrt_range None: our planner as shipped (OMPL's automatic range)."""
    out = {}
    for qd in queries:
        w = make_world(robot, qd["obstacles"])
        jp = JointPlanner(w) if rrt_range is None else FixedRangePlanner(w, rrt_range)
        times, solve, simp, check, wps = [], [], [], [], []
        for seed in range(repeats):
            t0 = time.perf_counter()
            P = jp.plan(qd["start"], qd["goal"], 0.04, seed=seed)
            times.append(time.perf_counter() - t0)
            solve.append(jp.stats.get("solve_ms", 0.0))
            simp.append(jp.stats.get("simplify_ms", 0.0))
            check.append(jp.stats.get("check_ms", 0.0))
            wps.append(len(P))
        out[qd["name"]] = dict(
            total_ms=float(np.median(times)) * 1e3,
            solve_ms=float(np.median(solve)),
            simplify_ms=float(np.median(simp)),
            check_ms=float(np.median(check)),
            waypoints=float(np.median(wps)),
        )
    return out


def _mplib_python() -> Path:
    env = os.environ.get("GRASPDB_MPLIB_PYTHON")
    if env:
        return Path(env)
    py = MPLIB_VENV / "bin" / "python"
    if not py.exists():
        MPLIB_VENV.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run(["python3", "-m", "venv", str(MPLIB_VENV)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", "mplib", "numpy<2"], check=True)
    return py


def _mplib_urdf(robot: Robot, tmp: Path) -> Path:
    """A copy of the URDF MPlib can load: no visuals, collision meshes copied next to it
    with relative paths, and each mesh's convex hull as ``<mesh>.convex.stl`` (MPlib's
    ``use_convex`` reads those; the graspdb checker also uses the hulls)."""
    import xml.etree.ElementTree as ET

    import trimesh

    share = Path(robot.spec.package_dirs[0])
    tree = ET.parse(robot.spec.urdf)
    (tmp / "meshes").mkdir()
    for link in tree.getroot().findall("link"):
        for vis in link.findall("visual"):
            link.remove(vis)
        for mesh in link.iter("mesh"):
            fn = mesh.get("filename")
            src = share / fn[len("package://") :] if fn.startswith("package://") else Path(fn)
            dst = tmp / "meshes" / src.name
            if not dst.exists():
                m = trimesh.load(src, force="mesh")
                m.export(dst)
                m.convex_hull.export(str(dst) + ".convex.stl")
            mesh.set("filename", f"meshes/{src.name}")
    out = tmp / "panda.urdf"
    tree.write(out)
    return out


def bench_mplib(robot: Robot, queries: list[dict], repeats: int) -> dict:
    py = _mplib_python()
    with tempfile.TemporaryDirectory() as tmp:
        u = _mplib_urdf(robot, Path(tmp))
        job = dict(
            urdf=str(u),
            srdf=robot.spec.srdf,
            table=TABLE,
            repeats=repeats,
            queries=[
                dict(
                    name=q["name"],
                    start=q["start"].tolist(),
                    goal=q["goal"].tolist(),
                    obstacles=[(s.tolist(), T.tolist()) for s, T in q["obstacles"]],
                )
                for q in queries
            ],
        )
        jf = Path(tmp) / "job.json"
        jf.write_text(json.dumps(job))
        side = Path(__file__).with_name("mplib_side.py")
        r = subprocess.run(
            [str(py), str(side), str(jf)], capture_output=True, text=True, check=False
        )
        if r.returncode != 0:
            raise RuntimeError(f"mplib side script failed:\n{r.stderr[-2000:]}")
        return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-mplib", action="store_true")
    ap.add_argument("--repeats", type=int, default=10, help="seeds per RRTConnect query")
    args = ap.parse_args(argv)
    robot = Robot(robot_spec("panda"))
    v = bench_validity(robot)
    print(f"validity check (coal broadphase, margin 1 cm): {v['us_per_check']:.1f} us")
    k = bench_ik(robot)
    print(f"IK: {k['success'] * 100:.1f} % success, median {k['median_ms']:.3f} ms")
    queries = query_configs(robot)
    ours = bench_rrt(robot, queries, args.repeats)
    ours01 = bench_rrt(robot, queries, args.repeats, rrt_range=MPLIB_RANGE)
    theirs, failed = None, False
    if not args.no_mplib:
        try:
            theirs = bench_mplib(robot, queries, args.repeats)
        except (OSError, subprocess.CalledProcessError) as e:  # MPlib could not be installed
            print(f"MPlib: not run ({e})")
        except RuntimeError as e:  # installed, but our side script broke: loud, exit 1
            print(f"MPlib: FAILED ({e})")
            failed = True
    print(
        f"{'query':10s} {'ours ms':>8s} {'solve':>7s} {'simpl':>7s} {'check':>7s} {'wps':>4s}"
        f"  {'ours @0.1':>9s}"
        + ("  mplib ms (auto / @0.1)  ratio ours/mplib (auto / @0.1)" if theirs else "")
    )
    for name, o in ours.items():
        line = (
            f"{name:10s} {o['total_ms']:8.1f} {o['solve_ms']:7.1f} {o['simplify_ms']:7.1f} "
            f"{o['check_ms']:7.1f} {o['waypoints']:4.0f}  {ours01[name]['total_ms']:9.1f}"
        )
        if theirs:
            m = theirs[name]
            line += (
                f"  {m['auto_range_ms']:8.1f} / {m['median_ms']:6.1f}"
                f"  {o['total_ms'] / m['auto_range_ms']:.2f} / "
                f"{ours01[name]['total_ms'] / m['median_ms']:.2f}"
            )
            if m.get("failures"):
                line += f"  (mplib @0.1 failed {m['failures']}/{args.repeats})"
        print(line)
    a = float(np.median([o["total_ms"] for o in ours.values()]))
    a01 = float(np.median([o["total_ms"] for o in ours01.values()]))
    summary = (
        f"median over queries, same range settings side by side (solve + simplify, ours also "
        f"the 0.01 rad check): automatic range: ours {a:.1f} ms"
    )
    if theirs:
        b = float(np.median([m["median_ms"] for m in theirs.values()]))
        c = float(np.median([m["auto_range_ms"] for m in theirs.values()]))
        summary += (
            f", MPlib {c:.1f} ms, ratio {a / c:.2f}; range {MPLIB_RANGE}: ours {a01:.1f} ms, "
            f"MPlib {b:.1f} ms, ratio {a01 / b:.2f}"
            f" (and the old mixed figure, ours auto / MPlib 0.1: {a / b:.2f})"
        )
    else:
        summary += f"; range {MPLIB_RANGE}: ours {a01:.1f} ms (MPlib not run)"
    print(summary)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
