"""The HTTP layer: FastAPI routes over the worker pool and the database.

Requests are read here, once, in the server process, before they take a queue slot:
the body's size, its JSON and the task (``planner.service.intake.plan_request``). Only a
parsed task reaches a worker, as a typed ``PlanRequest``; the worker looks its parts up
(once: an unknown part is a 404 from there). Part listings are read here too
(cheap SQL in a thread), so they answer while every worker is busy.

Tokens, the access log and request metrics are planner.service.access's middleware;
the client it names (``request.state.client``) is who a plan counts against in the
pool's per-client limits. A plan request watches its connection while it waits: if
the client goes away first, the request leaves the queue unplanned.
"""

from __future__ import annotations

import logging
import secrets
import time
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version

from fastapi import FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import (
    HTMLResponse,
    JSONResponse,
    PlainTextResponse,
    RedirectResponse,
    Response,
)
from starlette.exceptions import HTTPException as StarletteHTTPException

from graspdb.errors import GraspdbError
from graspdb.store.report import part_detail, parts_summary
from graspdb.tolerances import TRAJECTORY_DT
from graspdb.tolerances import TRAJECTORY_MAX_DT as MAX_DT
from graspdb.tolerances import TRAJECTORY_MIN_DT as MIN_DT
from planner.service.access import CLIENT_GONE, OPEN_PATHS, AccessMiddleware
from planner.service.answers import count_plan, plan_response, unless_client_leaves
from planner.service.config import ServiceConfig
from planner.service.database import LiveDatabase
from planner.service.docs import DOCS_HTML
from planner.service.errors import (
    ServiceError,
    error_body,
    internal_body,
    one_line,
    status_for,
)
from planner.service.intake import plan_request, read_body, task_json
from planner.service.metrics import CONTENT_TYPE, Metrics
from planner.service.pool import ANONYMOUS, WorkerPool
from planner.service.schemas import (
    EXAMPLE_TASK,
    PLAN_SCHEMA,
    TASK_SCHEMA,
    ErrorBody,
    Health,
    PartSummary,
    TimeLimitBody,
)
from planner.service.tokens import Authenticator

log = logging.getLogger("graspdb.service")

MAX_SEED = 2**31 - 1  # numpy and OMPL seeds are derived from it

DESCRIPTION = """\
A long-running graspdb planner: the database and the robot model stay loaded in a pool \
of worker processes, and each query is a JSON task.

Errors are JSON `{"status": 404, "error": "NotFoundError", "message": "..."}` with a \
one-line message:

- 400: the body is not JSON, not an object, or not a valid task (`TaskError`: unknown \
format version, a missing or ill-typed section, a part that does not rest on the table)
- 401: a missing or unknown bearer token, on a server started with `--tokens`: every \
route but /healthz, /docs and /openapi.json then needs `Authorization: Bearer TOKEN`
- 404: an unknown stored part (the message lists the stored ones) or assembly (the \
message gives the `graspdb build` command)
- 413: the body is larger than the server's limit
- 422: a value that fails validation: a pose (`PoseError`: NaN, a non-orthonormal \
rotation, a non-unit quaternion), a `mesh` path (the service reads no files), a query option
- 429: every worker is busy and the queue is full (`QueueFull`), or this client already \
has as many plans running and waiting as it may (`ClientLimit`): retry after the \
`Retry-After` header's seconds
- 504: the time limit passed before a plan was found
- 500/503: the server's own problem (a crashed worker, an unreadable database)
"""

_ERRORS = {
    400: "Malformed JSON or a bad task (TaskError).",
    404: "Unknown stored part or assembly.",
    413: "Body too large.",
    422: "Validation: a pose (PoseError), a `mesh` path, a query option.",
    429: "All workers busy and the queue full, or this client's limit reached (Retry-After).",
    504: "The time limit passed before a plan was found.",
}


def _version() -> str:
    try:
        return version("graspdb")
    except PackageNotFoundError:
        return "unknown"


def create_app(config: ServiceConfig) -> FastAPI:
    """The ASGI app. The worker pool starts (and is warm) before the first request.
    A bad token file raises ServiceConfigError here, before anything starts."""
    auth = Authenticator(config.tokens) if config.tokens is not None else None

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.db = LiveDatabase(config.db_url)
        pool = WorkerPool(config)
        await pool.start()
        app.state.pool = pool
        log.info(
            "%d planner workers ready, queue %d (%s); %s",
            pool.n_workers,
            pool.queue_size,
            config.db_url,
            f"{len(auth.table.entries)} tokens from {auth.path}, per client at most "
            f"{config.n_client_concurrency} running + {config.n_client_queue} waiting"
            if auth
            else "no tokens: loopback only, no per-client limits",
        )
        try:
            yield
        finally:
            await pool.close()
            app.state.db.close()

    app = FastAPI(
        title="graspdb serve",
        version=_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # the default loads Swagger UI from a CDN: see planner.service.docs
        redoc_url=None,
    )
    app.state.pool = None
    app.state.auth = auth
    metrics = Metrics(lambda: app.state.pool)
    app.state.metrics = metrics
    _add_handlers(app)
    _add_routes(app, config)
    app.add_middleware(AccessMiddleware, metrics=metrics, auth=auth, routes=app.router.routes)
    if auth is not None:
        _document_tokens(app)
    return app


def _document_tokens(app: FastAPI) -> None:
    """OpenAPI: the bearer scheme and 401 on every route that needs a token."""
    generate = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = generate()
            schema.setdefault("components", {})["securitySchemes"] = {
                "bearer": {"type": "http", "scheme": "bearer"}
            }
            unauthorized = {
                "description": "Missing or unknown bearer token.",
                "content": {
                    "application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}
                },
            }
            for path, ops in schema["paths"].items():
                if path in OPEN_PATHS:
                    continue
                for op in ops.values():
                    op["security"] = [{"bearer": []}]
                    op.setdefault("responses", {})["401"] = unauthorized
        return app.openapi_schema

    app.openapi = openapi


def _add_routes(app: FastAPI, config: ServiceConfig) -> None:
    """The service's routes. Long on purpose: FastAPI routes are closures over the app's
    state, declared together so the OpenAPI document lists them in this order."""

    @app.post(
        "/v1/plans",
        summary="Plan a task",
        description="The body is a task (graspdb-task/1 or /2 as JSON) whose parts name "
        "stored parts. Returns the plan document; `found` and `infeasible` are both 200 (an "
        "infeasible plan's `search` says why each candidate failed).",
        tags=["plans"],
        openapi_extra={
            "requestBody": {
                "required": True,
                "content": {"application/json": {"schema": TASK_SCHEMA, "example": EXAMPLE_TASK}},
            }
        },
        responses={
            200: {
                "description": "The plan (status found or infeasible).",
                "content": {"application/json": {"schema": PLAN_SCHEMA}},
            },
            **{code: {"model": ErrorBody, "description": text} for code, text in _ERRORS.items()},
            504: {"model": TimeLimitBody, "description": _ERRORS[504]},
        },
    )
    async def create_plan(
        request: Request,
        seed: int = Query(0, ge=0, le=MAX_SEED, description="Planning seed (as `--seed`)."),
        time_limit: float | None = Query(
            None,
            gt=0,
            allow_inf_nan=False,
            description=f"Search budget [s] (as `--time-limit`); default and maximum: the "
            f"server's --time-limit ({config.time_limit:g} s unless set).",
        ),
        dt: float = Query(
            TRAJECTORY_DT,
            ge=MIN_DT,  # finer asks 10^7 samples a move: minutes of a worker, gigabytes
            le=MAX_DT,
            allow_inf_nan=False,
            description="Sampling period [s] of every move's timed trajectory (as `--dt`), "
            f"in [{MIN_DT:g}, {MAX_DT:g}].",
        ),
        simulate: bool = Query(
            False,
            description="Replay each found plan in MuJoCo before answering (as `--simulate`); "
            "one that fails is dropped and the search goes on (verdicts in search.simulation).",
        ),
    ) -> Response:
        t0 = time.perf_counter()
        body = await read_body(request, config.max_body)
        job = plan_request(task_json(body), seed, time_limit, config.time_limit, dt, simulate)
        client = getattr(request.state, "client", ANONYMOUS)
        pool: WorkerPool = request.app.state.pool
        answer = await unless_client_leaves(
            request, pool.run(("plan", job), job.time_limit, client)
        )
        if answer is None:  # nobody is listening; the access log and metrics say 499
            return Response(status_code=CLIENT_GONE)
        count_plan(request, answer, client, time.perf_counter() - t0)
        return plan_response(answer, job.time_limit, config, request.state.request_id)

    @app.get("/v1/parts", summary="List the stored parts", tags=["parts"])
    def list_stored_parts(request: Request) -> list[PartSummary]:
        with request.app.state.db.use() as db:
            return [PartSummary(**p) for p in parts_summary(db)]

    @app.get(
        "/v1/parts/{name}",
        summary="One stored part",
        description="By name or geometry sha256 (a unique prefix of 8+ hex digits works); "
        "its grasps for one gripper (the first it was built for, or `gripper`).",
        tags=["parts"],
        responses={404: {"model": ErrorBody, "description": "No such part, or no grasps for it."}},
    )
    def show_part(
        request: Request,
        name: str,
        all: bool = Query(False, description="Include every grasp and placement."),  # noqa: A002
        gripper: str | None = Query(None, description="Whose grasps, e.g. robotiq_2f85."),
    ) -> dict:
        with request.app.state.db.use() as db:
            return part_detail(db, name, include_all=all, gripper=gripper)

    @app.get(
        "/metrics",
        summary="Prometheus metrics",
        description="Text exposition format: requests by route and status, plan latency, "
        "queue depth, workers by state and restarts, plans found and infeasible per client.",
        tags=["service"],
        response_class=PlainTextResponse,
    )
    def prometheus_metrics(request: Request) -> Response:
        return Response(request.app.state.metrics.exposition(), media_type=CONTENT_TYPE)

    @app.get(
        "/healthz",
        summary="Liveness and load",
        tags=["service"],
        responses={503: {"model": Health, "description": "No worker is alive."}},
    )
    def healthz(request: Request) -> JSONResponse:
        pool: WorkerPool = request.app.state.pool
        stats = pool.stats()
        alive = stats["ready"] + stats["busy"]
        # Workers being replaced will answer: degraded, not down (requests wait for them).
        if alive == pool.n_workers:
            status = "ok"
        elif alive or stats["restarting"]:
            status = "degraded"
        else:
            status = "down"
        auth = request.app.state.auth
        n_tokens = auth.refresh() if auth is not None else None
        access = "off" if auth is None else "tokens" if n_tokens else "no tokens loaded"
        doc = Health(
            status=status,
            time_limit=config.time_limit,
            version=_version(),
            auth=access,
            tokens=n_tokens,
            **stats,
        )
        return JSONResponse(doc.model_dump(), status_code=503 if status == "down" else 200)

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return HTMLResponse(DOCS_HTML)

    @app.get("/", include_in_schema=False)
    def root() -> RedirectResponse:
        return RedirectResponse("/docs")


def _add_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def service_error(_request: Request, exc: ServiceError) -> JSONResponse:
        headers = exc.headers
        if exc.status == 429 and not headers:
            headers = {"Retry-After": "1"}
        return JSONResponse(
            error_body(exc.status, exc.error, exc.message, **exc.extra),
            status_code=exc.status,
            headers=headers,
        )

    @app.exception_handler(GraspdbError)
    async def graspdb_error(request: Request, exc: GraspdbError) -> JSONResponse:
        status = status_for(exc)
        if status == 500:
            return internal_error_response(request, exc)
        return JSONResponse(
            error_body(status, type(exc).__name__, one_line(exc)), status_code=status
        )

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        problems = []
        for e in exc.errors():
            where, *rest = e.get("loc", ("request",))
            name = ".".join(str(x) for x in rest)
            kind = {"query": "query parameter", "path": "path parameter"}.get(where, where)
            problems.append(f"{kind} {name}: {e.get('msg')}")
        message = "; ".join(problems) or "invalid request"
        return JSONResponse(error_body(422, "ValidationError", message), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        message = f"{request.method} {request.url.path}: {exc.detail}"
        if exc.status_code == 404:
            message += (
                "; routes: POST /v1/plans, GET /v1/parts[/NAME], GET /healthz, GET /metrics, /docs"
            )
        return JSONResponse(
            error_body(exc.status_code, "HTTPError", message),
            status_code=exc.status_code,
            headers=getattr(exc, "headers", None),
        )

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        return internal_error_response(request, exc)


def internal_error_response(request: Request, exc: BaseException) -> JSONResponse:
    """500: the exception and its traceback go to the log under the request's id; the
    client gets the id alone."""
    request_id = getattr(request.state, "request_id", None) or secrets.token_hex(8)
    log.error(
        "internal error, request id %s (%s %s)",
        request_id,
        request.method,
        request.url.path,
        exc_info=(type(exc), exc, exc.__traceback__),
    )
    return JSONResponse(
        internal_body(request_id), status_code=500, headers={"X-Request-Id": request_id}
    )
