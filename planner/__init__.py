"""The online planner. ``planner.plan(db, task, options)`` is its one entry (either task
format; ``planner.assembly.entry``), answering a ``PlanResult``; ``Options`` says how to
search.

The names are loaded on first use (PEP 562): importing a subpackage (the viewer, the
service's HTTP layer) does not load pinocchio, coal and OMPL with the search.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.assembly.entry import Options, PlanExit, PlanResult, plan

_LAZY = {"Options", "PlanExit", "PlanResult", "plan"}


def __getattr__(name: str):
    if name in _LAZY:  # heavy: the search loads pinocchio, coal and OMPL
        return getattr(importlib.import_module("planner.assembly.entry"), name)
    raise AttributeError(f"module 'planner' has no attribute {name!r}")


__all__ = ["Options", "PlanExit", "PlanResult", "plan"]
