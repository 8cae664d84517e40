"""The door of every request: bearer-token check, access log line and request metrics.

A plain ASGI middleware around the app (inside Starlette's last-resort error handler),
so it sees every request once, including those refused with 401 before any route runs
and those that end in an unhandled error. With a token file, every path but the open
ones (``/healthz``, ``/docs``, ``/openapi.json``, ``/``) needs
``Authorization: Bearer TOKEN``: the /v1 routes, ``/metrics`` and unknown paths alike,
so a client without a token learns nothing but that it needs one.

The access log is one JSON object a line on the ``graspdb.access`` logger: time,
client (the token's *name*), remote address, method, route template, path, status,
latency, for plans the plan's status, and the request id (also the response's
``X-Request-Id`` header, and what a 500 tells the client instead of the exception).
Neither the token nor the Authorization header is ever logged. What the routes know
(the client's name, the plan status) they leave in the request's ``state``.
"""

from __future__ import annotations

import json
import logging
import secrets
import time
from datetime import UTC, datetime

from starlette.routing import Match

from planner.service.errors import error_body
from planner.service.metrics import Metrics
from planner.service.tokens import Authenticator

access_log = logging.getLogger("graspdb.access")

REQUEST_ID_HEADER = b"x-request-id"
OPEN_PATHS = frozenset({"/healthz", "/docs", "/openapi.json", "/"})
CLIENT_GONE = 499  # nginx's status for "the client closed the connection first"


class AccessMiddleware:
    def __init__(self, app, metrics: Metrics, auth: Authenticator | None, routes=()):
        self.app = app
        self.metrics = metrics
        self.auth = auth
        self.routes = routes  # the app's, to name the route of a request refused with 401

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        state = scope.setdefault("state", {})
        # Names the request in the access log, the error log and the response's header;
        # a 500's body carries it instead of the exception (planner.service.errors).
        state["request_id"] = request_id = secrets.token_hex(8)
        status = [500]  # what the client was sent; 500 if the app raised before answering

        async def send_status(message):
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                headers = list(message.get("headers", ()))
                if all(key.lower() != REQUEST_ID_HEADER for key, _ in headers):
                    headers.append((REQUEST_ID_HEADER, request_id.encode()))
                    message = {**message, "headers": headers}
            await send(message)

        try:
            if self.auth is not None and scope["path"] not in OPEN_PATHS:
                client = self.auth.client(_header(scope, b"authorization"))
                if client is None:
                    await _unauthorized(send_status, _header(scope, b"authorization") is None)
                    return
                state["client"] = client
            await self.app(scope, receive, send_status)
        finally:
            self._record(scope, state, status[0], time.perf_counter() - t0)

    def _record(self, scope, state: dict, status: int, seconds: float) -> None:
        route = scope.get("route") or self._match(scope)
        template = getattr(route, "path", None) or "unmatched"
        method = scope.get("method", "")
        self.metrics.requests.labels(template, method, str(status)).inc()
        self.metrics.request_seconds.labels(template).observe(seconds)
        client = scope.get("client")
        line = {
            "time": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "client": state.get("client"),
            "remote": client[0] if client else None,
            "method": method,
            "route": template,
            "path": scope.get("path"),
            "status": status,
            "latency_s": round(seconds, 4),
            "plan_status": state.get("plan_status"),
            "request_id": state.get("request_id"),
        }
        access_log.info(json.dumps(line, separators=(",", ":")))

    def _match(self, scope):
        for route in self.routes:
            if route.matches(scope)[0] == Match.FULL:
                return route
        return None


def _header(scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", ()):
        if key == name:
            return value
    return None


async def _unauthorized(send, missing: bool) -> None:
    if missing:
        message = (
            "this server needs a token: send 'Authorization: Bearer TOKEN' (its operator "
            "creates one with 'graspdb token add NAME --tokens FILE')"
        )
        challenge = b'Bearer realm="graspdb"'
    else:
        message = "unknown or revoked token (or not 'Authorization: Bearer TOKEN')"
        challenge = b'Bearer realm="graspdb", error="invalid_token"'
    body = json.dumps(error_body(401, "Unauthorized", message)).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 401,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"www-authenticate", challenge),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
