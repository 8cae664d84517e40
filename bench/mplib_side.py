"""MPlib side of bench/bench_robot.py; runs inside MPlib's own venv (numpy < 2).

    python mplib_side.py JOB.json   ->  prints one JSON line {query: {median_ms, ...}}

JOB.json: urdf (mesh URIs absolute), srdf, table {center, size, height}, repeats, and
queries [{name, start (7,), goal (7,), obstacles [(size (3,), pose (4, 4))]}].
Times MPlib's RRTConnect + simplification (``OMPLPlanner.plan``, what ``plan_qpos``
calls before its TOPP time parametrisation, which ours has no counterpart of), with
plan_qpos's default rrt_range 0.1 (median_ms) and with OMPL's automatic range
(auto_range_ms, the setting our planner uses).
"""

from __future__ import annotations

import json
import sys
import time

import mplib
import numpy as np
from mplib.collision_detection import fcl
from mplib.pymp import Pose, set_global_seed

TABLE_THICKNESS = 0.2


def _pose(T: np.ndarray) -> Pose:
    return Pose(np.asarray(T, dtype=float))


def main(path: str) -> int:
    with open(path) as f:
        job = json.load(f)
    planner = mplib.Planner(job["urdf"], "panda_hand", srdf=job["srdf"], use_convex=True)
    t = job["table"]
    out = {}
    for q in job["queries"]:
        world = planner.planning_world
        names = []
        T = np.eye(4)
        T[:2, 3] = t["center"]
        T[2, 3] = t["height"] - TABLE_THICKNESS / 2
        box = fcl.Box([t["size"][0], t["size"][1], TABLE_THICKNESS])
        world.add_object("table", fcl.CollisionObject(box, _pose(T)))
        names.append("table")
        for i, (size, pose) in enumerate(q["obstacles"]):
            world.add_object(f"obstacle{i}", fcl.CollisionObject(fcl.Box(size), _pose(pose)))
            names.append(f"obstacle{i}")
        # MPlib's Panda links0 vs table: the table box touches link0's base plate; allow it
        # as the graspdb checker does (robot root link vs table is not checked)
        planner.acm.set_entry("panda_link0", "table", True)
        start = np.array(q["start"] + [0.04, 0.04])
        goal = np.array(q["goal"])
        planner.robot.set_qpos(start, True)  # MPlib's robot, not our package
        start_collisions = [(c.link_name1, c.link_name2) for c in world.check_collision()]
        times, raw, fails, wps = [], [], 0, []
        for seed in range(job["repeats"]):
            set_global_seed(seed + 1)
            t0 = time.perf_counter()
            status, p = planner.planner.plan(start[:7], [goal], time=1.0, range=0.1)
            times.append(time.perf_counter() - t0)
            if not status.startswith("Exact"):
                fails += 1
            else:
                wps.append(len(p))
            # OMPL's automatic range (0.2 x the space extent), as our RRTConnect uses
            set_global_seed(seed + 1)
            t0 = time.perf_counter()
            planner.planner.plan(start[:7], [goal], time=1.0, range=0.0)
            raw.append(time.perf_counter() - t0)
        out[q["name"]] = dict(
            median_ms=float(np.median(times)) * 1e3,
            auto_range_ms=float(np.median(raw)) * 1e3,
            failures=fails,
            waypoints=float(np.median(wps)) if wps else 0.0,
            start_collisions=start_collisions,
        )
        for n in names:
            world.remove_object(n)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
