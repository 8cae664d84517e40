"""A fixed set of warm planner processes behind a bounded queue, with a hard deadline.

Why not ``concurrent.futures.ProcessPoolExecutor``: a request past its deadline must
be able to stop *its* worker, and killing one process of an executor breaks every
other request it is running. Here each worker has its own pipe; a job is handed to
an idle worker, a blocking round trip runs in a thread (the event loop stays free),
and a worker that misses the deadline or dies is killed and replaced by a fresh one
while the others carry on.

Admission is decided on the event loop (one thread, so plain counters): at most
``workers`` jobs run and ``queue`` wait; one more is refused at once (HTTP 429).
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import logging
import multiprocessing
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from planner.service.config import ServiceConfig
from planner.service.errors import ServiceError
from planner.service.worker import FAILED, READY, worker_main

log = logging.getLogger("graspdb.service")

STARTUP_TIMEOUT = 120.0  # [s] to import the planner and load the robot (2 shared cores)
STOP_TIMEOUT = 5.0  # [s] for a worker to exit when asked, before it is killed


@dataclass(eq=False)  # identity: workers live in a set
class Worker:
    """One planner process and the server's end of its pipe."""

    process: BaseProcess
    conn: Connection
    jobs: int = 0


@dataclass(frozen=True)
class Answer:
    """What a worker said about a job (see planner.service.worker for the tuples)."""

    kind: str  # "plan" | "error" | "deadline" | "crashed"
    payload: tuple = ()
    waited: float = 0.0  # [s] in the queue before a worker took the job


class WorkerPool:
    """``workers`` planner processes; ``run`` hands a job to one of them."""

    def __init__(self, config: ServiceConfig):
        self.config = config
        self.n_workers = config.n_workers
        self.queue_size = config.n_queue
        self._ctx = multiprocessing.get_context("spawn")
        self._ids = itertools.count(1)
        self._idle: asyncio.Queue[Worker] = asyncio.Queue()
        self._threads = ThreadPoolExecutor(
            max_workers=2 * self.n_workers, thread_name_prefix="graspdb-pool"
        )
        self._all: set[Worker] = set()
        self._tasks: set[asyncio.Task] = set()
        self.waiting = 0  # admitted, no worker yet
        self.busy = 0  # running on a worker
        self.restarting = 0
        self.restarts = 0
        self.served = 0
        self.closing = False

    # -- lifecycle ---------------------------------------------------------------------

    async def start(self) -> None:
        """Start every worker and wait until each is warm; raises if one cannot start."""
        loop = asyncio.get_running_loop()
        spawns = [loop.run_in_executor(self._threads, self._spawn) for _ in range(self.n_workers)]
        results = await asyncio.gather(*spawns, return_exceptions=True)
        for r in results:
            if isinstance(r, Worker):
                self._all.add(r)
                self._idle.put_nowait(r)
        errors = [r for r in results if isinstance(r, BaseException)]
        if errors:
            await self.close()
            raise errors[0]

    async def close(self) -> None:
        """Stop idle workers politely, the rest by force; returns when all have exited."""
        self.closing = True
        for t in list(self._tasks):
            t.cancel()
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, self._stop_all, list(self._all))
        self._all.clear()
        self._threads.shutdown(wait=False, cancel_futures=True)

    def _spawn(self) -> Worker:
        """A new worker, warm (blocking: run in a thread)."""
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(
            target=worker_main,
            args=(child, self.config.db_url),
            name=f"graspdb-worker-{next(self._ids)}",
            daemon=True,
        )
        proc.start()
        child.close()
        try:
            if not parent.poll(STARTUP_TIMEOUT):
                raise ServiceError(503, "WorkerStartError", "a worker did not start in time")
            status, info = parent.recv()
        except (EOFError, OSError):
            status, info = FAILED, f"the worker exited with status {proc.exitcode}"
        except ServiceError:
            _kill(proc)
            raise
        if status != READY:
            _kill(proc)
            raise ServiceError(503, "WorkerStartError", f"a worker could not start: {info}")
        return Worker(proc, parent)

    def _stop_all(self, workers: list[Worker]) -> None:
        for w in workers:
            try:
                w.conn.send(None)
            except OSError:
                pass
        for w in workers:
            w.process.join(STOP_TIMEOUT)
            _kill(w.process)
            w.conn.close()

    # -- jobs --------------------------------------------------------------------------

    @property
    def ready(self) -> int:
        return self._idle.qsize()

    async def run(self, job: tuple, time_limit: float) -> Answer:
        """Run ``job`` on a worker. The worker gets ``time_limit + grace`` seconds from the
        moment it starts; queue time is bounded by the queue's size, not by a clock."""
        if self.closing:
            raise ServiceError(503, "ShuttingDown", "the service is shutting down")
        if self.waiting + self.busy >= self.n_workers + self.queue_size:
            raise ServiceError(
                429,
                "QueueFull",
                f"all {self.n_workers} workers are busy and the queue of {self.queue_size} "
                "is full: retry later",
            )
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        self.waiting += 1
        try:
            worker = await self._idle.get()
        finally:
            self.waiting -= 1
        waited = loop.time() - t0
        self.busy += 1
        deadline = time_limit + self.config.grace
        fut = self._threads.submit(_round_trip, worker, job, deadline)
        # The worker goes back (or is replaced) when its answer is in, even if this request
        # was cancelled meanwhile: the callback, not the awaiting coroutine, releases it.
        fut.add_done_callback(lambda f: loop.call_soon_threadsafe(self._release, worker, f))
        answer = await asyncio.shield(asyncio.wrap_future(fut))
        return dataclasses.replace(answer, waited=waited)

    def _release(self, worker: Worker, fut) -> None:
        self.busy -= 1
        self.served += 1
        worker.jobs += 1
        answer = fut.result() if not fut.cancelled() and fut.exception() is None else None
        if answer is not None and answer.kind in ("plan", "error") and not self.closing:
            self._idle.put_nowait(worker)
            return
        if self.closing:
            return
        reason = answer.kind if answer is not None else "failed"
        log.warning("worker %s %s: replacing it", worker.process.name, reason)
        task = asyncio.ensure_future(self._replace(worker))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _replace(self, worker: Worker) -> None:
        loop = asyncio.get_running_loop()
        self._all.discard(worker)
        self.restarting += 1
        try:
            await loop.run_in_executor(self._threads, _discard, worker)
            new = await loop.run_in_executor(self._threads, self._spawn)
        except Exception as exc:  # noqa: BLE001 - the pool shrinks; /healthz shows it
            log.error("could not replace worker %s: %s", worker.process.name, exc)
            return
        finally:
            self.restarting -= 1
        self.restarts += 1
        if self.closing:
            await loop.run_in_executor(None, self._stop_all, [new])
            return
        self._all.add(new)
        self._idle.put_nowait(new)

    def stats(self) -> dict:
        return dict(
            workers=self.n_workers,
            ready=self.ready,
            busy=self.busy,
            restarting=self.restarting,
            waiting=self.waiting,
            queue=self.queue_size,
            served=self.served,
            restarts=self.restarts,
        )


def _round_trip(worker: Worker, job: tuple, deadline: float) -> Answer:
    """Send a job and wait for its answer at most ``deadline`` seconds (in a thread)."""
    try:
        worker.conn.send(job)
        if not worker.conn.poll(deadline):
            return Answer("deadline", (deadline,))
        answer = worker.conn.recv()
    except (EOFError, OSError):
        return Answer("crashed", (worker.process.exitcode,))
    return Answer(answer[0], tuple(answer[1:]))


def _kill(proc: BaseProcess) -> None:
    if proc.is_alive():
        proc.kill()
    proc.join(STOP_TIMEOUT)


def _discard(worker: Worker) -> None:
    _kill(worker.process)
    worker.conn.close()
