"""The ``graspdb-plan/1`` writer (../shared/formats/README.md) and the human summary.

``StepRecorder`` keeps the hand's state (configuration, finger, held part) and
refuses a step that does not continue from it, so a plan is consistent by
construction: every move starts where the previous step ended and says what the
hand holds.

Move labels: the format's ``transit`` (empty hand), ``transfer`` (holding),
``approach`` and ``retreat`` (straight along the hand's approach axis),
``insert`` (straight along the insertion direction), and two of ours:
``lift`` and ``lower`` (straight along the table normal while holding).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from graspdb.errors import PlanningError

PLAN_FORMAT = "graspdb-plan/1"
PLAN_FORMAT_2 = "graspdb-plan/2"  # the plan of a graspdb-task/2 task (planner.assembly.sequence)


class PlanStatus(StrEnum):
    FOUND = "found"
    INFEASIBLE = "infeasible"  # then ``search`` says why each candidate failed


MOVE_LABELS = ("transit", "transfer", "approach", "retreat", "insert", "lift", "lower", "screw")
JOINT_TOL = 1e-9  # [rad] path continuity (the checker allows 1e-6)


def _mat(T: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=float)]


@dataclass
class StepRecorder:
    """Accumulates plan steps. q : (7,) current arm configuration [rad]; finger [m]."""

    q: np.ndarray
    finger: float
    holding: str | None = None
    steps: list[dict] = field(default_factory=list)

    def copy(self) -> StepRecorder:
        return StepRecorder(self.q.copy(), self.finger, self.holding, list(self.steps))

    def move(self, label: str, path: np.ndarray) -> None:
        """A joint path (n, 7) starting at the current configuration."""
        if label not in MOVE_LABELS:
            raise PlanningError(f"unknown move label {label!r}; valid: {', '.join(MOVE_LABELS)}")
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != len(self.q) or len(path) < 1:
            raise PlanningError(f"a {label} path must be (n, {len(self.q)}), got {path.shape}")
        jump = float(np.abs(path[0] - self.q).max())
        if jump > JOINT_TOL:
            raise PlanningError(
                f"{label} path starts {jump:.2e} rad from the current configuration"
            )
        if len(path) == 1:
            return  # nothing moves: no step
        self.steps.append(
            dict(
                type="move",
                label=label,
                holding=self.holding,
                finger=float(self.finger),
                path=[[float(v) for v in q] for q in path],
            )
        )
        self.q = path[-1].copy()

    def still(self) -> dict:
        """A move that stays where the arm is (its path: the configuration twice): the
        one step of a plan in which nothing needs to move, as the plan format (and
        check-plan) wants a found plan's steps non-empty. Not recorded: the caller puts
        it where the steps would be."""
        q = [float(v) for v in self.q]
        return dict(
            type="move", label="transit", holding=self.holding, finger=float(self.finger),
            path=[q, list(q)],
        )  # fmt: skip

    def grasp(self, part: str, finger: float, ee_in_part: np.ndarray, contacts) -> None:
        if self.holding is not None:
            raise PlanningError(f"grasp {part} while holding {self.holding}")
        self.steps.append(
            dict(
                type="grasp",
                part=part,
                finger=float(finger),
                ee_in_part=_mat(ee_in_part),
                contacts=[[float(v) for v in c] for c in contacts],
            )
        )
        self.holding, self.finger = part, float(finger)

    def widen_release(self, finger: float) -> np.ndarray:
        """Open the last release further, to ``finger``, and every move since (the hand has
        held nothing since). Returns the configurations checked anew: the moves' paths,
        stacked (m, 7). The steps are replaced, not changed: a copy() taken before keeps
        the old ones."""
        last = max((k for k, s in enumerate(self.steps) if s["type"] == "release"), default=None)
        if last is None or any(s["type"] != "move" for s in self.steps[last + 1 :]):
            raise PlanningError("widen_release: no release followed only by moves")
        f = float(finger)
        self.steps[last:] = [dict(s, finger=f) for s in self.steps[last:]]
        self.finger = f
        paths = [np.asarray(s["path"], dtype=float) for s in self.steps[last + 1 :]]
        return np.vstack(paths) if paths else self.q[None].copy()

    def release(self, part: str, finger: float) -> None:
        if self.holding != part:
            raise PlanningError(f"release {part} but the hand holds {self.holding!r}")
        self.steps.append(dict(type="release", part=part, finger=float(finger)))
        self.holding, self.finger = None, float(finger)


def plan_document(
    *,
    status: str,
    task_raw: dict,
    robot: dict,
    parts: dict,
    start: np.ndarray,
    steps: list[dict] | None,
    base_part: str | None,
    search: dict,
    plan_format: str = PLAN_FORMAT,
) -> dict:
    """The plan as a JSON-ready dict. ``parts[name]``: mesh, sha256, initial, final (4x4)."""
    status = PlanStatus(status)
    doc = dict(
        format=plan_format,
        status=str(status),
        task=task_raw,
        robot=robot,
        parts={
            name: {k: (_mat(v) if isinstance(v, np.ndarray) else v) for k, v in p.items()}
            for name, p in parts.items()
        },
        base_part=base_part,
        start=[float(v) for v in start],
    )
    if status is PlanStatus.FOUND:
        doc["steps"] = steps or []
    doc["search"] = search
    return jsonable(doc)


_PLAIN = frozenset((str, int, float, bool, type(None)))


def jsonable(x):
    """numpy arrays and scalars inside nested dicts/lists -> plain Python (for json.dumps)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):  # plain items as they are: a trajectory has thousands
        return [v if type(v) in _PLAIN else jsonable(v) for v in x]
    if isinstance(x, np.ndarray):  # tolist gives Python scalars, except of object arrays
        return x.tolist() if x.dtype != object else jsonable(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    return x


def infeasible_summary(s: dict, head: str, shown: int = 12) -> str:
    """Why there is no plan, for people (either format): ``head``, the causes with their
    counts, then the first ``shown`` candidates (those that reached the online search
    first) and where the search stopped. ``s``: the plan's ``search``."""
    if s.get("complete") is False and head.startswith("infeasible"):
        head = "not found within the limits" + head[len("infeasible") :]
    lines = [head]
    causes = s.get("causes", [])
    if causes:
        lines.append("causes:")
    for c in causes:
        who = f"{c['part']}: " if c.get("part") else ""
        detail = f" ({c['detail']})" if c.get("detail") else ""
        lines.append(f"  {c['count']} x {who}{c['cause']}{detail}")
    lines.append("candidates:")
    cands = sorted(s.get("candidates", []), key=lambda c: c.get("stage") == "offline")
    for c in cands[:shown]:
        lines.append(f"  {c.get('label', '?')}: {c.get('outcome', '?')}")
    if s.get("stopped"):
        lines.append(f"  stopped: {s['stopped']}")
    if len(cands) > shown:
        lines.append(f"  ... and {len(cands) - shown} more (see search.candidates in the plan)")
    return "\n".join(lines)


def summary(doc: dict) -> str:
    """A few lines for people: outcome, base and placement, regrasps, motions, time."""
    s = doc.get("search", {})
    secs = s.get("seconds", {}).get("total")
    took = f" in {secs:.2f} s" if isinstance(secs, int | float) else ""
    if doc["status"] != PlanStatus.FOUND:
        return infeasible_summary(s, f"infeasible{took}: no candidate led to a plan")
    steps = doc.get("steps", [])
    moves = sum(st["type"] == "move" for st in steps)
    chosen = s.get("chosen", {})
    regrasps = s.get("regrasps", {})
    cands = s.get("candidates", [])
    online = sum(c.get("stage") != "offline" for c in cands)
    lines = [
        f"found{took}: base {doc['base_part']} "
        f"(placement {chosen.get('placement', '?')}, yaw {chosen.get('yaw_deg', '?')} deg, "
        f"insert along {chosen.get('direction', '?')})",
        "  regrasps: " + ", ".join(f"{k} {v}" for k, v in regrasps.items()),
    ]
    if chosen.get("in_place"):  # parts the plan leaves where they lie
        lines.append(f"  in place, not moved: {', '.join(chosen['in_place'])}")
    lines += [
        f"  {len(steps)} steps, {moves} motions; candidates: {online} tried online, "
        f"{len(cands) - online} rejected offline",
    ]
    ex = s.get("execution")
    if ex:  # issue 12: how long the robot takes
        lines.append(
            f"  execution: {ex['duration_s']:.2f} s ({moves} timed moves, dt {ex['dt']:g} s, "
            f"{ex['stops']} stops at waypoints)"
        )
    sim = s.get("simulation")
    if sim:  # graspdb plan --simulate
        failed = sum(e.get("verdict") == "fails" for e in sim)
        lines.append(f"  simulation: works ({len(sim)} replayed, {failed} of them failed)")
    return "\n".join(lines)
