"""Verifying found plans before answering (``graspdb plan --simulate``).

A verifier is a callable ``Options.verify`` that takes a found plan's document (timed,
as it would be answered) and says accept or reject with a reason. The searches call
``verified`` on each attempt they find: a rejected one stops being found (its steps are
dropped, its stage becomes ``Stage.VERIFY``, its cause ``Cause.VERIFY``), so the search
goes on to the next candidate or path. A rejection proves nothing (``proof`` None): when
every found plan is rejected, the answer is "not found" with ``complete: false``.
The verdicts, one per verified attempt, go to the plan's ``search.simulation``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass

from planner.assembly.outcome import Attempt, SearchResult, Stage
from planner.regrasp.part_planner import Cause


@dataclass(frozen=True)
class Verdict:
    """accepted: the plan may be answered; reason: its first failure ("" when accepted);
    detail: what the plan's ``search.simulation`` entry adds (JSON-ready)."""

    accepted: bool
    reason: str = ""
    detail: dict | None = None


Verifier = Callable[[dict], Verdict]


def verified(ctx, out: Attempt, document: Callable[[SearchResult], dict]) -> Attempt:
    """``out`` itself, found only if ``ctx.options.verify`` accepts the document that
    ``document`` makes of it alone. A plan verified before (a widening level finding
    the same steps again) is not verified again."""
    verify = ctx.options.verify
    if verify is None or not out.found:
        return out
    key = hashlib.sha256(
        json.dumps([s.get("path") for s in out.steps], separators=(",", ":")).encode()
    ).hexdigest()
    cache = ctx.verdicts_seen
    if key not in cache:
        v = verify(document(SearchResult([out])))
        entry = dict(candidate=out.label, verdict="works" if v.accepted else "fails")
        if not v.accepted:
            entry["first_failure"] = v.reason
        entry.update(v.detail or {})
        ctx.verdicts.append(entry)
        cache[key] = v
    v = cache[key]
    if not v.accepted:
        out.steps, out.stage, out.cause = None, Stage.VERIFY, Cause.VERIFY
        out.outcome = f"{Cause.VERIFY}: {v.reason}"
        out.proof = None
        out.graphs, out.regrasps, out.finals = {}, {}, {}
    return out


def record(ctx, search_info: dict) -> None:
    """The verdicts into the plan's ``search.simulation`` (only when plans were verified)."""
    if ctx.options.verify is not None:
        search_info["simulation"] = list(ctx.verdicts)
