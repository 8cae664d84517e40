"""Replaying a found, timed plan in MuJoCo (``simulate_plan``): the arm servoed to the
plan's trajectory samples, the fingers closing with the gripper's force, the parts free.

Steps: SIM_TIMESTEP while a part is carried, SIM_TIMESTEP_GRIP while the fingers close
or open, SIM_TIMESTEP_FREE otherwise (graspdb/tolerances.py says why), a whole number of
them per plan sample; the contacts' time constant follows the step (SIM_SOLREF_STEPS).
Time: each move lasts as its trajectory does; between two samples (``dt`` apart) the
servo's reference runs linearly from one to the next, with their finite-difference
velocity as its velocity reference. A grasp, which takes no time in the format, closes
the fingers at the gripper's speed until they press with its grip force, then holds
SIM_GRASP_SETTLE; a release opens them at that speed and holds SIM_RELEASE_SETTLE; the
last step is followed by SIM_END_SETTLE before the final poses are taken.

Measured every plan sample (and every ``dt`` of a grasp or release):
- the held part's slip: its pose in the hand against its pose in the hand when the
  grasp had settled;
- every other part's deviation from where the plan has it (its ``initial`` pose until
  grasped, where the plan's kinematics put it at its release afterwards);
- the gripper's normal forces on the held part, each side;
and at the end each part's error from its ``final`` pose. Deviations are taken at the
part's centre of mass. The plan works when none of these exceeds the thresholds.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from graspdb import tolerances as tol
from graspdb.grippers.gripper import load_gripper
from graspdb.store import Database
from planner.plans.planfile import PlanFileError, pose
from planner.robot.robots import robot_spec
from planner.sim.measure import body_pose, deviation, finger_forces
from planner.sim.plansteps import SimulationError, trajectories
from planner.sim.report import (
    Deviation,
    Failure,
    FingerForces,
    FirstFailure,
    PoseTrack,
    SimReport,
    StepResult,
    Thresholds,
)
from planner.sim.scene import Scene, build_scene

_BAD = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS)


class _Replay:
    """The running simulation of one plan.

    The servo references are actuator states (planner/sim/robot_model.py): a piece of
    motion is a *chunk*, n steps from reference r0 at constant reference velocity, which
    MuJoCo runs in one call; the measures are taken after each chunk (every plan sample).
    """

    def __init__(self, scene: Scene, doc: dict, dt: float) -> None:
        self.sc, self.m = scene, scene.model
        self.d = mujoco.MjData(self.m)
        self.kin = mujoco.MjData(self.m)  # the plan's kinematics (never stepped)
        self.dt = dt
        self.n_sub = self._timestep(tol.SIM_TIMESTEP)
        spec = robot_spec(doc["robot"]["model"])
        self.gripper = load_gripper(spec.gripper)
        self.closing = self.gripper.hand_axes[:, 1]
        g = scene.robot.gains
        self.ff = g.kv / g.kp  # velocity feed-forward through the servo's reference
        self.plan_pose = {
            n: pose(p["initial"], f"parts.{n}.initial") for n, p in doc["parts"].items()
        }
        self.held: str | None = None
        self.asleep: dict[str, tuple[float, float]] = {}  # deviations of sleeping parts
        self.ee_in_part: np.ndarray | None = None
        self.rel0: np.ndarray | None = None
        first = next((s for s in doc["steps"] if s["type"] == "move"), None)
        f0 = float(first["finger"]) if first and "finger" in first else self.gripper.open_value
        self.finger = f0
        q0 = np.asarray(doc["start"], dtype=float)
        self.d.qpos[scene.arm_qpos] = q0
        self.d.qpos[scene.finger_qpos] = f0
        self._equalise()
        self.q = q0
        self.d.act[scene.arm_ref] = q0
        self.d.act[scene.finger_ref] = f0
        self._limit_finger(self.gripper.finger_of(f0))
        mujoco.mj_forward(self.m, self.d)
        self.unstable = False
        self.track = PoseTrack(tol.SIM_POSE_PERIOD)
        self._sample()

    def _timestep(self, h: float) -> int:
        """Set the step for what comes to at most ``h`` [s] (SIM_TIMESTEP while a part is
        carried, SIM_TIMESTEP_GRIP while the fingers move, SIM_TIMESTEP_FREE otherwise),
        a whole number ``n_sub`` of them in a plan sample interval ``dt``; returns n_sub.
        (One step for all the moves of a hold: a change of step changes the contacts'
        stiffness, and the squeezed pads' changing penetration jolted a held part by 2 mm
        and 4 degrees when a lower took a coarser step than its transfer.)"""
        n = max(1, int(np.ceil(self.dt / h - 1e-9)))
        m = self.m
        m.opt.timestep = self.dt / n
        # the contacts and equalities as stiff as the step allows (SIM_SOLREF_STEPS): a
        # held part's creep goes with this time constant (graspdb/tolerances.py)
        m.geom_solref[:, 0] = m.eq_solref[:, 0] = tol.SIM_SOLREF_STEPS * m.opt.timestep
        self.n_sub = n
        return n

    def _equalise(self) -> None:
        """Start the mimic joints where their equalities want them (linear ones)."""
        m, d = self.m, self.d
        for e in range(m.neq):
            if m.eq_type[e] != mujoco.mjtEq.mjEQ_JOINT:
                continue
            a, b = m.jnt_qposadr[m.eq_obj1id[e]], m.jnt_qposadr[m.eq_obj2id[e]]
            c = m.eq_data[e]
            d.qpos[a] = c[0] + c[1] * d.qpos[b]

    # ------------------------------------------------------------------ the hand
    def _drive_torque(self, finger: float) -> float:
        """The driving joint's force [N or N m] with which each pad presses the grip force
        at opening ``finger`` [m]: F |d gap / d q| (virtual work; the mimics follow)."""
        g = self.gripper
        q, h = float(g.joint_value(finger)), 1e-4
        dgap = 2.0 * (float(g.finger_of(q + h)) - float(g.finger_of(q - h))) / (2 * h)
        return self.sc.robot.gains.grip_force * abs(dgap)

    def _limit_finger(self, finger: float) -> float:
        tau = self._drive_torque(finger)
        self.m.actuator_forcerange[self.sc.finger_act] = [-tau, tau]
        return tau

    def _closing_sign(self) -> float:
        g = self.gripper
        return float(np.sign(float(g.joint_value(0.001)) - float(g.joint_value(g.max_finger))))

    # ------------------------------------------------------------------ stepping
    def _feedforward(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """(7,) the arm's inertial torques M(q) a [N m] for reference q, a (its links only;
        their weight is compensated already, Coriolis terms are left to the servo),
        clipped to the effort limits."""
        k, m, sc = self.kin, self.m, self.sc
        k.qpos[sc.arm_qpos] = q
        mujoco.mj_kinematics(m, k)
        mujoco.mj_comPos(m, k)
        mujoco.mj_crb(m, k)
        acc = np.zeros(m.nv)
        acc[sc.arm_dof] = a
        out = np.zeros(m.nv)
        mujoco.mj_mulM(m, k, out, acc)
        eff = sc.robot.gains.effort
        return np.clip(out[sc.arm_dof], -eff, eff)

    def _chunk(self, n, arm0, arm_rate, f0, f_rate, tau, rec: StepResult) -> None:
        """``n`` steps from arm references arm0 (7,) [rad] at arm_rate (7,) [rad/s] and
        finger reference f0 at f_rate (the driving joint's units, per s), with
        feed-forward arm torques tau (7,) [N m] (None: zero); then the measures."""
        d, sc = self.d, self.sc
        d.act[sc.arm_ref] = arm0
        d.ctrl[sc.arm_act] = arm_rate
        d.act[sc.finger_ref] = f0
        d.ctrl[sc.finger_act] = f_rate
        d.qfrc_applied[sc.arm_dof] = 0.0 if tau is None else tau
        mujoco.mj_step(self.m, d, n)
        self._measure(rec)

    def _sample(self) -> None:
        """The parts' poses now, into the track (position, unit quaternion wxyz)."""
        self.track.t.append(float(self.d.time))
        for name, part in self.sc.parts.items():
            row = [*map(float, self.d.xpos[part.body]), *map(float, self.d.xquat[part.body])]
            self.track.parts.setdefault(name, []).append(row)

    def _measure(self, rec: StepResult) -> None:
        d, sc = self.d, self.sc
        if any(d.warning[w].number for w in _BAD) or not np.isfinite(d.qpos).all():
            self.unstable = True
            return
        if d.time >= self.track.t[-1] + self.track.period - 1e-9:
            self._sample()
        for name, part in sc.parts.items():
            if name == self.held:
                H = body_pose(d, sc.ee_body)
                rec.slip.add(*deviation(H @ self.rel0, body_pose(d, part.body), part.com))
                if rec.forces is not None:
                    rec.forces.samples.append(finger_forces(sc, d, part, self.closing))
                continue
            # a part asleep (MuJoCo's island sleeping) has not moved since it was last
            # measured asleep: its deviation is the one measured then
            dev = self.asleep.get(name) if not d.body_awake[part.body] else None
            if dev is None:
                dev = deviation(self.plan_pose[name], body_pose(d, part.body), part.com)
                if not d.body_awake[part.body]:
                    self.asleep[name] = dev
                else:
                    self.asleep.pop(name, None)
            rec.unheld.setdefault(name, Deviation()).add(*dev)

    def _hold(self, seconds: float, rec: StepResult) -> None:
        """Hold the arm and the finger reference still for ``seconds``."""
        n = max(1, int(round(seconds / self.m.opt.timestep / self.n_sub)))
        f = float(self.d.act[self.sc.finger_ref])
        for _ in range(n):
            self._chunk(self.n_sub, self.q, 0.0, f, 0.0, None, rec)
            if self.unstable:
                return

    def _fingers(self, f_from: float, f_to: float, then: float, settle: float, rec) -> None:
        """Move the pads from f_from to f_to [m] at the gripper's speed (the reference
        piecewise linear in the driving joint, a piece per plan sample), then hold the
        finger reference ``then`` (a joint value) for ``settle`` s."""
        g, ts, n_sub = self.gripper, self.m.opt.timestep, self.n_sub
        n = max(n_sub, int(np.ceil(abs(f_to - f_from) / self.sc.robot.gains.close_speed / ts)))
        ends = np.unique(np.r_[np.arange(0, n, n_sub), n])  # chunk boundaries [steps]
        ref = np.asarray(g.joint_value(f_from + (f_to - f_from) * ends / n), dtype=float)
        for i in range(len(ends) - 1):
            k = int(ends[i + 1] - ends[i])
            self._chunk(k, self.q, 0.0, ref[i], (ref[i + 1] - ref[i]) / (k * ts), None, rec)
            if self.unstable:
                return
        k = max(n_sub, int(round(settle / ts)))
        left = int(np.ceil((n + k) / n_sub)) * n_sub - n
        while left > 0 and not self.unstable:
            c = left % n_sub or n_sub  # back on the plan's sample grid first
            self._chunk(c, self.q, 0.0, then, 0.0, None, rec)
            left -= c

    def move(self, P: np.ndarray, dt: float, rec: StepResult) -> None:
        self.dt = dt
        n = self._timestep(tol.SIM_TIMESTEP_FREE if self.held is None else tol.SIM_TIMESTEP)
        dq = np.diff(P, axis=0)  # (m - 1, 7)
        V = dq / dt  # (m - 1, 7) each interval's reference velocity
        f = float(self.d.act[self.sc.finger_ref])
        # computed-torque feed-forward at each interval's midpoint: the interval's
        # velocity, the mean of the accelerations at its two samples
        vel = np.vstack([np.zeros(7), V, np.zeros(7)])  # (m + 1, 7), at rest at the ends
        acc = np.diff(vel, axis=0) / dt  # (m, 7) at the samples
        mid = 0.5 * (P[:-1] + P[1:])
        for k in range(len(dq)):
            tau = self._feedforward(mid[k], V[k], 0.5 * (acc[k] + acc[k + 1]))
            self._chunk(n, P[k] + V[k] * self.ff, V[k], f, 0.0, tau, rec)
            if self.unstable:
                break
        self.q = P[-1]
        if self.held is not None:
            self.plan_pose[self.held] = self._plan_ee(P[-1]) @ np.linalg.inv(self.ee_in_part)

    def _plan_ee(self, q: np.ndarray) -> np.ndarray:
        self.kin.qpos[self.sc.arm_qpos] = q
        mujoco.mj_kinematics(self.m, self.kin)
        return body_pose(self.kin, self.sc.ee_body)

    def grasp(self, part: str, finger: float, ee_in_part: np.ndarray, rec: StepResult) -> None:
        g = self.gripper
        self._timestep(tol.SIM_TIMESTEP_GRIP)
        f_contact = float(g.finger_of(finger))
        tau = self._limit_finger(f_contact)
        kp = self.m.actuator_gainprm[self.sc.finger_act, 0]
        squeeze = float(finger) + self._closing_sign() * 2.0 * tau / kp  # saturates the servo
        self._fingers(
            float(g.finger_of(self.finger)), f_contact, squeeze, tol.SIM_GRASP_SETTLE, rec
        )
        self.finger = float(finger)
        self.held, self.ee_in_part = part, ee_in_part
        self.asleep.clear()
        H = body_pose(self.d, self.sc.ee_body)
        self.rel0 = np.linalg.inv(H) @ body_pose(self.d, self.sc.parts[part].body)

    def release(self, finger: float, rec: StepResult) -> None:
        g = self.gripper
        self.held = None
        self.asleep.clear()
        self._timestep(tol.SIM_TIMESTEP_GRIP)
        self._fingers(
            float(g.finger_of(self.finger)),
            float(g.finger_of(finger)),
            float(finger),
            tol.SIM_RELEASE_SETTLE,
            rec,
        )
        self.finger = float(finger)

    def settle(self, seconds: float, rec: StepResult) -> None:
        self._timestep(tol.SIM_TIMESTEP_FREE)
        self._hold(seconds, rec)


def simulate_plan(
    doc: dict,
    db: Database,
    *,
    thresholds: Thresholds | None = None,
    seed: int = 0,
    where: str = "<plan>",
    target_realtime_factor: float | None = None,
) -> SimReport:
    """Replay found plan ``doc`` (a ``graspdb-plan/1`` or ``/2`` document) in MuJoCo, its
    parts' pieces from ``db``. SimulationError (or PlanFileError) for a plan that is not
    found or not timed; TaskError for an unknown robot. MuJoCo is deterministic: ``seed``
    is recorded, nothing is drawn."""
    th = thresholds or Thresholds(tol.SIM_POS_TOL, tol.SIM_ANG_TOL)
    trajs = trajectories(doc, where)
    threaded = [n for n, p in doc["task"].get("parts", {}).items() if "screw" in p]
    if threaded:  # the pieces overlap on the helix by the thread's depth: no physics there
        raise SimulationError(
            f"{where}: part {threaded[0]} is threaded (screw): threads are not simulated"
        )
    dts = [float(st["trajectory"]["dt"]) for st in doc["steps"] if st["type"] == "move"]
    if not dts or min(dts) <= 0:
        raise SimulationError(f"{where}: the plan has no timed move")
    t_build = time.perf_counter()
    scene = build_scene(doc, db)
    rp = _Replay(scene, doc, dts[0])
    fine_step = float(rp.m.opt.timestep)
    build_s = time.perf_counter() - t_build
    t0, c0 = time.perf_counter(), time.process_time()
    steps: list[StepResult] = []
    for i, (st, P) in enumerate(zip(doc["steps"], trajs, strict=True)):
        rec = StepResult(
            i, st["type"], st.get("label"), st.get("part") or st.get("holding"), rp.d.time
        )
        if st["type"] == "move":
            held = st.get("holding")
            if held != rp.held:
                raise SimulationError(f"{where}: step {i} holds {held!r}, the hand {rp.held!r}")
            if held:
                rec.held, rec.slip, rec.forces = held, Deviation(), FingerForces()
            rp.move(P, float(st["trajectory"]["dt"]), rec)
        elif st["type"] == "grasp":
            if rp.held is not None:
                raise SimulationError(f"{where}: step {i} grasps while holding {rp.held}")
            rp.grasp(
                st["part"], st["finger"], pose(st["ee_in_part"], f"steps[{i}].ee_in_part"), rec
            )
        else:
            rp.release(st["finger"], rec)
        rec.t1 = rp.d.time
        steps.append(rec)
        if rp.unstable:
            break
    end = StepResult(len(steps), "settle", "end", None, rp.d.time)
    if not rp.unstable:
        rp.settle(tol.SIM_END_SETTLE, end)
    end.t1 = rp.d.time
    if not rp.unstable and rp.track.t[-1] < rp.d.time:
        rp._sample()  # the final state
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    final = {}
    for name, part in scene.parts.items():
        F = pose(doc["parts"][name]["final"], f"parts.{name}.final")
        final[name] = Deviation()
        final[name].add(*deviation(F, body_pose(rp.d, part.body), part.com))
    failure = _first_failure(steps, end, final, th, rp.unstable, doc)
    parts = {
        n: {"mass_kg": round(p.mass, 6), "density": p.density, "friction": p.friction}
        for n, p in scene.parts.items()
    }
    return SimReport(
        plan=where,
        robot=doc["robot"]["model"],
        thresholds=th,
        timestep=fine_step,
        timestep_free=rp.dt / max(1, int(np.ceil(rp.dt / tol.SIM_TIMESTEP_FREE - 1e-9))),
        timestep_grip=rp.dt / max(1, int(np.ceil(rp.dt / tol.SIM_TIMESTEP_GRIP - 1e-9))),
        seed=seed,
        steps=steps,
        final=final,
        parts=parts,
        sim_seconds=float(rp.d.time),
        wall_seconds=wall,
        cpu_seconds=cpu,
        build_seconds=build_s,
        failure=failure,
        target_realtime_factor=target_realtime_factor,
        poses=rp.track,
    )


def _first_failure(steps, end, final, th, unstable, doc) -> FirstFailure | None:
    if unstable:
        last = steps[-1]
        return FirstFailure(last.index, last.part or "-", Failure.UNSTABLE, Deviation())
    for rec in [*steps, end]:
        if rec.slip is not None and rec.slip.beyond(th):
            return FirstFailure(rec.index, rec.held, Failure.SLIP, rec.slip)
        for name, dev in rec.unheld.items():
            if dev.beyond(th):
                return FirstFailure(rec.index if rec is not end else -1, name, Failure.MOVED, dev)
    for name, dev in final.items():
        if dev.beyond(th):
            last = max((i for i, s in enumerate(doc["steps"]) if s.get("part") == name), default=-1)
            return FirstFailure(last, name, Failure.FINAL, dev)
    return None


__all__ = ["PlanFileError", "SimulationError", "simulate_plan"]
