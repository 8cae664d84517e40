"""Replaying a found, timed plan in MuJoCo (``simulate_plan``): the arm servoed to the
plan's trajectory samples, the fingers closing with the gripper's force, the parts free.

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
from graspdb.errors import PlanningError
from graspdb.gripper import load_gripper
from graspdb.store import Database
from planner.robots import robot_spec
from planner.sim.measure import body_pose, deviation, finger_forces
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
from planner.viz.planfile import PlanFileError, pose, require_found

_BAD = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS)


class SimulationError(PlanningError):
    """A plan that cannot be replayed (no trajectories, malformed steps)."""


def _trajectories(doc: dict, where: str) -> list[np.ndarray | None]:
    """Each step's trajectory positions (m, 7) (None for grasps and releases)."""
    require_found(doc, "motion to simulate", where)
    steps = doc.get("steps")
    if not isinstance(steps, list) or not steps:
        raise SimulationError(f"{where}: the plan has no steps")
    out = []
    for i, st in enumerate(steps):
        kind = st.get("type") if isinstance(st, dict) else None
        if kind in ("grasp", "release"):
            if st.get("part") not in doc["parts"] or "finger" not in st:
                raise SimulationError(f"{where}: step {i} ({kind}) names no known part or finger")
            out.append(None)
            continue
        if kind != "move":
            raise SimulationError(f"{where}: step {i} is not a move, grasp or release")
        tr = st.get("trajectory")
        if not isinstance(tr, dict) or "positions" not in tr or "dt" not in tr:
            raise SimulationError(
                f"{where}: step {i} ({st.get('label')}) has no trajectory: only timed plans "
                "can be simulated (graspdb plan times every plan it finds)"
            )
        P = np.asarray(tr["positions"], dtype=float)
        if P.ndim != 2 or P.shape[1] != 7 or len(P) < 2 or not np.isfinite(P).all():
            raise SimulationError(f"{where}: step {i}: trajectory.positions is not (m >= 2, 7)")
        out.append(P)
    return out


class _Replay:
    """The running simulation of one plan."""

    def __init__(self, scene: Scene, doc: dict, dt: float) -> None:
        self.sc, self.m = scene, scene.model
        self.d = mujoco.MjData(self.m)
        self.kin = mujoco.MjData(self.m)  # the plan's kinematics (never stepped)
        self.n_sub = max(1, int(np.ceil(dt / tol.SIM_TIMESTEP - 1e-9)))
        self.m.opt.timestep = dt / self.n_sub
        spec = robot_spec(doc["robot"]["model"])
        self.gripper = load_gripper(spec.gripper)
        self.closing = self.gripper.hand_axes[:, 1]
        g = scene.robot.gains
        self.ff = g.kv / g.kp  # velocity feed-forward through the servo's reference
        self.plan_pose = {
            n: pose(p["initial"], f"parts.{n}.initial") for n, p in doc["parts"].items()
        }
        self.held: str | None = None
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
        self.d.ctrl[scene.arm_act] = q0
        self.d.ctrl[scene.finger_act] = f0
        self._limit_finger(self.gripper.finger_of(f0))
        mujoco.mj_forward(self.m, self.d)
        self.unstable = False
        self.track = PoseTrack(tol.SIM_POSE_PERIOD)
        self._sample()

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

    def _run(self, C: np.ndarray, F: np.ndarray, rec: StepResult, T=None) -> None:
        """Step with arm controls C (n, 7), finger controls F (n,) and feed-forward arm
        torques T (n // n_sub, 7) (one per sample interval; None: zero), measuring every
        ``n_sub`` steps."""
        m, d, sc = self.m, self.d, self.sc
        d.qfrc_applied[:] = 0.0
        for j in range(len(C)):
            if T is not None and j % self.n_sub == 0:
                d.qfrc_applied[sc.arm_dof] = T[j // self.n_sub]
            d.ctrl[sc.arm_act] = C[j]
            d.ctrl[sc.finger_act] = F[j]
            mujoco.mj_step(m, d)
            if (j + 1) % self.n_sub == 0:
                self._measure(rec)
                if self.unstable:
                    return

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
            P = body_pose(d, part.body)
            if name == self.held:
                H = body_pose(d, sc.ee_body)
                rec.slip.add(*deviation(H @ self.rel0, P, part.com))
                if rec.forces is not None:
                    rec.forces.samples.append(finger_forces(sc, d, part, self.closing))
            else:
                rec.unheld.setdefault(name, Deviation()).add(
                    *deviation(self.plan_pose[name], P, part.com)
                )

    def _hold(self, seconds: float) -> tuple[np.ndarray, np.ndarray]:
        n = max(self.n_sub, int(round(seconds / self.m.opt.timestep / self.n_sub)) * self.n_sub)
        return np.tile(self.q, (n, 1)), np.full(n, self.d.ctrl[self.sc.finger_act])

    def _fingers(self, f_from: float, f_to: float, then: float, settle: float):
        """Controls moving the pads from f_from to f_to [m] at the gripper's speed, then
        holding the finger control ``then`` (a joint value) for ``settle`` s."""
        g, ts = self.gripper, self.m.opt.timestep
        n = max(self.n_sub, int(np.ceil(abs(f_to - f_from) / self.sc.robot.gains.close_speed / ts)))
        f = np.asarray(g.joint_value(np.linspace(f_from, f_to, n)), dtype=float)
        k = max(self.n_sub, int(round(settle / ts)))
        n_all = int(np.ceil((n + k) / self.n_sub)) * self.n_sub
        F = np.concatenate([f, np.full(n_all - n, then)])
        return np.tile(self.q, (n_all, 1)), F

    def move(self, P: np.ndarray, dt: float, rec: StepResult) -> None:
        n = max(1, int(round(dt / self.m.opt.timestep)))
        s = np.arange(1, n + 1) / n  # (n,) fractions of each sample interval
        dq = np.diff(P, axis=0)  # (m - 1, 7)
        R = (P[:-1, None, :] + s[None, :, None] * dq[:, None, :]).reshape(-1, 7)
        V = np.repeat(dq / dt, n, axis=0)
        C = R + V * self.ff
        F = np.full(len(C), self.d.ctrl[self.sc.finger_act])
        # computed-torque feed-forward at each interval's midpoint: the interval's
        # velocity, the mean of the accelerations at its two samples
        vel = np.vstack([np.zeros(7), dq / dt, np.zeros(7)])  # (m + 1, 7), at rest at the ends
        acc = np.diff(vel, axis=0) / dt  # (m, 7) at the samples
        mid = 0.5 * (P[:-1] + P[1:])
        T = np.array(
            [
                self._feedforward(mid[k], dq[k] / dt, 0.5 * (acc[k] + acc[k + 1]))
                for k in range(len(dq))
            ]
        )
        self._run(C, F, rec, T)
        self.q = P[-1]
        if self.held is not None:
            self.plan_pose[self.held] = self._plan_ee(P[-1]) @ np.linalg.inv(self.ee_in_part)

    def _plan_ee(self, q: np.ndarray) -> np.ndarray:
        self.kin.qpos[self.sc.arm_qpos] = q
        mujoco.mj_kinematics(self.m, self.kin)
        return body_pose(self.kin, self.sc.ee_body)

    def grasp(self, part: str, finger: float, ee_in_part: np.ndarray, rec: StepResult) -> None:
        g = self.gripper
        f_contact = float(g.finger_of(finger))
        tau = self._limit_finger(f_contact)
        kp = self.m.actuator_gainprm[self.sc.finger_act, 0]
        squeeze = float(finger) + self._closing_sign() * 2.0 * tau / kp  # saturates the servo
        C, F = self._fingers(
            float(g.finger_of(self.finger)), f_contact, squeeze, tol.SIM_GRASP_SETTLE
        )
        self._run(C, F, rec)
        self.finger = float(finger)
        self.held, self.ee_in_part = part, ee_in_part
        H = body_pose(self.d, self.sc.ee_body)
        self.rel0 = np.linalg.inv(H) @ body_pose(self.d, self.sc.parts[part].body)

    def release(self, finger: float, rec: StepResult) -> None:
        g = self.gripper
        self.held = None
        C, F = self._fingers(
            float(g.finger_of(self.finger)),
            float(g.finger_of(finger)),
            float(finger),
            tol.SIM_RELEASE_SETTLE,
        )
        self._run(C, F, rec)
        self.finger = float(finger)

    def settle(self, seconds: float, rec: StepResult) -> None:
        self._run(*self._hold(seconds), rec)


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
    trajs = _trajectories(doc, where)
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
    build_s = time.perf_counter() - t_build
    t0 = time.perf_counter()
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
    wall = time.perf_counter() - t0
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
        timestep=float(rp.m.opt.timestep),
        seed=seed,
        steps=steps,
        final=final,
        parts=parts,
        sim_seconds=float(rp.d.time),
        wall_seconds=wall,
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
