"""A plan request's answer: waiting for it while watching the client, counting it, and
turning it into the HTTP response (the plan, or the JSON error of what went wrong).
"""

from __future__ import annotations

import asyncio
import json
import logging

from fastapi import Request
from fastapi.responses import JSONResponse, Response

from planner.service.config import ServiceConfig
from planner.service.errors import error_body, internal_body
from planner.service.metrics import Metrics
from planner.service.pool import Answer

log = logging.getLogger("graspdb.service")


async def unless_client_leaves(request: Request, run) -> Answer | None:
    """``run``'s answer, or None if the client disconnects first (``run`` is then
    cancelled: a queued request is dropped, a planning one's answer discarded)."""
    job = asyncio.ensure_future(run)
    gone = asyncio.ensure_future(_disconnected(request))
    try:
        done, _ = await asyncio.wait({job, gone}, return_when=asyncio.FIRST_COMPLETED)
    except asyncio.CancelledError:
        job.cancel()
        raise
    finally:
        gone.cancel()
    if job in done:
        return job.result()  # ServiceError (429...) propagates to its handler
    job.cancel()
    try:
        return await job  # it may have finished meanwhile
    except asyncio.CancelledError:
        return None


async def _disconnected(request: Request) -> None:
    """Returns when the client closes its connection (the body has been read, so the
    next ASGI message is the disconnect)."""
    while (await request.receive())["type"] != "http.disconnect":
        pass


_OUTCOME = {"error": "error", "deadline": "deadline", "crashed": "crashed"}
# an infeasible plan's search.complete: "true" (no plan exists in the planner's model)
# or "false" (none was found within the limits)
COMPLETE_HEADER = "Graspdb-Complete"


def count_plan(request: Request, answer: Answer, client: str, seconds: float) -> None:
    metrics: Metrics = request.app.state.metrics
    metrics.queue_seconds.observe(answer.waited)
    if answer.kind == "plan":
        status, stopped = answer.payload[0], answer.payload[1]
        request.state.plan_status = status
        metrics.plans.labels(status, client).inc()
        outcome = "time_limit" if status == "infeasible" and stopped else status
    else:
        outcome = _OUTCOME.get(answer.kind, answer.kind)
    metrics.plan_seconds.labels(outcome).observe(seconds)


def plan_response(answer: Answer, limit: float, config: ServiceConfig, request_id: str) -> Response:
    if answer.kind == "plan":
        status, stopped, text, timings, complete = answer.payload
        headers = {"Server-Timing": _server_timing(answer.waited, timings)}
        if complete is not None:  # the plan's search.complete, for clients that read headers
            headers[COMPLETE_HEADER] = "true" if complete else "false"
        if status == "infeasible" and stopped:
            head = error_body(
                504,
                "TimeLimit",
                f"the time limit of {limit:g} s passed before a plan was found (the plan's "
                f"search.stopped); at most {config.time_limit:g} s may be asked for",
            )
            # The plan is already JSON text: splice it in rather than decode and re-encode.
            content = json.dumps(head)[:-1] + ', "plan": ' + text + "}"
            return Response(content, 504, headers, media_type="application/json")
        return Response(text, 200, headers, media_type="application/json")
    if answer.kind == "error":
        status, error, message, tb = answer.payload
        if status == 500:  # the worker's exception stays in the log, under the request id
            log.error("planner error, request id %s: %s: %s\n%s", request_id, error, message, tb)
            return JSONResponse(internal_body(request_id), status_code=500)
        return JSONResponse(error_body(status, error, message), status_code=status)
    if answer.kind == "deadline":
        (deadline,) = answer.payload
        return JSONResponse(
            error_body(
                504,
                "Deadline",
                f"no answer within the hard deadline of {deadline:g} s (time limit {limit:g} s "
                f"+ grace {config.grace:g} s): the worker was stopped and is being replaced",
            ),
            status_code=504,
        )
    (exitcode,) = answer.payload
    log.error("request id %s: the planner worker exited (status %s)", request_id, exitcode)
    return JSONResponse(
        error_body(
            500,
            "WorkerCrashed",
            f"the planner worker exited during the query; it is being replaced (request id "
            f"{request_id})",
            request_id=request_id,
        ),
        status_code=500,
    )


def _server_timing(waited: float, timings: dict) -> str:
    """Where the time went, as a standard Server-Timing header (milliseconds)."""
    parts = [("queue", waited)] + list(timings.items())
    return ", ".join(f"{name};dur={seconds * 1e3:.1f}" for name, seconds in parts)
