"""The planner worker process: opened once, warm, answering plan jobs over a pipe.

A worker is started by ``multiprocessing`` with the *spawn* method (a fresh
interpreter: pinocchio, coal and OMPL are not fork-safe once loaded), opens the
database and loads the robot model before it reports ready, then answers one job
at a time. Jobs and answers are plain tuples of JSON-safe values; the plan itself
travels as JSON text, encoded here so the server process never re-serialises it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time
import traceback
from multiprocessing.connection import Connection

# A job: ("plan", task dict, seed, time_limit [s], dt [s][, simulate]) or None (stop).
# An answer: ("plan", status, stopped or None, plan JSON text, timings [s],
#          search.complete: True / False for an infeasible plan, None for a found one)
#         or ("error", http status, error type, one-line message, traceback or None).
READY = "ready"
FAILED = "failed"

# parse_task names the request in its messages; the build hint names the client's task
# file, since the server cannot know it (the client has the TOML with its mesh paths).
REQUEST_SOURCE = "request"
BUILD_HINT_SOURCE = "TASK.toml"


class _State:
    """What a worker keeps between jobs: the database (reopened when its file is
    replaced, no connection held between jobs) and the robot model, loaded once."""

    def __init__(self, db_url: str):
        import numpy as np

        from planner.robot.robots import robot_for, robot_names, robot_spec
        from planner.service.database import LiveDatabase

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
        from planner.service.errors import one_line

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
    from graspdb.errors import GraspdbError
    from planner.service.errors import one_line, status_for

    try:
        kind, data, seed, time_limit, dt, *more = job
        if kind != "plan":
            raise ValueError(f"unknown job kind {kind!r}")
        return _plan(state, data, seed, time_limit, dt, simulate=bool(more and more[0]))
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


def _plan(
    state: _State, data: dict, seed: int, time_limit: float, dt: float, simulate: bool = False
) -> tuple:
    from graspdb.parts.task import parse_task
    from planner.assembly.search import Options, plan_problem
    from planner.query.problem import load_problem

    t0 = time.perf_counter()
    task = parse_task(data, source=REQUEST_SOURCE)
    task = dataclasses.replace(task, source=BUILD_HINT_SOURCE)
    options = Options(seed=seed, time_limit=time_limit, dt=dt)
    with state.db.use() as db:
        if simulate:  # MuJoCo only when asked for (graspdb plan --simulate)
            from planner.sim.verify import simulation_verifier

            options = dataclasses.replace(options, verify=simulation_verifier(db, seed=seed))
        if task.multi:  # graspdb-task/2: the sequence planner
            from planner.assembly.sequence_plan import plan_sequence_problem
            from planner.query.sequence_problem import load_sequence_problem

            problem = load_sequence_problem(db, task)
            t1 = time.perf_counter()
            doc = plan_sequence_problem(problem, options)
        else:
            problem = load_problem(db, task)
            t1 = time.perf_counter()
            doc = plan_problem(problem, options)
        t2 = time.perf_counter()
    text = json.dumps(doc)
    t3 = time.perf_counter()
    timings = dict(resolve=t1 - t0, plan=t2 - t1, encode=t3 - t2)
    complete = doc["search"].get("complete")  # infeasible only: is "no plan" shown?
    return ("plan", doc["status"], doc["search"].get("stopped"), text, timings, complete)


def _service_wording(exc: BaseException, db_url: str) -> str:
    """The library's message, with the service's advice: the server cannot build, its
    operator can."""
    from graspdb.errors import NotFoundError
    from planner.service.errors import one_line

    msg = one_line(exc)
    if isinstance(exc, NotFoundError) and exc.command:
        msg += f": build it on the server ('graspdb {' '.join(exc.command)} --db {db_url}')"
    return msg
