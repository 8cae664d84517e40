"""``graspdb serve``: a long-running planner answering plan queries over HTTP.

``create_app(config)`` is the ASGI app (planner.service.app); ``serve`` runs it with
uvicorn. The pieces: ``pool`` (warm worker processes, bounded queue, hard deadline),
``worker`` (what runs in each process), ``errors`` (HTTP statuses for graspdb errors),
``schemas`` and ``docs`` (the OpenAPI documentation and the offline /docs page).
"""

from __future__ import annotations

import copy

from planner.service.config import ServiceConfig

__all__ = ["ServiceConfig", "create_app", "serve"]


def create_app(config: ServiceConfig):
    """The FastAPI app for ``config`` (imported lazily: workers never need FastAPI)."""
    from planner.service.app import create_app as _create

    return _create(config)


def serve(config: ServiceConfig, host: str = "127.0.0.1", port: int = 8000) -> None:
    """Run the service until interrupted (SIGINT/SIGTERM stop it and its workers)."""
    import uvicorn
    from uvicorn.config import LOGGING_CONFIG

    log_config = copy.deepcopy(LOGGING_CONFIG)
    log_config["loggers"]["graspdb"] = {
        "handlers": ["default"],
        "level": "INFO",
        "propagate": False,
    }
    uvicorn.run(
        create_app(config),
        host=host,
        port=port,
        log_config=log_config,
        # Requests still running at shutdown get this long, then their workers are killed.
        timeout_graceful_shutdown=max(1, int(config.grace)),
    )
