"""``graspdb serve``: a long-running planner answering plan queries over HTTP.

``create_app(config)`` is the ASGI app (planner.service.app); ``serve`` runs it with
uvicorn. The pieces: ``pool`` (warm worker processes, hard deadline) and ``fair``
(bounded queue, per-client limits, fair order), ``intake`` (a request read and parsed
once, before it takes a queue slot), ``worker`` (what runs in each process),
``database`` (the served file, reopened when replaced), ``tokens`` (bearer tokens),
``access`` (the token check, access log and request metrics), ``answers`` (a plan
request from the queue to its response), ``metrics`` (Prometheus),
``errors`` (HTTP statuses for graspdb errors), ``schemas`` and ``docs`` (the OpenAPI
documentation and the offline /docs page).
"""

from __future__ import annotations

import copy

from planner.service.config import ServiceConfig, check_bind

__all__ = ["ServiceConfig", "create_app", "serve"]


def create_app(config: ServiceConfig):
    """The FastAPI app for ``config`` (imported lazily: workers never need FastAPI)."""
    from planner.service.app import create_app as _create  # heavy: FastAPI (not in workers)

    return _create(config)


def serve(config: ServiceConfig, host: str = "127.0.0.1", port: int = 8000) -> None:
    """Run the service until interrupted (SIGINT/SIGTERM stop it and its workers).

    Raises ServiceConfigError before anything starts for a non-loopback ``host`` without
    tokens, or a missing, malformed or unsafe token file. The access log (one JSON object
    a line) goes to stdout, everything else to stderr.
    """
    import uvicorn  # heavy: the HTTP server, only when serving
    from uvicorn.config import LOGGING_CONFIG

    check_bind(host, config.tokens)
    app = create_app(config)  # reads the token file
    log_config = copy.deepcopy(LOGGING_CONFIG)
    log_config["formatters"]["json_lines"] = {"format": "%(message)s"}
    log_config["handlers"]["json_lines"] = {
        "class": "logging.StreamHandler",
        "formatter": "json_lines",
        "stream": "ext://sys.stdout",
    }
    log_config["loggers"]["graspdb"] = {
        "handlers": ["default"],
        "level": "INFO",
        "propagate": False,
    }
    log_config["loggers"]["graspdb.access"] = {
        "handlers": ["json_lines"],
        "level": "INFO",
        "propagate": False,
    }
    uvicorn.run(
        app,
        host=host,
        port=port,
        log_config=log_config,
        access_log=False,  # ours (graspdb.access) names the client and the plan's status
        # Requests still running at shutdown get this long, then their workers are killed.
        timeout_graceful_shutdown=max(1, int(config.grace)),
    )
