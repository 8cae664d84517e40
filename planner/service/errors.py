"""HTTP status codes for graspdb errors, and the one JSON error shape every route returns.

An error body is ``{"status": 404, "error": "NotFoundError", "message": "<one line>"}``;
``message`` is the library's own one-line text (graspdb.errors), so the service and the
CLI say the same thing about the same problem.
"""

from __future__ import annotations

from graspdb.errors import (
    GraspdbError,
    NotFoundError,
    PlanningError,
    PoseError,
    SchemaError,
    TaskError,
)

# Most specific first: the first class in an exception's MRO that is listed decides.
STATUS: dict[type[BaseException], int] = {
    NotFoundError: 404,  # an unknown stored part or assembly
    PoseError: 422,  # a pose value: NaN, non-orthonormal, non-unit quaternion, bad spec
    TaskError: 400,  # a task that is wrong as a whole: format, sections, physics
    SchemaError: 503,  # the server's database is unreadable: not the client's fault
    PlanningError: 500,  # the planner could not run on stored data
    GraspdbError: 500,
}


class ServiceConfigError(GraspdbError):
    """The service cannot start as asked: a malformed or unsafe token file, or a public
    address without authentication (the CLI prints it on one line, exit status 2)."""


class ServiceError(Exception):
    """A request the service refuses, with its HTTP status and a one-line message;
    ``headers`` go on the response (429's Retry-After)."""

    def __init__(self, status: int, error: str, message: str, headers: dict | None = None, **extra):
        super().__init__(message)
        self.status = status
        self.error = error
        self.message = message
        self.headers = headers
        self.extra = extra


def status_for(exc: BaseException) -> int:
    """The HTTP status of a library exception (500 for anything unexpected)."""
    for cls in type(exc).__mro__:
        if cls in STATUS:
            return STATUS[cls]
    return 500


def one_line(exc: BaseException) -> str:
    """The exception's message on one line (library messages already are)."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def error_body(status: int, error: str, message: str, **extra) -> dict:
    """The JSON error document."""
    return dict(status=status, error=error, message=message, **extra)


def internal_body(request_id: str) -> dict:
    """A 500's body: the request id only. The exception's type, message and traceback are
    the server's log's (under the same id), never the client's: they can name files,
    queries and library internals."""
    return error_body(
        500,
        "InternalError",
        f"an internal error in the server; its operator finds the details in the server's "
        f"log under request id {request_id}",
        request_id=request_id,
    )
