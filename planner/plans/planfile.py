"""Reading a ``graspdb-plan/1`` or ``graspdb-plan/2`` document
(../shared/formats/README.md) for display, export and replay.

Only what the pictures need is checked here: the format key, the status, and the
keys each drawing reads (any number of parts). A plan of another format is refused with
a one-line ``PlanFileError``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspdb.errors import PlanningError
from graspdb.parts.inputs import read_capped
from graspdb.tolerances import PLAN_MAX_BYTES

PLAN_FORMAT = "graspdb-plan/1"
PLAN_FORMATS = (PLAN_FORMAT, "graspdb-plan/2")
POSE_TOL = 1e-4  # [m] a released part this close to its final pose is "at its goal"


class PlanFileError(PlanningError):
    """A plan file that cannot be shown: unreadable, not JSON, not graspdb-plan/1, or
    missing what the drawing needs (e.g. an infeasible plan has no steps to draw)."""


def load_plan(path: str | Path) -> dict:
    """Read and check a plan file; returns the document (a dict)."""
    path = Path(path)
    data = read_capped(path, PLAN_MAX_BYTES, "the plan", PlanFileError)
    try:
        doc = json.loads(data)
    except RecursionError:
        raise PlanFileError(f"{path}: not a plan (JSON nested too deeply)") from None
    except ValueError as exc:
        raise PlanFileError(f"{path}: not JSON ({exc})") from None
    return check_plan(doc, str(path))


def check_plan(doc, where: str = "<plan>") -> dict:
    """The document if it is a ``graspdb-plan/1`` or ``/2`` plan, else PlanFileError."""
    if not isinstance(doc, dict) or doc.get("format") not in PLAN_FORMATS:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise PlanFileError(f"{where}: not a {' or '.join(PLAN_FORMATS)} plan (format is {got!r})")
    status = doc.get("status")
    if status not in ("found", "infeasible"):
        raise PlanFileError(f"{where}: status must be 'found' or 'infeasible', got {status!r}")
    for key in ("task", "robot", "parts", "start"):
        if key not in doc:
            raise PlanFileError(f"{where}: the plan has no {key!r}")
    return doc


def require_found(doc: dict, what: str, where: str = "<plan>") -> None:
    """PlanFileError unless the plan was found (an infeasible plan has nothing to show)."""
    if doc["status"] != "found":
        n = len(doc.get("search", {}).get("candidates", []))
        raise PlanFileError(
            f"{where}: the plan is infeasible ({n} candidates failed; see 'graspdb plan' "
            f"output or search.candidates): no {what} to draw"
        )


@dataclass(frozen=True)
class StepInfo:
    """One plan step for people. index: position in ``steps``; kind: move/grasp/release;
    text: e.g. 'lift A', 'release A on the table (regrasp)'."""

    index: int
    kind: str
    label: str
    part: str | None
    text: str


def describe_steps(doc: dict, release_at_goal: dict[int, bool] | None = None) -> list[StepInfo]:
    """A label per step: move labels, and which grasps and releases are regrasps.

    release_at_goal : step index -> whether the part is at its ``final`` pose there
    (``scene.PlanScene`` knows, by forward kinematics); a release elsewhere puts the
    part down on the table to grasp it again. Without it every release is at its goal.
    """
    out: list[StepInfo] = []
    grasped: set[str] = set()
    for i, st in enumerate(doc.get("steps", [])):
        kind = st.get("type")
        if kind == "move":
            part = st.get("holding")
            label = str(st.get("label", "move"))
            text = f"{label} {part}" if part else label
            if label == "screw":
                text = f"turn {part} in along its thread"
        elif kind == "grasp":
            part = st["part"]
            label = "regrasp" if part in grasped else "grasp"
            text = f"grasp {part} again (regrasp)" if part in grasped else f"grasp {part}"
            grasped.add(part)
        elif kind == "release":
            part = st["part"]
            goal = True if release_at_goal is None else release_at_goal.get(i, True)
            label = "release" if goal else "place"
            text = f"release {part} at its goal" if goal else f"put {part} down on the table"
            if not goal and i and doc["steps"][i - 1].get("label") == "screw":
                label, text = "release", f"let go of {part} on its thread (it holds the part)"
        else:
            raise PlanFileError(f"step {i}: unknown step type {kind!r}")
        out.append(StepInfo(i, kind, label, part, text))
    return out


def pose(value, where: str) -> np.ndarray:
    """A 4x4 nested list -> (4, 4) float64 (PlanFileError if it is not one)."""
    T = np.asarray(value, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise PlanFileError(f"{where}: expected a 4x4 pose, got shape {T.shape}")
    return T
