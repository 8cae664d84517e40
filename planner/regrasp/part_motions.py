"""The motions along one part's regrasp-graph path, hold by hold, and the finger checks.

``PartMotions`` turns a fully evaluated path of a part's regrasp graph
(``planner.regrasp.part_planner``) into steps: for every hold, transit, approach, grasp, lift,
transfer, lower or insert, release and retreat, with the fingers' strokes checked
continuously (``Fingers``, which the circles' evaluation shares). Each is given what it
reads: the query's context, the part, its goal and its grasps as the hand takes them
(``HandGrasps``); what a ``PartMotions`` keeps is its own (``narrow``: how narrow the last
release left the hand where a grasp failed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspdb import tolerances as tol
from graspdb.grippers.gripper import Gripper
from graspdb.grippers.hand import open_finger
from planner.plans.plan import StepRecorder
from planner.query.context import Context
from planner.query.problem import PartData
from planner.regrasp.graph import Circle, Layer, MotionFailed, path_holds
from planner.world.collision import World
from planner.world.motion import cartesian, densify, straight


@dataclass(frozen=True)
class HandGrasps:
    """A part's stored grasps as the query's hand takes them, (G,) arrays by grasp index:
    quality;  hand_in_part (G, 4, 4);  finger : the joint value closed on the part;
    f_pre : the opening each grasp was built with (the hand approaches and lets go with
    it)."""

    quality: np.ndarray
    hand_in_part: np.ndarray
    finger: np.ndarray
    f_pre: np.ndarray

    @classmethod
    def of(cls, part: PartData, gripper: Gripper) -> HandGrasps:
        g = part.grasps
        # the joint values are a pure function of the gripper and the widths: kept per
        # process (a linkage's inversion over a part's thousands of grasps is 10 ms)
        key = (id(gripper), g.width.tobytes(), np.asarray(g.clearance).tobytes())
        hit = _JOINT_VALUES.get(key)
        if hit is None or hit[0] is not gripper:
            finger = gripper.joint_value(g.width / 2)
            f_pre = gripper.joint_value(open_finger(g.width, gripper, g.clearance))
            for a in (finger, f_pre):
                a.setflags(write=False)
            if len(_JOINT_VALUES) >= _JOINT_VALUES_KEPT:
                _JOINT_VALUES.pop(next(iter(_JOINT_VALUES)))
            hit = _JOINT_VALUES[key] = (gripper, finger, f_pre)
        return cls(quality=g.quality, hand_in_part=g.hand_in_part, finger=hit[1], f_pre=hit[2])


# (gripper id, widths, clearances) -> (the gripper, held so that its id stays its own,
# finger (G,), f_pre (G,)); the oldest dropped first
_JOINT_VALUES: dict[tuple, tuple] = {}
_JOINT_VALUES_KEPT = 64


class Fingers:
    """The finger-stroke checks at a configuration, in the query's world with its gripper
    (the part where the world has it)."""

    def __init__(self, world: World, gripper: Gripper):
        self.world, self.gripper = world, gripper

    def stroke_collision(self, q: np.ndarray, f_from: float, f_to: float) -> float | None:
        """The first finger value at which the fingers collide while moving from f_from
        to f_to at q (f_from excluded, f_to included), or None if they move freely.

        Continuous, as the builder's swept check: the stroke (in joint values) is cut
        into pieces in which no finger point moves more than 2 FINGER_SWEEP_MARGIN
        (``gripper.point_speed``: 1 m/m for sliding fingers, the 2F-85's links swing
        faster than its pads close); a piece whose middle is clear of everything by
        FINGER_SWEEP_MARGIN is free all along; a piece that is not is checked in steps
        of FINGER_CHECK_STEP of point motion (the checker's resolution) with no margin.
        """
        w, m = self.world, tol.FINGER_SWEEP_MARGIN
        speed = self.gripper.point_speed
        a0, b0 = float(f_from), float(f_to)  # joint values
        n = max(1, math.ceil(speed * abs(b0 - a0) / (2 * m) - 1e-9))
        for k in range(n):
            a, b = a0 + (b0 - a0) * k / n, a0 + (b0 - a0) * (k + 1) / n
            if w.is_valid(q, (a + b) / 2, m):
                continue
            steps = max(1, math.ceil(speed * abs(b - a) / tol.FINGER_CHECK_STEP - 1e-9))
            for s in range(1, steps + 1):
                f = a + (b - a) * s / steps
                if not w.is_valid(q, f, 0.0):
                    return f
        return None

    def near_contact(self, f_grasp: float) -> float:
        """The finger value GRASP_CLOSED_EPS short of the contacts (towards open)."""
        g = self.gripper
        return float(g.joint_value(g.finger_of(f_grasp) + tol.GRASP_CLOSED_EPS))

    def closing_free(self, q: np.ndarray, f_from: float, f_grasp: float) -> bool:
        """The fingers can close from f_from to just short of the part at q (part in place)."""
        return self.stroke_collision(q, f_from, self.near_contact(f_grasp)) is None

    def check_free(self, q, f_from, f_to, node, what) -> None:
        """MotionFailed at ``node`` when the fingers collide moving from f_from to f_to."""
        f = self.stroke_collision(q, f_from, f_to)
        if f is not None:
            raise MotionFailed(f"{what}: fingers collide at finger {f:.4f}", node)


class PartMotions:
    """The motions along one part's paths.

    ctx : the query's context;  part : the part;  goal : its goal
    (``planner.regrasp.part_planner.Goal``);  grasps : its ``HandGrasps``;  fingers : the
    finger checks
    """

    def __init__(self, ctx: Context, part: PartData, goal, grasps: HandGrasps, fingers: Fingers):
        self.ctx, self.part, self.goal, self.fingers = ctx, part, goal, fingers
        self.hand_in_part, self.finger, self.f_pre = (
            grasps.hand_in_part,
            grasps.finger,
            grasps.f_pre,
        )
        self.narrow: float | None = None  # a grasp failed: the hand left this narrow
        self._first_hold_steps = -1  # steps recorded before this part's first hold (execute)

    def _grasp_q(self, c: Circle, g: int, pose: np.ndarray) -> np.ndarray:
        """The node's configuration, refined to the part's actual pose."""
        q0 = c.valid[g]
        q, ok = self.ctx.ik.local(pose @ self.hand_in_part[g], q0)
        return q if ok else q0

    def execute(
        self, rec: StepRecorder, path: list[tuple[str, int]], circles: dict[str, Circle]
    ) -> StepRecorder:
        """Plan the motions along a graph path (``circles``: the graph's, by key); the world
        ends in the new state.

        On failure the world is restored and MotionFailed names the node to take out.
        """
        part, w = self.part, self.ctx.world
        r = rec.copy()
        self._first_hold_steps = len(r.steps)
        pose0 = w.part_pose(part.name)
        try:
            for g, kf, kt in path_holds(path):
                self._hold(r, g, circles[kf], circles[kt])
        except BaseException:
            if w.held == part.name:
                w.detach(part.name)
            w.set_part_pose(part.name, pose0)
            raise
        return r

    def _approach_opening(self, r: StepRecorder, g: int, q_g: np.ndarray, c: Circle) -> float:
        """The finger value the hand approaches grasp ``g`` with (a move's finger changes
        only at grasps and releases). The hand wants the grasp's own pre-grasp opening: the
        first move may start with it; else the last release opens that far if it can (its
        fingers and its retreat still free). When the hand stays narrower or wider than
        that, the grasp is checked again at the opening it has. ``c``: the grasp's circle."""
        gr, w = self.ctx.gripper, self.ctx.world
        node = (c.key, g)
        want, cur = float(self.f_pre[g]), float(r.finger)
        if not r.steps:
            r.finger = want
            if not w.is_valid(r.q, want, 0.0):
                raise MotionFailed(f"start: the hand at opening {want:.4f} collides", node)
            return want
        blocked = None  # the opening at which the last release's fingers hit something
        if gr.finger_of(want) > gr.finger_of(cur) + 1e-12:
            q_rel = self._last_release_q(r)
            blocked = None if q_rel is None else self.fingers.stroke_collision(q_rel, cur, want)
            if q_rel is not None and blocked is None:
                trial = r.copy()
                since = trial.widen_release(want)
                if all(w.is_valid(q, want, 0.0) for q in densify(since)):
                    r.steps, r.finger = trial.steps, trial.finger
                    return want
        f = float(r.finger)
        if abs(f - want) > 1e-12:  # evaluated at its own opening: check at this one
            hit = self.fingers.stroke_collision(
                q_g, f, self.fingers.near_contact(float(self.finger[g]))
            )
            if not w.is_valid(q_g, f, 0.0) or hit is not None:
                also = self._cannot_open_for(r, c, g, f, blocked)
                self.narrow = f  # the hand the last release left is too narrow here
                raise MotionFailed(
                    f"grasp {g}: the hand opened to {f:.4f} collides", node, also=also
                )
        return f

    def _cannot_open_for(
        self, r: StepRecorder, c: Circle, g0: int, f: float, blocked: float | None
    ) -> tuple[tuple[str, int], ...]:
        """The other grasps of circle ``c`` than ``g0`` that fail for the same reason, when this is
        the part's first hold (the steps before it are the same on every path): the last
        release cannot open as far as they want (the stroke that hit at ``blocked`` would
        pass through it, and the hand widens only at a release), and the hand, left at
        ``f``, is narrower than the part where they hold it: its fingers would be in the
        part. Both are sure, so they need no motion of their own."""
        if blocked is None or len(r.steps) != self._first_hold_steps:
            return ()
        o = self.ctx.gripper.finger_of
        o_block, o_f = o(blocked), o(f)
        return tuple(
            (c.key, g)
            for g in c.valid
            if g != g0 and o(float(self.f_pre[g])) >= o_block and o_f < o(float(self.finger[g]))
        )

    def _insertion(self, q_ret, fg, retracted, E, what, node):
        """The insertion from configuration ``q_ret`` (the part at its ``retracted`` pose
        (4, 4), held with hand-in-part ``E``) to the assembled pose: (insert path, the
        lower path after it or None).

        An insertion that is not downward (its direction within INSERT_GAP_MAX_SLOPE of
        the horizontal) slides the part along a face that will support it: done flush,
        the part's least sag in the hand catches that face's edge and drags the unheld
        base. So the part is raised INSERT_GAP at the retracted pose, inserted with that
        gap above its support, then lowered onto it; where that collides (a hole too
        tight for the gap), the flush insertion."""
        ctx, to = self.ctx, self.goal.insert_to
        out = retracted[:3, 3] - to[:3, 3]  # the insertion's direction, reversed
        out = out / max(float(np.linalg.norm(out)), 1e-12)
        if out[2] < math.sin(tol.INSERT_GAP_MAX_SLOPE):
            up = np.array([0.0, 0.0, tol.INSERT_GAP])
            raised = to.copy()
            raised[:3, 3] += up
            try:
                rise = ctx.line(straight, q_ret, fg, up, what=what, node=node)
                slide = ctx.line(cartesian, rise[-1], fg, raised @ E, what=what, node=node)
                down = ctx.line(straight, slide[-1], fg, -up, what=what, node=node)
            except MotionFailed:
                pass
            else:
                return np.vstack([rise, slide[1:]]), down
        return ctx.line(cartesian, q_ret, fg, to @ E, what=what, node=node), None

    def _hand_clear(self, q: np.ndarray, finger: float, what: str, node) -> None:
        """MotionFailed unless the hand, holding the part at its assembled configuration
        ``q`` [rad] with the fingers at ``finger`` [m], clears every other part by
        INSERT_HAND_CLEARANCE. Closer, a finger slides along the mated part as the held
        part goes in, and the least error of the part in the hand or of the mate where
        it was put drags the mate (graspdb/tolerances.py)."""
        w = self.ctx.world
        parts = set(w.parts)
        margin = tol.INSERT_HAND_CLEARANCE + w.contact_tol  # the pairs' margin less it
        near = [
            p
            for p in w.collisions(q, finger, margin)
            if len(parts.intersection(p)) == 1 and w.held not in p
        ]
        if near:
            raise MotionFailed(
                f"{what}: the hand ends within {tol.INSERT_HAND_CLEARANCE * 1e3:g} mm of "
                f"part {parts.intersection(near[0]).pop()} ({near[0][0]} - {near[0][1]})",
                node,
            )

    @staticmethod
    def _last_release_q(r: StepRecorder) -> np.ndarray | None:
        """The arm's configuration at the recorder's last release (None if it has none)."""
        steps = r.steps
        last = max((k for k, s in enumerate(steps) if s["type"] == "release"), default=None)
        if last is None:
            return None
        moves = [s for s in steps[last + 1 :] if s["type"] == "move"]
        return np.asarray(moves[0]["path"][0]) if moves else r.q.copy()

    def _hold(self, r: StepRecorder, g: int, cf: Circle, ct: Circle) -> None:
        """One hold: transit, approach, grasp, lift, transfer, lower or insert, release,
        retreat. The straight moves (cheap, and where most holds fail) are planned
        first; the two RRTConnect motions only once everything else has worked. (One
        function: the hold's steps share the world's state changes in this order.)"""
        ctx, part, w = self.ctx, self.part, self.ctx.world
        fg, f_rel = float(self.finger[g]), float(self.f_pre[g])
        E = self.hand_in_part[g]
        nf, nt = (cf.key, g), (ct.key, g)
        here = w.part_pose(part.name)
        q_g = self._grasp_q(cf, g, here)
        fo = self._approach_opening(r, g, q_g, cf)
        z = (here @ E)[:3, 2]  # the hand's approach axis in the world
        # Empty hand, the part where it is.
        what = f"approach {part.name} at {cf.key} grasp {g}"
        back = ctx.line(straight, q_g, fo, -z * tol.APPROACH_DISTANCE, what=what, node=nf)
        approach = back[::-1]
        self.fingers.check_free(q_g, fo, self.fingers.near_contact(fg), nf, f"grasp {part.name}")
        # Holding it.
        w.attach(part.name, E)
        up = np.array([0, 0, tol.LIFT_DISTANCE])
        lift = ctx.line(straight, q_g, fg, up, what=f"lift {part.name} from {cf.key}", node=nf)
        settle = None  # the insertion's last move down onto its support, if any
        if ct.layer is Layer.GOAL and self.goal.insert_to is not None:
            what = f"insert {part.name} with grasp {g}"
            arrive, settle = self._insertion(ct.valid[g], fg, ct.pose, E, what, nt)
            self._hand_clear((arrive if settle is None else settle)[-1], fg, what, nt)
            label, to = "insert", f"{cf.key} -> retracted"
        else:
            q_dst = self._grasp_q(ct, g, ct.pose)
            what = f"lower {part.name} to {ct.key}"
            arrive = ctx.line(straight, q_dst, fg, up, what=what, node=nt)[::-1]
            label, to = "lower", f"{cf.key} -> {ct.key}"
        # Released at its destination, the hand opened as far as the grasp was built with.
        q_end = (arrive if settle is None else settle)[-1]
        w.detach(part.name, q_end)
        fingers = self.fingers
        fingers.check_free(q_end, fingers.near_contact(fg), f_rel, nt, f"release {part.name}")
        if not w.is_valid(q_end, f_rel, 0.0):
            raise MotionFailed(
                f"release {part.name} at {ct.key}: open hand collides "
                f"({w.collisions(q_end, f_rel, 0.0)})",
                nt,
            )
        z_end = w.robot.fk(q_end)[:3, 2]
        what = f"retreat from {part.name} at {ct.key}"
        back = -z_end * tol.APPROACH_DISTANCE
        retreat = ctx.line(straight, q_end, f_rel, back, what=what, node=nt)
        released = w.part_pose(part.name)
        # Now the sampled motions: to the part (empty hand), then carrying it.
        w.set_part_pose(part.name, here)
        transit = ctx.rrt(r.q, approach[0], fo, f"transit to {part.name} at {cf.key}", nf)
        w.attach(part.name, E)
        transfer = ctx.rrt(lift[-1], arrive[0], fg, f"transfer {part.name} {to}", nt)
        w.detach(part.name, q_end)
        w.set_part_pose(part.name, released)
        r.move("transit", transit)
        r.move("approach", approach)
        r.grasp(part.name, fg, E, [part.grasps.p0[g], part.grasps.p1[g]])
        r.move("lift", lift)
        r.move("transfer", transfer)
        r.move(label, arrive)
        if settle is not None:
            r.move("lower", settle)
        r.release(part.name, f_rel)
        r.move("retreat", retreat)
