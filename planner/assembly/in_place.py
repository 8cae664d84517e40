"""Parts already in place: which goals the task's initial poses already satisfy.

A base lying at ``assembly.at`` in one of its stable placements (any yaw, within
IN_PLACE_POS_TOL and IN_PLACE_ANG_TOL) need not move: its final is its initial pose, and
a part already at its assembled pose relative to it need not move either. This module
finds them; the searches (``planner.assembly.search`` for two parts, ``planner.assembly.sequence``
for N)
try these goals first, with no motion for what is in place, then everything as before.

Format 1: the candidates of the base's placement at its initial yaw
(``in_place_candidates``). A candidate the build rejected only because no grasp of the
base is valid in that placement (a plate wider than the jaw) is usable here, where the
base is never grasped: its other part's grasps along the insertion are found as the
build finds them (``graspdb.pairs.insertion_grasps.GraspCheck``).

Format 2: per usable stance, the bases lying in place and the parts at their assembled
poses on them (``in_place_starts``): the sequence starts from that sub-assembly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from graspdb import tolerances as tol
from graspdb.parts.task import resting_error
from graspdb.store import CandidateRow, CandidateStatus
from graspdb.transforms import inverse, translation
from planner.assembly.goal_yaws import in_place_yaw
from planner.query.problem import PartData, Problem

# graspdb.pairs.assembly's reason for a placement rejected for its base's grasps alone (every
# geometric test before it passed): the one rejection that does not matter to a base
# that stays where it is.
NO_BASE_GRASP = "no grasp of the base"


def poses_close(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether two poses (4, 4) agree within IN_PLACE_POS_TOL and IN_PLACE_ANG_TOL."""
    if float(np.linalg.norm(A[:3, 3] - B[:3, 3])) > tol.IN_PLACE_POS_TOL:
        return False
    c = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, float(c)))) <= tol.IN_PLACE_ANG_TOL


def rests(part: PartData, pose: np.ndarray, table) -> bool:
    """Whether the part at ``pose`` rests stably on the table (the checker's rule)."""
    return resting_error(part.record.vertices, part.record.com, pose, table) is None


def assembled_base(problem: Problem) -> str | None:
    """The part that lies with its origin at ``assembly.at`` (within IN_PLACE_POS_TOL),
    resting on the table, with the other part already at its assembled pose on it
    (``poses_close``): then nothing needs to move, whatever the stored candidates say
    (the format asks no more of a base's final pose). A first; None when neither."""
    task = problem.task
    a, b = problem.names
    for base, other, rel in ((a, b, task.relative), (b, a, inverse(task.relative))):
        p, o = problem.parts[base], problem.parts[other]
        off = math.hypot(p.initial[0, 3] - task.at[0], p.initial[1, 3] - task.at[1])
        if off <= tol.IN_PLACE_POS_TOL and rests(p, p.initial, task.table):
            if poses_close(o.initial, p.initial @ rel):
                return base
    return None


def _roles(problem: Problem, cand: CandidateRow) -> tuple[str, str]:
    a, b = problem.names
    return (a, b) if cand.base == "A" else (b, a)


def _with_other_grasps(problem: Problem, cand: CandidateRow) -> CandidateRow | None:
    """A candidate rejected for its base's grasps only, with its other part's grasps
    valid along the insertion (as the build computes them, default pair parameters);
    None when none is."""
    # heavy (scipy), and needed only here: the online path imports no mesh or scipy stack,
    # nor the build's pair parameters
    from graspdb.pairs.insertion_grasps import GraspCheck, placed_pieces
    from graspdb.pairs.pairparams import AssemblyParams

    base, other = (problem.parts[n] for n in _roles(problem, cand))
    check = GraspCheck(other.grasps, problem.gripper, AssemblyParams())
    at_base = check.at_assembled(cand.assembled_pose, placed_pieces(base.pieces, cand.base_pose))
    idx = check.along(at_base, np.asarray(cand.direction), float(cand.retract_distance))
    if not len(idx):
        return None
    # best first, as the build orders them
    idx = idx[np.argsort(-other.grasps.quality[idx], kind="stable")]
    return replace(cand, status=CandidateStatus.OK, reason="", other_grasps=idx)


def in_place_candidates(problem: Problem) -> list[tuple[int, CandidateRow, float]]:
    """(stored index, candidate, yaw) of the candidates whose base already lies at its
    goal, at the yaw it lies at: the accepted ones in the stored order, then those the
    build rejected only for the base's grasps (made usable, see module doc)."""
    task = problem.task
    ok, rescued = [], []
    for i, c in enumerate(problem.candidates):
        base = problem.parts[_roles(problem, c)[0]]
        if c.status is not CandidateStatus.OK and not c.reason.startswith(NO_BASE_GRASP):
            continue
        yaw = in_place_yaw(task.at, task.table.height, c.base_pose, base.initial)
        if yaw is None or not rests(base, base.initial, task.table):
            continue
        if c.status is CandidateStatus.OK:
            ok.append((i, c, yaw))
        else:
            rescued.append((i, c, yaw))
    out = list(ok)
    for i, c, yaw in rescued:
        usable = _with_other_grasps(problem, c)
        if usable is not None:
            out.append((i, usable, yaw))
    return out


# -------------------------------------------------------------------- format 2


@dataclass
class Start:
    """Where a format-2 sequence starts when its base lies in place.

    stance : the stance row;  base : canonical index;  placement : the base's placement
    yaw : [rad] the yaw it lies at;  F : (4, 4) the assembly frame in the world, from the
    base's initial pose;  placed : bit mask of the parts in place (the base's included)
    """

    stance: object
    base: int
    placement: int
    yaw: float
    F: np.ndarray
    placed: int

    def in_place(self, problem) -> list[str]:
        """The task names of the parts that stay where they lie, canonical order."""
        return [n for i, n in enumerate(problem.order) if self.placed >> i & 1]


def in_place_starts(problem) -> list[Start]:
    """The (stance, base) pairs of usable stances whose base lies in place, with the
    largest set of parts already at their assembled poses on it from which the stored
    graph still leads to the whole assembly (that set stands: the graph's nodes do).
    problem : a ``planner.query.sequence_problem.SequenceProblem``."""
    task, g = problem.task, problem.graph
    out = []
    for st in g.rows.stances:
        if st.status is not CandidateStatus.OK or not g.usable(st):
            continue
        for b, k in g.bases(st):
            part = problem.parts[problem.order[b]]
            Q = st.frame @ problem.poses[b]  # the base in the stance's table frame
            Q0 = translation(-Q[0, 3], -Q[1, 3], 0.0) @ Q
            yaw = in_place_yaw(task.at, task.table.height, Q0, part.initial)
            if yaw is None or not rests(part, part.initial, task.table):
                continue
            F = part.initial @ inverse(problem.poses[b])
            placed = 1 << b
            for i, name in enumerate(problem.order):
                if i != b and poses_close(problem.parts[name].initial, F @ problem.poses[i]):
                    placed |= 1 << i
            if (st.idx, placed) not in g.good:
                placed = _largest_good(g, st.idx, b, placed)
            out.append(Start(st, b, k, yaw, F, placed))
    return out


def _largest_good(g, stance: int, base: int, placed: int) -> int:
    """The largest good node (ties: the lowest mask) within ``placed`` that holds the
    base: the parts outside it are moved (picked up and put back) as before."""
    best = 1 << base
    for s, mask in g.good:
        if s == stance and mask & placed == mask and mask >> base & 1:
            if (bin(mask).count("1"), -mask) > (bin(best).count("1"), -best):
                best = mask
    return best
