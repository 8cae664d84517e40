"""What a physics replay found: typed results and their JSON form (``graspdb-sim/1``).

Distances are at a part's centre of mass [m in the records, mm in the JSON], angles the
rotation between two orientations [rad in the records, degrees in the JSON].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

SIM_FORMAT = "graspdb-sim/1"


class Verdict(StrEnum):
    WORKS = "works"
    FAILS = "fails"


class Failure(StrEnum):
    """What went wrong first."""

    SLIP = "slip"  # a held part moved in the hand beyond the thresholds
    MOVED = "moved"  # a part no one holds moved from where the plan left it
    FINAL = "final"  # a part ended away from its final pose
    UNSTABLE = "unstable"  # the simulation diverged (NaN state)


@dataclass(frozen=True)
class Thresholds:
    """pos [m] and ang [rad]: the most a part may slip, move unheld or miss its final pose."""

    pos: float
    ang: float


@dataclass
class Deviation:
    """The largest deviation seen: pos [m], ang [rad]."""

    pos: float = 0.0
    ang: float = 0.0

    def add(self, pos: float, ang: float) -> None:
        if not (math.isfinite(pos) and math.isfinite(ang)):
            pos = ang = math.inf
        self.pos, self.ang = max(self.pos, pos), max(self.ang, ang)

    def beyond(self, th: Thresholds) -> bool:
        return self.pos > th.pos or self.ang > th.ang

    def to_dict(self) -> dict:
        return {"mm": _r(self.pos * 1e3), "deg": _r(math.degrees(self.ang))}


@dataclass
class FingerForces:
    """Normal contact forces [N] between the gripper and the held part, summed on each
    side of the closing axis (p0 side, p1 side), sampled every plan sample of a move."""

    samples: list[tuple[float, float]] = field(default_factory=list)

    def to_dict(self) -> dict:
        if not self.samples:
            return {"samples": 0}
        out: dict = {"samples": len(self.samples)}
        for side, k in (("p0", 0), ("p1", 1)):
            v = [s[k] for s in self.samples]
            out[side] = {"min_n": _r(min(v)), "mean_n": _r(sum(v) / len(v)), "max_n": _r(max(v))}
        return out


@dataclass
class StepResult:
    """One plan step as simulated: t0, t1 [s] simulated time; held: the part the hand
    carries (its slip in ``slip``); unheld: every other part's deviation from where the
    plan has it; forces: at the fingers, for moves that hold a part."""

    index: int
    type: str
    label: str | None
    part: str | None
    t0: float
    t1: float = 0.0
    held: str | None = None
    slip: Deviation | None = None
    unheld: dict[str, Deviation] = field(default_factory=dict)
    forces: FingerForces | None = None

    def to_dict(self) -> dict:
        d: dict = {"index": self.index, "type": self.type}
        if self.label:
            d["label"] = self.label
        if self.part:
            d["part"] = self.part
        d["t"] = [_r(self.t0), _r(self.t1)]
        if self.held:
            d["held"] = self.held
            d["slip"] = self.slip.to_dict() if self.slip else None
        d["unheld"] = {k: v.to_dict() for k, v in self.unheld.items()}
        if self.forces is not None:
            d["finger_forces"] = self.forces.to_dict()
        return d


@dataclass(frozen=True)
class FirstFailure:
    step: int  # index into the plan's steps (-1: after the last one)
    part: str
    kind: Failure
    deviation: Deviation

    def text(self, steps: list[StepResult]) -> str:
        d = self.deviation
        where = (
            f"step {self.step} ({steps[self.step].type}"
            + (f" {steps[self.step].label}" if steps[self.step].label else "")
            + ")"
            if 0 <= self.step < len(steps)
            else "the end"
        )
        what = {
            Failure.SLIP: "slipped in the hand",
            Failure.MOVED: "moved while no one held it",
            Failure.FINAL: "ended away from its final pose",
            Failure.UNSTABLE: "diverged (unstable simulation)",
        }[self.kind]
        return (
            f"part {self.part} {what} at {where}: "
            f"{d.pos * 1e3:.2f} mm, {math.degrees(d.ang):.2f} deg"
        )


@dataclass
class PoseTrack:
    """Every part's simulated pose every ``period`` [s] of simulated time (and at the
    end): t (n,) [s]; parts: name -> (n, 7) rows x, y, z [m], qw, qx, qy, qz (the
    body's frame, its mesh frame, in the world). JSON: mm to 0.01 mm, quaternions to
    1e-5 (compact: the viewer's ghost parts need no more)."""

    period: float
    t: list[float] = field(default_factory=list)
    parts: dict[str, list[list[float]]] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "period_s": self.period,
            "t": [round(t, 4) for t in self.t],
            "parts": {
                n: [[round(v * 1e3, 2) for v in r[:3]] + [round(v, 5) for v in r[3:]] for r in rows]
                for n, rows in self.parts.items()
            },
            "columns": ["x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"],
        }


@dataclass
class SimReport:
    """The replay of one plan. sim_seconds: simulated time; wall_seconds: the time the
    stepping took (build_seconds: building the model); final: each part's error from
    its ``final`` pose; failure: the first thing that went wrong, or None."""

    plan: str
    robot: str
    thresholds: Thresholds
    timestep: float
    seed: int
    steps: list[StepResult]
    final: dict[str, Deviation]
    parts: dict[str, dict]
    sim_seconds: float
    wall_seconds: float
    build_seconds: float
    failure: FirstFailure | None
    target_realtime_factor: float | None = None
    cpu_seconds: float | None = None  # the process's CPU time while stepping
    timestep_free: float | None = None  # [s] the step while nothing is held (``timestep``: held)
    timestep_grip: float | None = None  # [s] the step while the fingers close or open
    # the parts' simulated poses over time (``PoseTrack``), for graspdb view and render
    poses: PoseTrack | None = None

    @property
    def verdict(self) -> Verdict:
        return Verdict.FAILS if self.failure else Verdict.WORKS

    @property
    def realtime_factor(self) -> float:
        return self.sim_seconds / self.wall_seconds if self.wall_seconds > 0 else math.inf

    @property
    def cpu_realtime_factor(self) -> float | None:
        """Simulated over CPU seconds: the speed on an idle core (the wall-clock factor
        also measures what else the machine runs)."""
        if self.cpu_seconds is None:
            return None
        return self.sim_seconds / self.cpu_seconds if self.cpu_seconds > 0 else math.inf

    def summary(self) -> str:
        head = (
            f"{self.verdict.value}: {self.sim_seconds:.2f} s simulated in "
            f"{self.wall_seconds:.2f} s ({self.realtime_factor:.1f}x real time"
            + (
                f", {self.cpu_realtime_factor:.1f}x per CPU second)"
                if self.cpu_realtime_factor is not None
                else ")"
            )
        )
        return head + (f"; {self.failure.text(self.steps)}" if self.failure else "")

    def to_dict(self) -> dict:
        f = self.failure
        return {
            "format": SIM_FORMAT,
            "plan": self.plan,
            "robot": self.robot,
            "verdict": self.verdict.value,
            "works": self.failure is None,
            "failure": None
            if f is None
            else {
                "step": f.step,
                "part": f.part,
                "kind": f.kind.value,
                **f.deviation.to_dict(),
                "text": f.text(self.steps),
            },
            "thresholds": {
                "mm": self.thresholds.pos * 1e3,
                "deg": math.degrees(self.thresholds.ang),
            },
            "timestep_s": self.timestep,
            "timestep_free_s": self.timestep_free,
            "timestep_grip_s": self.timestep_grip,
            "seed": self.seed,
            "sim_seconds": _r(self.sim_seconds),
            "wall_seconds": _r(self.wall_seconds),
            "build_seconds": _r(self.build_seconds),
            "realtime_factor": _r(self.realtime_factor),
            "cpu_seconds": None if self.cpu_seconds is None else _r(self.cpu_seconds),
            "cpu_realtime_factor": None
            if self.cpu_realtime_factor is None
            else _r(self.cpu_realtime_factor),
            "target_realtime_factor": self.target_realtime_factor,
            "meets_target": None
            if self.target_realtime_factor is None
            else self.realtime_factor >= self.target_realtime_factor,
            "parts": self.parts,
            "final": {k: v.to_dict() for k, v in self.final.items()},
            "steps": [s.to_dict() for s in self.steps],
            **({"poses": self.poses.to_dict()} if self.poses is not None else {}),
        }


def _r(x: float) -> float | None:
    return None if not math.isfinite(x) else round(float(x), 4)
