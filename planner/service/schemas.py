"""OpenAPI documentation of the request and response bodies.

The task body is validated by ``graspdb.parts.task.parse_task`` (so its one-line messages
are the service's), not by pydantic: the JSON schema below only documents it.
"""

from __future__ import annotations

from pydantic import BaseModel, Field

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_VEC2 = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
_MAT4 = {
    "type": "array",
    "items": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
    "minItems": 4,
    "maxItems": 4,
}
POSE_SCHEMA = {
    "type": "object",
    "description": "{xyz, rpy} (URDF: R = Rz(yaw) Ry(pitch) Rx(roll)), {xyz, quat = [w, x, y, z]}"
    " (unit norm) or {matrix} (4x4 rigid, row-major). Metres, radians.",
    "properties": {
        "xyz": _VEC3,
        "rpy": _VEC3,
        "quat": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
        "matrix": _MAT4,
    },
}
TASK_SCHEMA = {
    "title": "graspdb-task/1 or graspdb-task/2 (stored parts)",
    "description": "The TOML task format (shared/formats/README.md) as JSON, except that each "
    "part names a stored part with `part` (its name or geometry sha256, see GET /v1/parts) "
    "instead of a `mesh` path: the service reads no files, and a `mesh` key is refused (422). "
    "A graspdb-task/2 task's disassembly graph must have been built on the server "
    "(graspdb build --task), else 404.",
    "type": "object",
    "required": ["format", "table", "parts", "assembly"],
    "properties": {
        "format": {"type": "string", "enum": ["graspdb-task/1", "graspdb-task/2"]},
        "robot": {
            "type": "object",
            "properties": {
                "model": {"type": "string", "default": "panda"},
                "base": POSE_SCHEMA,
                "start": {"type": "array", "items": {"type": "number"}},
            },
        },
        "table": {
            "type": "object",
            "required": ["height", "center", "size"],
            "properties": {"height": {"type": "number"}, "center": _VEC2, "size": _VEC2},
        },
        "parts": {
            "type": "object",
            "description": "graspdb-task/1: exactly two parts, the first listed is A, the "
            "second B. graspdb-task/2: 2 to 64 parts, each with its `assembled` pose in the "
            "assembly frame.",
            "minProperties": 2,
            "maxProperties": 64,
            "additionalProperties": {
                "type": "object",
                "required": ["part", "initial"],
                "properties": {
                    "part": {"type": "string"},
                    "initial": POSE_SCHEMA,
                    "assembled": POSE_SCHEMA,
                },
            },
        },
        "assembly": {
            "type": "object",
            "required": ["at"],
            "properties": {"relative": POSE_SCHEMA, "at": _VEC2},
            "description": "`relative` (B's frame in A's) for graspdb-task/1 only.",
        },
        "obstacles": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["size", "pose"],
                "properties": {"size": _VEC3, "pose": POSE_SCHEMA},
            },
        },
    },
}
PLAN_SCHEMA = {
    "title": "graspdb-plan/1 or graspdb-plan/2 (for a graspdb-task/2 task)",
    "description": "The plan document of shared/formats/README.md, exactly as `graspdb plan "
    "--json` writes it; parts[*].mesh is the stored mesh exported to the server's cache.",
    "type": "object",
    "required": ["format", "status", "task", "robot", "parts", "start", "search"],
    "properties": {
        "format": {"type": "string", "enum": ["graspdb-plan/1", "graspdb-plan/2"]},
        "status": {"type": "string", "enum": ["found", "infeasible"]},
        "task": {"type": "object"},
        "robot": {"type": "object"},
        "parts": {"type": "object"},
        "base_part": {"type": ["string", "null"]},
        "start": {"type": "array", "items": {"type": "number"}},
        "steps": {"type": "array", "items": {"type": "object"}},
        "search": {
            "type": "object",
            "description": "The search's account: candidates, causes, seconds, counts.",
            "properties": {
                "complete": {
                    "type": "boolean",
                    "description": "An infeasible plan only: true when no plan exists "
                    "within the planner's model (every stored grasp and placement, its "
                    "yaw grid; `graspdb plan` exits 1), false when none was found within "
                    "the limits (time, caps: exit 3; the causes name the limit). Also "
                    "sent as the Graspdb-Complete header.",
                },
                "widening": {
                    "type": "array",
                    "description": "The widening levels run: their caps and outcomes.",
                },
            },
        },
    },
}
EXAMPLE_TASK = {
    "format": "graspdb-task/1",
    "robot": {"model": "panda", "base": {"xyz": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}},
    "table": {"height": 0.0, "center": [0.5, 0.0], "size": [1.0, 1.2]},
    "parts": {
        "A": {"part": "l_block", "initial": {"xyz": [0.45, -0.25, 0.0], "rpy": [0.0, 0.0, 0.3]}},
        "B": {"part": "block", "initial": {"xyz": [0.45, 0.25, 0.0], "rpy": [0.0, 0.0, 0.0]}},
    },
    "assembly": {
        "relative": {"xyz": [0.008, 0.0, 0.0205], "rpy": [0.0, 0.0, 0.0]},
        "at": [0.5, 0.0],
    },
}


class ErrorBody(BaseModel):
    """Every error response."""

    status: int = Field(description="The HTTP status, repeated.")
    error: str = Field(description="The kind: a graspdb.errors class name or a service word.")
    message: str = Field(description="One line naming the problem (and the valid choices).")
    request_id: str | None = Field(
        None,
        description="500 only: the request's id (also its X-Request-Id header); the "
        "server's log has the error under it. The exception itself is never sent.",
    )


class TimeLimitBody(ErrorBody):
    """504: the time limit passed before a plan was found."""

    plan: dict | None = Field(
        None,
        description="The planner's infeasible plan with search.stopped, when it stopped "
        "itself; absent when the hard deadline passed and the worker was replaced.",
    )


class GripperGrasps(BaseModel):
    name: str = Field(description="The gripper (graspdb/grippers/gripper_data/NAME.toml).")
    grasps: int = Field(description="The part's grasps for it.")
    build_seconds: float


class PartSummary(BaseModel):
    name: str
    sha256: str
    placements: int
    build_seconds: float
    grippers: list[GripperGrasps] = Field(
        description="The grippers the part has grasps for (a robot plans with its own)."
    )


class Health(BaseModel):
    status: str = Field(description="'ok', 'degraded' (some workers restarting) or 'down'.")
    workers: int = Field(description="Configured worker processes.")
    ready: int = Field(description="Idle, warm workers.")
    busy: int
    restarting: int
    waiting: int = Field(description="Requests queued for a worker.")
    queue: int = Field(description="Queue size: more than workers + queue requests get 429.")
    served: int
    restarts: int
    time_limit: float = Field(description="Default and maximum time_limit [s].")
    version: str
    auth: str = Field(
        "off",
        description="'off' (no --tokens: loopback only), 'tokens' (tokens in force) or "
        "'no tokens loaded' (the token file is empty, missing or unreadable: every request "
        "that needs a token gets 401 until it is fixed; the server's log says why).",
    )
    tokens: int | None = Field(None, description="Tokens in force (null without --tokens).")
