"""The planner worker process: opened once, warm, answering plan jobs over a pipe.

A worker is started by ``multiprocessing`` with the *spawn* method (a fresh
interpreter: pinocchio, coal and OMPL are not fork-safe once loaded), opens the
database and loads the robot model before it reports ready, then answers one job
at a time. A job carries the request as the server read it (a ``PlanRequest``: the
task parsed once, there); answers are plain tuples of JSON-safe values, and the plan itself
travels as JSON text, encoded here so the server process never re-serialises it. The
planner is imported inside the functions that run in the worker: the server process
imports this module (to start workers) and must not load pinocchio, coal and OMPL.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
import traceback
from multiprocessing.connection import Connection

import numpy as np

from graspdb.errors import GraspdbError, NotFoundError
from planner.service.database import LiveDatabase
from planner.service.errors import one_line, status_for
from planner.service.intake import PlanRequest

# A job: ("plan", planner.service.intake.PlanRequest: read once, by the server) or None
# (stop). An answer: ("plan", status, stopped or None, plan JSON text, timings [s],
#          search.complete: True / False for an infeasible plan, None for a found one)
#         or ("error", http status, error type, one-line message, traceback or None).
READY = "ready"
FAILED = "failed"


class _State:
    """What a worker keeps between jobs: the database (reopened when its file is
    replaced, no connection held between jobs) and the robot model, loaded once."""

    def __init__(self, db_url: str):
        # heavy (pinocchio): loaded in the worker only, not in the server process
        from planner.robot.robots import robot_for, robot_names, robot_spec

        self.db = LiveDatabase(db_url)
        self.db_url = db_url
        for model in robot_names():  # loaded once, before the first query pays for it
            robot_for(robot_spec(model), np.eye(4))


def worker_main(conn: Connection, db_url: str) -> None:
    """Process entry point: warm up, report ready, then serve jobs until told to stop."""
    # Ctrl-C in the terminal reaches the whole process group; the server stops us itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        state = _State(db_url)
    except BaseException as exc:  # noqa: BLE001 - reported to the server, which exits
        conn.send((FAILED, f"{type(exc).__name__}: {one_line(exc)}"))
        return
    conn.send((READY, os.getpid()))
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):  # the server is gone
            return
        if job is None:
            return
        conn.send(run_job(state, job))


def run_job(state: _State, job: tuple) -> tuple:
    """One job -> its answer tuple; never raises for a library error."""
    try:
        kind, request = job
        if kind != "plan":
            raise ValueError(f"unknown job kind {kind!r}")
        return _plan(state, request)
    except GraspdbError as exc:
        why = _service_wording(exc, state.db_url)
        return ("error", status_for(exc), type(exc).__name__, why, None)
    except Exception as exc:  # noqa: BLE001 - a bug: 500 with the traceback logged
        return (
            "error",
            500,
            "InternalError",
            f"{type(exc).__name__}: {one_line(exc)}",
            traceback.format_exc(),
        )


def _plan(state: _State, request: PlanRequest) -> tuple:
    """Plan a request (parsed by the server; its parts are looked up here, once)."""
    # heavy (pinocchio, coal, OMPL): loaded in the worker only, not in the server process
    from planner import Options, plan

    seed = request.seed
    options = Options(seed=seed, time_limit=request.time_limit, dt=request.dt)
    t0 = time.perf_counter()
    with state.db.use() as db:
        if request.simulate:  # MuJoCo only when asked for (graspdb plan --simulate)
            from planner.sim.verify import simulation_verifier

            options = dataclasses.replace(options, verify=simulation_verifier(db, seed=seed))
        t1 = time.perf_counter()
        result = plan(db, request.task, options)
    t2 = time.perf_counter()
    text = json.dumps(result.document)
    t3 = time.perf_counter()
    timings = dict(resolve=t1 - t0 + result.resolve_seconds, plan=result.plan_seconds,
                   encode=t3 - t2)  # fmt: skip
    return ("plan", str(result.status), result.stopped, text, timings, result.complete)


def _service_wording(exc: BaseException, db_url: str) -> str:
    """The library's message, with the service's advice: the server cannot build, its
    operator can."""
    msg = one_line(exc)
    if isinstance(exc, NotFoundError) and exc.command:
        msg += f": build it on the server ('graspdb {' '.join(exc.command)} --db {db_url}')"
    return msg
