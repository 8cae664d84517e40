"""Turning a threaded part in along its helix with the arm: the kinematics of `screw` moves
(issue 26), and the regrasps between them.

The held part's world pose at helix parameter s is ``home @ H(s)`` (``home`` its seated
pose in the world, :mod:`graspdb.parts.screw`), so a grasp ``hand_in_part`` puts the hand at
``home @ H(s) @ hand_in_part``. :func:`follow` walks s from where the part is towards 0
by IK, each waypoint seeded by the one before, with steps small enough that the hand
moves at most SCREW_IK_STEP [m] and turns at most SCREW_IK_ANGLE [rad] between two
(check-plan's helix test is 1 mm and 0.01 rad at every configuration it checks, the
joint-space segment between two waypoints included; the IK converges to
SCREW_IK_POS_TOL, since the format reads s from the part's offset along the axis and an
axial error e is a turn error of 2 pi e / pitch), and stops where the arm cannot
go on (a joint limit: the IK does not converge or a joint would jump). Then the hand
lets go (the thread holds the part), turns back and grasps again (:func:`regrasp_grasp`:
the stored grasp around the axis that gives the wrist the most room back), and goes on
until s = 0 (:func:`screw_in`). The Panda's last joint spans 0.92 of a turn; the
Gen3's is continuous (one turn either way here, two in all), so it may need no regrasp.

What this module does not do (yet): collision checks of the turning arm (the planner's
World must allow the thread's overlap on the helix, the format's rule), the approach,
release and retreat moves between turns, and their timing; it gives the turns'
waypoints and the number of regrasps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graspdb import tolerances as tol
from graspdb.parts.screw import Screw
from planner.robot.arm import Robot
from planner.world.ik import IK


@dataclass(frozen=True)
class Turn:
    """One grasp's turn: s (n,) [turns] from where it started down to where it stopped,
    path (n, 7) [rad] the arm's waypoints there, hand_in_part (4, 4) its grasp."""

    s: np.ndarray
    path: np.ndarray
    hand_in_part: np.ndarray


@dataclass(frozen=True)
class Screwing:
    """The turns that take a part from s = ``start`` down to s = 0 (``complete``), or as far
    as they got (``reason`` says why not)."""

    turns: list[Turn] = field(default_factory=list)
    complete: bool = False
    reason: str = ""

    @property
    def regrasps(self) -> int:
        return max(len(self.turns) - 1, 0)

    @property
    def reached(self) -> float:
        """[turns] the s where the last turn ended."""
        return float(self.turns[-1].s[-1]) if self.turns else math.nan


def hand_poses(screw: Screw, home: np.ndarray, hand_in_part: np.ndarray, s) -> np.ndarray:
    """(n, 4, 4) world poses of the hand holding the part at helix parameters s (n,)."""
    return np.asarray(home, dtype=np.float64) @ screw.at(s) @ np.asarray(hand_in_part)


def s_step(screw: Screw, hand_in_part: np.ndarray) -> float:
    """[turns] the largest helix step after which the hand frame's origin moves at most
    SCREW_IK_STEP and turns at most SCREW_IK_ANGLE."""
    d = np.asarray(hand_in_part, dtype=np.float64)[:3, 3] - screw.point
    rho = float(np.linalg.norm(d - (d @ screw.axis) * screw.axis))
    speed = math.hypot(screw.pitch, 2.0 * math.pi * rho)  # [m / turn]
    return min(tol.SCREW_IK_STEP / speed, tol.SCREW_IK_ANGLE / (2.0 * math.pi))


def follow(
    robot: Robot, ik: IK, screw: Screw, home: np.ndarray, hand_in_part: np.ndarray,
    q0: np.ndarray, s0: float, s_end: float = 0.0, valid=None,
) -> Turn:  # fmt: skip
    """Turn the part from s0 towards s_end with the grasp held, from the arm at q0 (7,)
    (holding it at s0); ``ik`` should converge to SCREW_IK_POS_TOL (module doc). Stops at
    the first waypoint the arm cannot reach, a joint step over SCREW_MAX_JOINT_STEP, a
    segment whose midpoint leaves the helix, or a waypoint ``valid(q)`` refuses (a
    collision check; None: not checked)."""
    ds = s_step(screw, hand_in_part)
    n = max(1, math.ceil(abs(s0 - s_end) / ds - 1e-9))
    S = np.linspace(s0, s_end, n + 1)
    T = hand_poses(screw, home, hand_in_part, S)
    q = np.asarray(q0, dtype=np.float64)
    path, done = [q], [float(S[0])]
    inv_home = np.linalg.inv(np.asarray(home, dtype=np.float64))
    grip_inv = np.linalg.inv(np.asarray(hand_in_part, dtype=np.float64))
    for k in range(1, len(S)):
        qn, ok = ik.local(T[k], q)
        if not ok or float(np.abs(qn - q).max()) > tol.SCREW_MAX_JOINT_STEP:
            break
        # the joint-space segment's midpoint holds the part on the helix too (within half
        # check-plan's tolerances): where the arm nears a limit or a singularity it may not
        G = inv_home @ robot.fk((q + qn) / 2.0) @ grip_inv
        if not screw.on(G, tol.SCREW_POS_TOL / 2.0, tol.SCREW_ANG_TOL / 2.0)[0]:
            break
        if valid is not None and not valid(qn):
            break
        path.append(qn)
        done.append(float(S[k]))
        q = qn
    return Turn(np.asarray(done), np.asarray(path), np.asarray(hand_in_part, dtype=np.float64))


def regrasp_grasp(screw: Screw, grasps: np.ndarray, current: np.ndarray, turned: float) -> int:
    """Index into grasps (g, 4, 4) of the grasp to take after a turn of ``turned`` [turns]
    with ``current``: the one nearest ``current`` turned back about the axis by that much
    (the wrist back where it started), by the angle between their approach-normal axes."""
    # H(s1)^-1 H(s0) without its travel along the axis: the turn about the axis undone
    H = screw.at(turned)[0]
    H[:3, 3] -= screw.pitch * turned * screw.axis
    want = H @ np.asarray(current, dtype=np.float64)
    G = np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4)
    c = np.einsum("gij,ij->g", G[:, :3, :3], want[:3, :3])  # trace(R_g^T R_want)
    return int(np.argmax(c - 1e3 * np.linalg.norm(G[:, :3, 3] - want[:3, 3], axis=1)))


def _seeds(robot: Robot, q: np.ndarray) -> list[np.ndarray]:
    """q with its last joint near either end of its range: where a turn has most room."""
    out = []
    for end in (robot.lower[-1] + 0.05, robot.upper[-1] - 0.05):
        s = np.asarray(q, dtype=np.float64).copy()
        s[-1] = end
        out.append(s)
    return out


def screw_in(
    robot: Robot, screw: Screw, home: np.ndarray, grasps: np.ndarray, q_seed: np.ndarray,
    start: float | None = None, max_turns: int = 64,
) -> Screwing:  # fmt: skip
    """Turn the part in from s = ``start`` (default: the thread's start) to s = 0 with as
    few grasps as the arm allows (module doc). grasps : (g, 4, 4) hand_in_part that can
    turn it (graspdb.sequences.screw_removal's); q_seed (7,): a configuration near where the arm
    should work. Each turn starts from whichever of the two ends of the last joint's
    range lets it go farther."""
    ik = IK(robot, pos_tol=tol.SCREW_IK_POS_TOL, rot_tol=tol.SCREW_IK_ROT_TOL)
    s = screw.turns if start is None else float(start)
    G = np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4)
    g = 0
    turns: list[Turn] = []
    q_prev = np.asarray(q_seed, dtype=np.float64)
    for _ in range(max_turns):
        best = None
        target = hand_poses(screw, home, G[g], [s])[0]
        for seed in _seeds(robot, q_prev):
            q0, ok = ik.local(target, seed)
            if not ok:
                continue
            t = follow(robot, ik, screw, home, G[g], q0, s)
            if best is None or t.s[-1] < best.s[-1]:
                best = t
        if best is None or len(best.s) < 2:
            why = f"the arm cannot hold grasp {g} at s = {s:.3f} turns and turn it further"
            return Screwing(turns, False, why)
        turns.append(best)
        s = float(best.s[-1])
        if s <= 1e-12:
            return Screwing(turns, True)
        q_prev = best.path[-1]
        g = regrasp_grasp(screw, G, G[g], float(best.s[0] - s))
    return Screwing(turns, False, f"more than {max_turns} turns needed")
