"""The steps of a plan to replay: each move's trajectory, checked (``trajectories``),
and the error for a plan that cannot be replayed (``SimulationError``)."""

from __future__ import annotations

import numpy as np

from graspdb.errors import PlanningError
from planner.plans.planfile import require_found


class SimulationError(PlanningError):
    """A plan that cannot be replayed (no trajectories, malformed steps)."""


def trajectories(doc: dict, where: str) -> list[np.ndarray | None]:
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
