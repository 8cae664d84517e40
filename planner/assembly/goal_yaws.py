"""A candidate's goal poses at a yaw about the assembly spot, and the order its goal
yaws are tried in: a yaw is dropped only on a reach proof, the rest are ranked by one
batch of local IK probes from the start (for ``planner.assembly.search``)."""

from __future__ import annotations

import math

import numpy as np

from graspdb import tolerances as tol
from graspdb.parts.task import Task
from graspdb.store import CandidateRow
from graspdb.transforms import inverse
from graspdb.transforms import rot_z as Rz
from graspdb.transforms import translation as Txyz
from planner.query.context import Context
from planner.query.problem import PartData
from planner.regrasp.graph import reachable


def goal_poses(task: Task, cand: CandidateRow, yaw: float):
    """World poses (base final, other final, other retracted) for a candidate and yaw."""
    W = Txyz(task.at[0], task.at[1], task.table.height) @ Rz(yaw)
    base_final = W @ cand.base_pose
    rel = task.relative if cand.base == "A" else inverse(task.relative)
    other_final = base_final @ rel
    retracted = other_final.copy()
    retracted[:3, 3] += cand.retract_distance * (W[:3, :3] @ cand.direction)
    return base_final, other_final, retracted


def in_place_yaw(
    at: np.ndarray, height: float, base_in_table: np.ndarray, pose: np.ndarray
) -> float | None:
    """The yaw at which a part lying at ``pose`` (4, 4, world) already is its goal
    ``base_in_table`` (4, 4: a stable placement in the goal's table frame, its origin
    below the part's) turned about z and put at ``at`` (2,) on a table of ``height`` [m];
    None when it is not, within IN_PLACE_POS_TOL (origin xy from ``at``, height) and
    IN_PLACE_ANG_TOL (tilt). Any yaw: the format allows every one, not our grid's."""
    # W's origin is the part's less the tilted placement height: a quick bound first
    # (the search asks this of every candidate of every query)
    reach = tol.IN_PLACE_POS_TOL + abs(base_in_table[2, 3]) * math.sin(tol.IN_PLACE_ANG_TOL)
    if math.hypot(pose[0, 3] - at[0], pose[1, 3] - at[1]) > reach:
        return None
    W = pose @ inverse(base_in_table)  # T(at, height) @ Rz(yaw) when in place
    off = math.hypot(W[0, 3] - at[0], W[1, 3] - at[1])
    tilt = math.acos(min(1.0, max(-1.0, float(W[2, 2]))))
    if off > tol.IN_PLACE_POS_TOL or abs(W[2, 3] - height) > tol.IN_PLACE_POS_TOL:
        return None
    if tilt > tol.IN_PLACE_ANG_TOL:
        return None
    return math.atan2(W[1, 0], W[0, 0])


def in_place_goal_poses(task: Task, cand: CandidateRow, base_initial: np.ndarray):
    """World poses (base final, other final, other retracted) for a candidate whose base
    stays where it lies (``in_place_yaw`` found it there): the base's final is its
    initial pose, exactly, and the other part's follow from it."""
    W = base_initial @ inverse(cand.base_pose)  # the goal's table frame, as the base lies
    rel = task.relative if cand.base == "A" else inverse(task.relative)
    other_final = base_initial @ rel
    retracted = other_final.copy()
    retracted[:3, 3] += cand.retract_distance * (W[:3, :3] @ cand.direction)
    return base_initial.copy(), other_final, retracted


def yaw_order(
    ctx: Context, task: Task, cand: CandidateRow, base: PartData, other: PartData
) -> tuple[list[float], tuple[str, str] | None]:
    """The goal yaws to try for a candidate, most promising first, and when none is left
    (part, why).

    A yaw is left out only when a part has no stored grasp at its goal within the arm's
    reach (a proof: the reach is a bound from the URDF). The others are ranked by how
    many of each part's best YAW_PROBES goal grasps one local IK from the start reaches
    (a ranking only: a yaw that scores 0 is tried last, not dropped).
    """
    n = ctx.options.goal_yaws
    ranked, why = [], ("", "")
    probes: list[np.ndarray] = []  # (k, 4, 4) per (yaw, part), all solved in one batch
    for k in range(n):
        yaw = 2 * math.pi * k / n
        bf, _, ret = goal_poses(task, cand, yaw)
        Hs = []
        for part, pose, grasps in ((base, bf, cand.base_grasps), (other, ret, cand.other_grasps)):
            g = np.asarray(grasps, dtype=np.int64)
            g = g[reachable(pose @ part.grasps.hand_in_part[g], ctx.robot)]
            if not len(g):
                why = (part.name, "no stored grasp at its goal is within the arm's reach")
                break
            g = g[np.argsort(-part.grasps.quality[g], kind="stable")][: tol.YAW_PROBES]
            Hs.append(pose @ part.grasps.hand_in_part[g])
        else:
            ranked.append((k, yaw))
            probes += Hs
    if probes:
        _, ok = ctx.ik.local_many(np.concatenate(probes), ctx.start)
        ends = np.cumsum([len(H) for H in probes])
        hits = [int(x.sum()) for x in np.split(ok, ends[:-1])]
        ranked = [(-min(hits[2 * i], hits[2 * i + 1]), k, y) for i, (k, y) in enumerate(ranked)]
    ranked.sort()
    reason = None if ranked else (why[0], f"at every one of the {n} goal yaws, {why[1]}")
    return [y for _, _, y in ranked], reason
