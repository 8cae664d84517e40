"""A threaded part's steps in an assembly plan (issue 26): carried to its thread's start,
then turned in along its helix with as few regrasps as the arm allows.

The disassembly graph's edge of kind 'screw' (graspdb.sequences.screw_removal) gives the
removals from the thread's start (s = turns) and the grasps that can turn the part. A
part's plan reverses that:

- the part's own regrasp graph carries it to its start pose (``PartPlanner`` with the
  start pose as the insertion's end), as for a straight insertion;
- it is not let go there: the hold that inserted it turns it on (its grasp is one that
  can turn it), a ``screw`` move along the helix (``planner.world.screw_moves.follow``:
  IK along H(s), each waypoint collision-checked with :class:`ThreadCheck`);
- where the arm can go no farther (the Panda's last joint spans 0.92 of a turn), the
  hand lets go (the thread holds the part), retreats, turns back and grasps again: the
  turning grasp and wrist seed that leave the most room for the next turn
  (:func:`next_grasps`), approached along its axis; and on until s = 0, where the hand
  lets go and retreats.

Every screw move is timed here (``planner.timing.dense.time_dense``: along all its IK
waypoints at once, each configuration check-plan checks on the trajectory passing
:class:`ThreadCheck`), since the plan's other moves are timed with the ordinary collision
rule (``planner.timing.timeplan`` keeps these trajectories).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from graspdb import tolerances as tol
from graspdb.errors import PlanningError
from graspdb.grippers.hand import open_finger
from graspdb.parts.screw import Screw
from planner.plans.plan import StepRecorder
from planner.regrasp.graph import MotionFailed
from planner.regrasp.part_planner import Goal
from planner.timing.dense import time_dense
from planner.timing.timeplan import robot_limits
from planner.world.ik import IK
from planner.world.motion import cartesian, straight
from planner.world.screw_moves import Turn, follow


class ScrewFailed(Exception):
    """The part could not be turned in; the message names the thread and where it stopped."""


@dataclass
class ScrewReport:
    """What a part's screwing took: grasps (holds that turned it), regrasps, and per
    turn its s range [turns] and grasp index; seconds of planning."""

    turns: float
    hand: str
    holds: list[dict] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def regrasps(self) -> int:
        return max(len(self.holds) - 1, 0)

    def as_dict(self) -> dict:
        return dict(
            turns=self.turns, hand=self.hand, grasps=len(self.holds), regrasps=self.regrasps,
            regrasps_per_turn=round(self.regrasps / self.turns, 4), holds=self.holds,
            seconds=round(self.seconds, 3),
        )  # fmt: skip


FAR = np.eye(4)
FAR[:3, 3] = 1e3  # [m] where a part is put to leave it out of a check (the broadphase culls it)


class ThreadCheck:
    """Collision rule of configurations while the hand holds the threaded part on its
    helix: the world's, except that the part may overlap ``mates`` (the parts its helix
    was certified against offline, graspdb.geometry.screw_sweep: by at most the screw's
    depth), where it lies on its helix within SCREW_TRUST_POS / SCREW_TRUST_ANG, far
    inside check-plan's 1 mm / 0.01 rad.

    In two passes over the world, each with some parts out of the way (FAR): holding the
    part with the mates away (the arm against everything else, the part against the arm,
    the table, obstacles and the other parts), then the hand empty at the same
    configurations with the part away (the arm and fingers against the mates)."""

    def __init__(self, world, name: str, screw: Screw, home, mates, hand_in_part, finger):
        self.w, self.name, self.screw, self.finger = world, name, screw, float(finger)
        self.inv_home = np.linalg.inv(home)
        self.mates = list(mates)
        self.E = np.asarray(hand_in_part, dtype=np.float64)

    def off_band(self, Q: np.ndarray) -> np.ndarray:
        """Indices of the configurations Q (n, 7) at which the held part is not on its
        helix within the trust band."""
        G = np.stack([self.inv_home @ self.w.held_part_pose(q) for q in Q])
        return np.flatnonzero(~self.screw.on(G, tol.SCREW_TRUST_POS, tol.SCREW_TRUST_ANG))

    def free(self, Q: np.ndarray) -> int:
        """How many of the configurations Q (n, 7) [rad], from the first, pass (n: all).
        Off the helix (within the trust band) the world's own check decides. The world
        holds the part before and after."""
        w, Q = self.w, np.asarray(Q, dtype=np.float64).reshape(-1, 7)
        G = np.stack([self.inv_home @ w.held_part_pose(q) for q in Q])
        on = self.screw.on(G, tol.SCREW_TRUST_POS, tol.SCREW_TRUST_ANG)
        off = np.flatnonzero(~on)
        n = next((int(k) for k in off if not w.is_valid(Q[k], self.finger, 0.0)), len(Q))
        keep = {m: w.part_pose(m) for m in self.mates}
        try:
            for m in self.mates:
                w.set_part_pose(m, FAR)
            n = next((k for k in range(n) if not w.is_valid(Q[k], self.finger, 0.0)), n)
        finally:
            for m, T in keep.items():
                w.set_part_pose(m, T)
        if n == 0:
            return 0
        w.detach(self.name, Q[0])
        here = w.part_pose(self.name)
        try:
            w.set_part_pose(self.name, FAR)
            n = next((k for k in range(n) if not w.is_valid(Q[k], self.finger, 0.0)), n)
        finally:
            w.set_part_pose(self.name, here)
            w.attach(self.name, self.E)
        return n


def _strip_release(rec: StepRecorder, name: str) -> tuple[StepRecorder, dict]:
    """The recorder without its last release and retreat (the part's insertion ends
    holding it), and the grasp step it holds the part with."""
    r = rec.copy()
    k = max(i for i, s in enumerate(r.steps) if s["type"] == "release")
    grasp = next(s for s in reversed(r.steps[:k]) if s["type"] == "grasp")
    if r.steps[k]["part"] != name or grasp["part"] != name:
        raise ScrewFailed(f"{name}: its insertion does not end with it in the hand")
    r.steps = r.steps[:k]
    r.q = np.asarray(r.steps[-1]["path"][-1], dtype=np.float64)
    r.holding, r.finger = name, float(grasp["finger"])
    return r, grasp


class Screwer:
    """Turn one threaded part in (module doc). part : its PartData; screw, home (4, 4)
    its seated world pose; mates : the part names it is screwed into; grasps : the
    indices of its grasps that can turn it."""

    def __init__(self, ctx, part, screw: Screw, home: np.ndarray, mates, grasps: np.ndarray):
        self.ctx, self.part, self.screw = ctx, part, screw
        self.home = np.asarray(home, dtype=np.float64)
        self.inv_home = np.linalg.inv(self.home)
        self.mates = list(mates)
        self.grasps = np.unique(np.asarray(grasps, dtype=np.int64))
        g = part.grasps
        self.E = np.asarray(g.hand_in_part, dtype=np.float64)
        self.fg = ctx.gripper.joint_value(g.width / 2)  # closed on the part
        self.f_pre = ctx.gripper.joint_value(open_finger(g.width, ctx.gripper, g.clearance))
        self.ik = IK(ctx.robot, pos_tol=tol.SCREW_IK_POS_TOL, rot_tol=tol.SCREW_IK_ROT_TOL)
        self.limits = robot_limits(ctx.robot)

    def s_of(self, pose: np.ndarray) -> float:
        return float(self.screw.param(self.inv_home @ pose)[0])

    # ---------------------------------------------------------------- moves

    def _screw_move(self, r: StepRecorder, path: np.ndarray, check: ThreadCheck) -> None:
        """Record the turn and its timed trajectory: planner.timing.dense (one spline run
        along all the IK waypoints of each smooth stretch, stops only at sharp corners and
        where no speed keeps it in the band), every configuration check-plan checks along
        it (the samples and the chords between them) passing ``check``; else ScrewFailed."""
        r.move("screw", path)
        try:
            tr = time_dense(path, self.limits, self.ctx.options.dt, check.free)
        except PlanningError as exc:
            raise ScrewFailed(f"its timed turn leaves the helix or collides: {exc}") from None
        r.steps[-1]["trajectory"] = dict(dt=tr.dt, positions=tr.positions.tolist())

    def _stroke_free(self, q: np.ndarray, f0: float, f1: float) -> bool:
        """The fingers move from f0 to f1 at q without hitting anything (hand empty)."""
        gr, w = self.ctx.gripper, self.ctx.world
        n = max(1, math.ceil(gr.point_speed * abs(f1 - f0) / tol.FINGER_CHECK_STEP - 1e-9))
        return all(w.is_valid(q, f0 + (f1 - f0) * k / n, 0.0) for k in range(1, n + 1))

    def _near_contact(self, f: float) -> float:
        g = self.ctx.gripper
        return float(g.joint_value(g.finger_of(f) + tol.GRASP_CLOSED_EPS))

    def _let_go(self, r: StepRecorder, g: int) -> None:
        """Release the part where it is (the thread holds it) and retreat along the hand's
        axis; MotionFailed if the fingers or the retreat collide."""
        ctx, w, name = self.ctx, self.ctx.world, self.part.name
        f_rel, fg = float(self.f_pre[g]), float(self.fg[g])
        w.detach(name, r.q)
        if not self._stroke_free(r.q, self._near_contact(fg), f_rel):
            raise MotionFailed(f"release {name} on its thread: the fingers collide", None)
        z = ctx.robot.fk(r.q)[:3, 2]
        back = ctx.line(straight, r.q, f_rel, -z * tol.APPROACH_DISTANCE,
                        what=f"retreat from {name} on its thread", node=None)  # fmt: skip
        r.release(name, f_rel)
        r.move("retreat", back)

    # ---------------------------------------------------------------- grasps

    def _room(self, q0: np.ndarray, g: int, s: float) -> tuple[float, float]:
        """(rate [rad / turn], room [turns]) of the last joint holding grasp g at s from
        q0 (7,): the rate read from a step of the helix by IK (0: the arm cannot take it),
        the room how far the joint can go on that way before its limit."""
        robot = self.ctx.robot
        ds = min(tol.SCREW_ROOM_PROBE, s)
        T2 = self.home @ self.screw.at(s - ds)[0] @ self.E[g]
        q1, ok = self.ik.local(T2, q0)
        rate = (q1[-1] - q0[-1]) / ds if ok and ds > 0 else 0.0
        if abs(rate) < 1e-6:
            return 0.0, 0.0
        lo, hi = robot.lower[-1], robot.upper[-1]
        return rate, float(((hi - q0[-1]) if rate > 0 else (q0[-1] - lo)) / abs(rate))

    def _wind(self, r: StepRecorder, g: int, s: float) -> None:
        """Where the last joint is continuous (the Gen3's) and the insertion left it too
        little room for the thread: the same hand poses with the wrist wound towards the
        end of its range the turn starts from, the transfer re-planned (RRTConnect,
        holding the part) to meet them. Two ways: the moves after the transfer shifted by
        a whole turn on that joint (the same poses, the same checks), or the insertion
        planned again (a straight line, as the part planner's) from another arm posture at
        the retracted pose (:meth:`_wound_insertions`). Left as it is where neither
        gives more room (SCREW_MIN_TURN) or the new transfer fails."""
        ctx, robot, steps = self.ctx, self.ctx.robot, r.steps
        if not robot.continuous[-1]:
            return
        k = max((i for i, st in enumerate(steps) if st["type"] == "grasp"), default=-1)
        moves = [i for i in range(k + 1, len(steps)) if steps[i].get("label") == "transfer"]
        if not moves:
            return
        t = moves[-1]
        rate, room = self._room(r.q, g, s)
        if rate == 0.0 or room >= s:
            return
        lo, hi = robot.lower[-1] + tol.SCREW_SEED_MARGIN, robot.upper[-1] - tol.SCREW_SEED_MARGIN
        finger, name = float(steps[t]["finger"]), self.part.name
        tails = []  # the moves after the transfer, each (n, 7)
        for turn in (-2.0 * math.pi, 2.0 * math.pi):
            tail = [np.asarray(st["path"], dtype=np.float64) for st in steps[t + 1 :]]
            for P in tail:
                P[:, -1] += turn
            if all(lo <= P[:, -1].min() and P[:, -1].max() <= hi for P in tail):
                tails.append(tail)
        if [st.get("label") for st in steps[t + 1 :]] == ["insert"]:
            tails += self._wound_insertions(np.asarray(steps[t]["path"][-1]), r.q, rate, finger)
        best, room_best = None, room + tol.SCREW_MIN_TURN
        for tail in tails:
            more = self._room(tail[-1][-1], g, s)[1]
            if more > room_best:
                best, room_best = tail, more
        if best is None:
            return
        P = np.asarray(steps[t]["path"], dtype=np.float64)
        try:
            what = f"transfer {name}, its wrist wound"
            transfer = ctx.rrt(P[0], best[0][0], finger, what, None)
        except MotionFailed:
            return
        steps[t]["path"] = transfer.tolist()
        for st, Q in zip(steps[t + 1 :], best, strict=True):
            st["path"] = Q.tolist()
        r.q = best[-1][-1].copy()

    def _wound_insertions(self, q_ret, q_in, rate: float, finger: float) -> list[list]:
        """Insertions ([path (n, 7)] each) to the hand pose at q_in (7,) from other arm
        postures at the hand pose of q_ret (7,), the retracted one: IK from
        SCREW_WIND_SEEDS random seeds about q_ret with the last joint near the end of its
        range the turn (``rate`` [rad / turn]) starts from, the SCREW_WIND_TRIES
        solutions nearest that end whose straight insertion is free."""
        ctx, robot, w = self.ctx, self.ctx.robot, self.ctx.world
        lo, hi = robot.lower[-1], robot.upper[-1]
        rng = np.random.default_rng(ctx.next_seed())
        T = robot.fk(q_ret)
        sols = []
        for _ in range(tol.SCREW_WIND_SEEDS):
            seed = q_ret + rng.normal(0.0, tol.SCREW_WIND_SPREAD, robot.n)
            seed[-1] = rng.uniform(lo, lo + math.pi) if rate > 0 else rng.uniform(hi - math.pi, hi)
            q, ok = self.ik.local(T, np.clip(seed, robot.lower, robot.upper))
            if ok and w.is_valid(q, finger, 0.0):
                sols.append(q)
        sols.sort(key=lambda q: q[-1] if rate > 0 else -q[-1])
        out = []
        for q in sols[: tol.SCREW_WIND_TRIES]:
            try:
                what = f"insert {self.part.name} with its wrist wound"
                out.append([ctx.line(cartesian, q, finger, robot.fk(q_in), what=what, node=None)])
            except MotionFailed:
                continue
        return out

    def next_grasps(self, pose: np.ndarray, q: np.ndarray) -> list[tuple[float, int, np.ndarray]]:
        """(room [turns], grasp, configuration) of the turning grasps the arm reaches at
        the part's ``pose`` with the hand open and free, most room for the next turn
        first: how far the last joint can go on in the direction the turn drives it
        (read from a step of the helix by IK), seeded at either end of its range."""
        robot, w = self.ctx.robot, self.ctx.world
        s = self.s_of(pose)
        lo, hi = robot.lower[-1], robot.upper[-1]
        out = []
        for g in self.grasps:
            T = pose @ self.E[g]
            best = None
            for end in (lo + tol.SCREW_SEED_MARGIN, hi - tol.SCREW_SEED_MARGIN, None):
                seed = np.asarray(q, dtype=np.float64).copy()
                if end is not None:
                    seed[-1] = end
                q0, ok = self.ik.local(T, seed)
                if not ok or not w.is_valid(q0, float(self.f_pre[g]), 0.0):
                    continue
                rate, room = self._room(q0, int(g), s)
                if rate == 0.0:
                    continue
                if best is None or room > best[0]:
                    best = (min(room, s), int(g), q0)
            if best is not None:
                out.append(best)
        out.sort(key=lambda x: (-x[0], x[1]))
        return out

    def _regrasp(self, r: StepRecorder, tried: int) -> tuple[int, np.ndarray]:
        """Turn back and grasp again (module doc): the grasp and its configuration."""
        ctx, w, name = self.ctx, self.ctx.world, self.part.name
        pose = w.part_pose(name)
        why = "no turning grasp is within the arm's reach there with the hand free"
        for room, g, q0 in self.next_grasps(pose, r.q)[: tol.SCREW_REGRASP_TRIES]:
            if room < tol.SCREW_MIN_TURN:
                why = f"the best grasp leaves the wrist {room:.3f} turns"
                break
            fo, fg = float(r.finger), float(self.fg[g])
            z = (pose @ self.E[g])[:3, 2]
            try:
                back = ctx.line(straight, q0, fo, -z * tol.APPROACH_DISTANCE,
                                what=f"approach {name} on its thread", node=None)  # fmt: skip
                if not w.is_valid(q0, fo, 0.0) or not self._stroke_free(
                    q0, fo, self._near_contact(fg)
                ):
                    why = f"grasp {g}: the hand collides closing"
                    continue
                transit = ctx.rrt(r.q, back[-1], fo, f"turn back to {name} grasp {g}", None)
            except MotionFailed as exc:
                why = str(exc)
                continue
            r.move("transit", transit)
            r.move("approach", back[::-1])
            p = self.part.grasps
            r.grasp(name, fg, self.E[g], [p.p0[g], p.p1[g]])
            w.attach(name, self.E[g])
            return g, q0
        raise ScrewFailed(f"after {tried} turns: {why}")

    # ---------------------------------------------------------------- the whole thread

    def turn_in(self, rec: StepRecorder) -> tuple[StepRecorder, ScrewReport]:
        """From the recorder of the part's insertion to its thread's start, the steps
        that turn it to s = 0 and leave it there; ScrewFailed naming the thread."""
        ctx, w, name, sc = self.ctx, self.ctx.world, self.part.name, self.screw
        t0 = ctx.clock.elapsed()
        report = ScrewReport(float(sc.turns), str(sc.hand))
        r, grasp = _strip_release(rec, name)
        E0 = np.asarray(grasp["ee_in_part"], dtype=np.float64)
        g = int(np.argmin(np.abs(self.E - E0).reshape(len(self.E), -1).sum(axis=1)))
        w.attach(name, self.E[g])
        self._wind(r, g, float(sc.turns))
        thread = f"{name}'s thread ({sc.hand}-handed, {sc.turns:g} turns of {sc.pitch * 1e3:g} mm)"
        s = sc.turns
        cap = math.ceil(sc.turns / tol.SCREW_MIN_TURN) + 2
        try:
            while len(report.holds) < cap:
                if ctx.clock.expired():
                    raise ScrewFailed(f"{thread}: time limit reached at s = {s:.3f}")
                check = ThreadCheck(
                    w, name, sc, self.home, self.mates, self.E[g], float(self.fg[g])
                )
                # onto the helix exactly first: the format reads s from the axial offset,
                # so an insertion's IK error there would read as a turn
                q0, ok = self.ik.local(self.home @ sc.at(s)[0] @ self.E[g], r.q)
                if not ok or np.abs(q0 - r.q).max() > tol.SCREW_MAX_JOINT_STEP:
                    q0 = r.q
                t = follow(ctx.robot, self.ik, sc, self.home, self.E[g], q0, s, 0.0)
                # the turn stops before its first collision, and before a segment whose
                # middle strays out of the trust band (near a joint limit the steps grow)
                k = check.free(t.path)
                mid = check.off_band((t.path[1:k] + t.path[: k - 1]) / 2.0) if k > 1 else []
                k = min(k, int(mid[0]) + 1) if len(mid) else k
                t = Turn(t.s[:k], t.path[:k], t.hand_in_part)
                if len(t.s) >= 2:
                    path = t.path if q0 is r.q else np.vstack([r.q[None], t.path])
                    self._screw_move(r, path, check)
                    report.holds.append(
                        dict(grasp=int(g), s_from=round(float(t.s[0]), 5),
                             s_to=round(float(t.s[-1]), 5))
                    )  # fmt: skip
                    s = float(t.s[-1])
                elif report.holds:  # a fresh grasp that cannot turn at all
                    raise ScrewFailed(f"{thread}: grasp {g} cannot turn it at s = {s:.3f}")
                if s <= 1e-9:
                    self._let_go(r, g)
                    report.seconds = ctx.clock.elapsed() - t0
                    return r, report
                self._let_go(r, g)
                g, _ = self._regrasp(r, len(report.holds))
            raise ScrewFailed(f"{thread}: more than {cap} holds needed")
        except MotionFailed as exc:
            self._reset()
            raise ScrewFailed(f"{thread}: {exc}") from None
        except ScrewFailed as exc:
            self._reset()
            msg = str(exc)
            raise ScrewFailed(msg if msg.startswith(name) else f"{thread}: {msg}") from None

    def _reset(self) -> None:
        w = self.ctx.world
        if w.held is not None:
            w.detach(w.held)


def screw_part(build, i: int, edge, placed: int, rec: StepRecorder):
    """Part i of ``build`` (a planner.assembly.sequence.Build) along its screw edge: for
    each stored removal from the thread's start, carried there by its regrasp graph
    (``build._plan``), then turned in. (the extended recorder, its ScrewReport) or
    (None, why the last removal failed)."""
    ctx, problem = build.ctx, build.problem
    name = problem.order[i]
    part = problem.parts[name]
    sc = problem.task.screws[name]
    home = build.finals[i]
    start = home @ sc.at(sc.turns)[0]
    mates = [problem.order[j] for j in range(len(problem.order)) if placed >> j & 1]
    turning = np.concatenate([np.asarray(r.grasps, dtype=np.int64) for r in edge.removals])
    why = f"{name}: no stored removal from its thread's start"
    for r in edge.removals:
        d = build.F[:3, :3] @ r.direction
        retracted = start.copy()
        retracted[:3, 3] += r.retract_distance * d
        out = build._plan(i, Goal(retracted, r.grasps, start), placed, rec)
        if out is None:
            why = f"{name}: not carried to its thread's start"
            if build._expired():
                break
            continue
        try:
            return Screwer(ctx, part, sc, home, mates, turning).turn_in(out)
        except ScrewFailed as exc:
            why = str(exc)
            build.chain.pop()
            ctx.world.set_part_pose(name, part.initial)
        if build._expired():
            break
    return None, why
