"""Reading a plan request before it takes a queue slot, once: the body within its size
limit, strict JSON (a key given twice is refused, not overwritten), no file paths, the task
parsed (``graspdb.parts.task.parse_task``) and the requested time limit within the
server's. The result is a typed ``PlanRequest``, what a worker plans; the named parts are
looked up there, once, by the planner (``planner.query.problem.load_parts``)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import TYPE_CHECKING

from graspdb.parts.task import Task, parse_task
from planner.service.errors import ServiceError, one_line

if TYPE_CHECKING:  # an annotation only: the worker imports PlanRequest without FastAPI
    from fastapi import Request

# parse_task names the request in its messages; the build hint names the client's task
# file, since the server cannot know it (the client has the TOML with its mesh paths).
REQUEST_SOURCE = "request"
BUILD_HINT_SOURCE = "TASK.toml"


@dataclass(frozen=True)
class PlanRequest:
    """A plan request as read by the HTTP layer: the parsed task (its source the build
    hint's), the seed, the time limit [s] (within the server's), the moves' sampling
    period dt [s], and whether found plans are replayed in MuJoCo first."""

    task: Task
    seed: int
    time_limit: float
    dt: float
    simulate: bool = False


async def read_body(request: Request, limit: int) -> bytes:
    """The body, refused with 413 as soon as it is known to exceed ``limit`` bytes."""
    too_big = ServiceError(413, "BodyTooLarge", f"the request body exceeds {limit} bytes")
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit:
        raise too_big
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise too_big
        chunks.append(chunk)
    return b"".join(chunks)


class _DuplicateKey(Exception):
    def __init__(self, key: str):
        self.key = key


def _unique_keys(pairs: list[tuple[str, object]]) -> dict:
    """A JSON object as a dict, refusing a key given twice (json keeps the last one:
    a format-2 task would silently lose a part)."""
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def task_json(body: bytes) -> dict:
    """The body as a task object; a ``mesh`` path in any part is refused."""
    try:
        # NaN/Infinity literals are let through on purpose: the task reader then names
        # the key holding them (422), which says more than "invalid JSON".
        data = json.loads(body, object_pairs_hook=_unique_keys)
    except _DuplicateKey as exc:
        raise ServiceError(
            400,
            "DuplicateKey",
            f"the body has the key {exc.key!r} twice in one object (a part name used "
            "twice?): every key must be unique",
        ) from None
    except (ValueError, RecursionError) as exc:
        raise ServiceError(
            400, "MalformedJSON", f"the body is not valid JSON: {one_line(exc)}"
        ) from None
    if not isinstance(data, dict):
        raise ServiceError(
            400, "BadRequest", f"the body must be a task object, got {type(data).__name__}"
        )
    parts = data.get("parts")
    if isinstance(parts, dict):
        for name, spec in parts.items():
            if isinstance(spec, dict) and "mesh" in spec:
                raise ServiceError(
                    422,
                    "MeshNotAllowed",
                    f"parts.{name}.mesh: the service reads no files; name a stored part with "
                    f"parts.{name}.part (GET /v1/parts lists them)",
                )
    return data


def checked_time_limit(requested: float | None, maximum: float) -> float:
    """The time limit a request asked for (the maximum if none); 422 above the maximum."""
    if requested is None:
        return maximum
    if requested > maximum:
        raise ServiceError(
            422,
            "ValidationError",
            f"query parameter time_limit: {requested:g} s exceeds this server's limit of "
            f"{maximum:g} s",
        )
    return requested


def plan_request(
    data: dict,
    seed: int,
    time_limit: float | None,
    maximum: float,
    dt: float,
    simulate: bool = False,
) -> PlanRequest:
    """The task object of a request (``task_json``) parsed, with its query's values: the
    time limit asked for (None: the server's ``maximum``, 422 above it)."""
    task = parse_task(data, source=REQUEST_SOURCE)
    task = dataclasses.replace(task, source=BUILD_HINT_SOURCE)
    return PlanRequest(task, seed, checked_time_limit(time_limit, maximum), dt, simulate)
