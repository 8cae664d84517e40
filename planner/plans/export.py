"""Exporting a timed plan for robot drivers: CSV, JSON lines, a ROS-like JointTrajectory.

The samples are the plan's own (``move.trajectory``, every ``dt`` seconds); nothing is
re-timed or resampled, so what is exported is what ../shared/tools/check-plan checked.
Time runs from 0 at the first move's start over all moves; a move's first sample is
the previous move's last (both at rest), so it is written once, except where a grasp
or release lies between them: there the hand's command is its own row (CSV, JSON
lines) or its own segment (joint-trajectory) at that instant.

Velocities and accelerations (joint-trajectory) are the central finite differences of
the positions, zero at each move's first and last point (it starts and ends at rest).
The gripper's ``width`` is the jaw gap [m], the distance between the pads at the plan's
``finger`` (from the robot's gripper record: for the Panda twice the value, each
finger's travel; for the Gen3's 2F-85 a function of its knuckle angle, 85 mm at 0);
``finger`` is the plan's value, which every finger joint is set to.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from enum import StrEnum
from pathlib import Path

import numpy as np

from graspdb.errors import GraspdbError, PlanningError, choices
from graspdb.grippers.gripper import load_gripper
from planner.plans.planfile import PlanFileError, load_plan, require_found
from planner.timing.trajectory import check_dt


def gripper_width(model, where: str):
    """The jaw gap [m] as a function of the plan's finger value, for a robot model (its
    gripper record's); PlanFileError for a model without one."""
    # heavy (pinocchio, with the robot): the export of a plan file needs it only here
    from planner.robot.robots import robot_spec

    try:
        g = load_gripper(robot_spec(model).gripper)
    except GraspdbError:
        raise PlanFileError(f"{where}: no gripper width known for robot model {model!r}") from None
    return lambda f: 2.0 * float(g.finger_of(f))


class ExportFormat(StrEnum):
    CSV = "csv"
    JSONL = "jsonl"
    JOINT_TRAJECTORY = "joint-trajectory"


def export_format(name: str) -> ExportFormat:
    """The format called `name`, else PlanningError listing the valid ones."""
    try:
        return ExportFormat(name)
    except ValueError:
        raise PlanningError(
            f"unknown export format {name!r}; valid: {choices([f.value for f in ExportFormat])}"
        ) from None


def _timed_steps(doc: dict, where: str) -> list[dict]:
    """The plan's steps, each move with its trajectory checked: (m, 7) finite positions
    every dt in range, starting and ending on its path's ends."""
    require_found(doc, "motion", where)
    steps = doc.get("steps")
    if not isinstance(steps, list) or not steps:
        raise PlanFileError(f"{where}: the plan has no steps to export")
    n = len(doc["robot"].get("arm_joints", []))
    for i, st in enumerate(steps):
        if not isinstance(st, dict) or st.get("type") not in ("move", "grasp", "release"):
            raise PlanFileError(f"{where}: step {i} is not a move, grasp or release")
        if st["type"] != "move":
            if "finger" not in st or "part" not in st:
                raise PlanFileError(f"{where}: step {i} ({st['type']}) has no part or finger")
            continue
        tr = st.get("trajectory")
        if not isinstance(tr, dict):
            raise PlanFileError(
                f"{where}: move {i} has no trajectory (plan it with a graspdb that times moves)"
            )
        try:
            check_dt(tr.get("dt"))
        except PlanningError as exc:
            raise PlanFileError(f"{where}: move {i}: trajectory {exc}") from None
        try:
            X = np.asarray(tr.get("positions"), dtype=np.float64)
        except (TypeError, ValueError):
            raise PlanFileError(
                f"{where}: move {i}: trajectory positions are not numbers"
            ) from None
        if X.ndim != 2 or X.shape[1] != n or len(X) < 2 or not np.isfinite(X).all():
            raise PlanFileError(
                f"{where}: move {i}: trajectory positions must be finite, at least 2 x {n}, "
                f"got shape {X.shape}"
            )
    dts = {st["trajectory"]["dt"] for st in steps if st["type"] == "move"}
    if len(dts) > 1:
        raise PlanFileError(f"{where}: the moves are sampled at different dt {sorted(dts)}")
    return steps


def rows(doc: dict, where: str = "<plan>") -> tuple[list[dict], float]:
    """(rows, dt): one row per sample and per gripper command, in time order.

    A row: time [s], step (index in ``steps``), positions (7,) [rad], finger, width [m],
    event (None for a sample, else 'grasp <part>' / 'release <part>')."""
    steps = _timed_steps(doc, where)
    width = gripper_width(doc["robot"].get("model"), where)
    first = next((s for s in steps if s["type"] == "move"), None)
    finger = float(first["finger"]) if first else 0.0
    q = np.asarray(doc["start"], dtype=np.float64)
    out: list[dict] = []
    k = 0  # samples so far: time = k * dt (exact multiples, no summed round-off)
    dt = next(s["trajectory"]["dt"] for s in steps if s["type"] == "move")
    fresh = True  # the next sample starts a segment (nothing written at this instant yet)
    for i, st in enumerate(steps):
        if st["type"] == "move":
            X = np.asarray(st["trajectory"]["positions"], dtype=np.float64)
            for m, x in enumerate(X):
                if m == 0 and not fresh:
                    continue
                out.append(
                    dict(
                        time=round((k + m) * dt, 9),
                        step=i,
                        positions=x,
                        finger=finger,
                        width=width(finger),
                        event=None,
                    )
                )
            k += len(X) - 1
            q, fresh = X[-1], False
        else:
            finger = float(st["finger"])
            out.append(
                dict(
                    time=round(k * dt, 9),
                    step=i,
                    positions=q,
                    finger=finger,
                    width=width(finger),
                    event=f"{st['type']} {st['part']}",
                )
            )
            fresh = True
    return out, dt


def _num(x: float) -> str:
    return repr(float(x))  # shortest text that reads back as the same float


def to_csv(doc: dict, where: str = "<plan>") -> str:
    """CSV: time, the arm joints by name, gripper_width, event (empty for samples)."""
    rs, _ = rows(doc, where)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time", *doc["robot"]["arm_joints"], "gripper_width", "event"])
    for r in rs:
        w.writerow(
            [_num(r["time"]), *map(_num, r["positions"]), _num(r["width"]), r["event"] or ""]
        )
    return buf.getvalue()


def to_jsonl(doc: dict, where: str = "<plan>") -> str:
    """One JSON object a line: time, step, positions, finger, gripper_width, event."""
    rs, _ = rows(doc, where)
    lines = [
        json.dumps(
            dict(
                time=r["time"],
                step=r["step"],
                positions=[float(v) for v in r["positions"]],
                finger=r["finger"],
                gripper_width=r["width"],
                event=r["event"],
            )
        )
        for r in rs
    ]
    return "\n".join(lines) + "\n"


def _stamp(k: int, dt: float) -> dict:
    ns = round(k * dt * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def to_joint_trajectory(doc: dict, where: str = "<plan>") -> str:
    """JSON: segments in order, each a trajectory_msgs/JointTrajectory (one per move,
    time_from_start from the move's start) or a gripper command (grasp / release)."""
    steps = _timed_steps(doc, where)
    model = doc["robot"].get("model")
    width = gripper_width(model, where)
    names = list(doc["robot"]["arm_joints"])
    segs, t0 = [], 0
    for i, st in enumerate(steps):
        if st["type"] == "move":
            tr = st["trajectory"]
            dt = float(tr["dt"])
            X = np.asarray(tr["positions"], dtype=np.float64)
            V, A = np.zeros_like(X), np.zeros_like(X)
            V[1:-1] = (X[2:] - X[:-2]) / (2 * dt)
            A[1:-1] = (X[2:] - 2 * X[1:-1] + X[:-2]) / (dt * dt)
            points = [
                dict(
                    positions=X[m].tolist(),
                    velocities=V[m].tolist(),
                    accelerations=A[m].tolist(),
                    time_from_start=_stamp(m, dt),
                )
                for m in range(len(X))
            ]
            segs.append(
                dict(
                    type="trajectory",
                    step=i,
                    label=st.get("label"),
                    holding=st.get("holding"),
                    start_time=_stamp(t0, dt),
                    trajectory=dict(header=dict(frame_id=""), joint_names=names, points=points),
                )
            )
            t0 += len(X) - 1
        else:
            f = float(st["finger"])
            segs.append(
                dict(
                    type="gripper",
                    step=i,
                    command=st["type"],
                    part=st["part"],
                    finger=f,
                    width=width(f),
                )
            )
    out = dict(
        format="graspdb-joint-trajectory/1",
        robot=model,
        joint_names=names,
        finger_joints=list(doc["robot"].get("finger_joints", [])),
        segments=segs,
    )
    return json.dumps(out, indent=1) + "\n"


WRITERS = {
    ExportFormat.CSV: to_csv,
    ExportFormat.JSONL: to_jsonl,
    ExportFormat.JOINT_TRAJECTORY: to_joint_trajectory,
}


def export_plan(plan_path: str | Path, fmt: str, out: str | Path) -> dict:
    """Write the timed plan at `plan_path` to `out` in format `fmt`.

    The file appears whole or not at all (written beside `out`, then renamed); on any
    error (unknown format, unreadable or non-plan file, no steps, an untimed move, a dt
    out of range) nothing is written. Returns what was written: format, samples,
    duration_s, events, bytes.
    """
    f = export_format(fmt)
    doc = load_plan(plan_path)
    text = WRITERS[f](doc, str(plan_path))
    rs, dt = rows(doc, str(plan_path))
    out = Path(out)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise PlanningError(f"{out}: folder {folder} does not exist")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", dir=folder)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, out)
    except OSError as exc:
        raise PlanningError(f"{out}: cannot write ({exc.strerror or exc})") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    samples = sum(r["event"] is None for r in rs)
    return dict(
        format=f.value,
        samples=samples,
        events=len(rs) - samples,
        duration_s=round(rs[-1]["time"], 9) if rs else 0.0,
        dt=dt,
        bytes=len(text.encode()),
    )
