"""A fixed set of warm planner processes behind a bounded, per-client fair queue,
with a hard deadline.

Why not ``concurrent.futures.ProcessPoolExecutor``: a request past its deadline must
be able to stop *its* worker, and killing one process of an executor breaks every
other request it is running. Here each worker has its own pipe; a job is handed to
an idle worker, a blocking round trip runs in a thread (the event loop stays free),
and a worker that misses the deadline or dies is killed and replaced by a fresh one
while the others carry on. A worker that dies while idle is noticed before it is
handed a job (and by a watchdog each second), so no request is sent to it.

Admission and the order of service are planner.service.fair's: at most ``workers``
jobs run and ``queue`` wait, each client within its own limits; more are refused at
once (HTTP 429 with Retry-After). A request cancelled while it waits (its client went
away) is dropped without being planned; one cancelled while its worker plans lets the
worker finish (stopping it would cost a restart) and its answer is discarded.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import logging
import math
import multiprocessing
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from planner.service.config import ServiceConfig
from planner.service.errors import ServiceError
from planner.service.fair import FairDispatcher
from planner.service.worker import FAILED, READY, worker_main

log = logging.getLogger("graspdb.service")

STARTUP_TIMEOUT = 120.0  # [s] to import the planner and load the robot (2 shared cores)
STOP_TIMEOUT = 5.0  # [s] for a worker to exit when asked, before it is killed
WATCH_PERIOD = 1.0  # [s] between checks that idle workers are alive
ANONYMOUS = "anonymous"  # the client of every request when the service has no tokens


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
    seconds: float = 0.0  # [s] on the worker (the round trip)


class WorkerPool:
    """``workers`` planner processes; ``run`` hands a job to one of them."""

    def __init__(self, config: ServiceConfig):
        self.config = config
        self.n_workers = config.n_workers
        self.queue_size = config.n_queue
        self._ctx = multiprocessing.get_context("spawn")
        self._ids = itertools.count(1)
        self.dispatcher: FairDispatcher[Worker] = FairDispatcher(
            self.queue_size,
            config.n_client_concurrency,
            config.n_client_queue,
            usable=lambda w: w.process.is_alive(),
            discard=self._dead_while_idle,
            retry_after=self.retry_after,
        )
        self._threads = ThreadPoolExecutor(
            max_workers=2 * self.n_workers, thread_name_prefix="graspdb-pool"
        )
        self._all: set[Worker] = set()
        self._tasks: set[asyncio.Task] = set()
        self.busy = 0  # running on a worker
        self.restarting = 0
        self.restarts: Counter[str] = Counter()  # reason -> workers replaced
        self.served = 0
        self.dropped = 0  # cancelled while waiting: never planned
        self.abandoned = 0  # cancelled while planning: answer discarded
        self.job_seconds = 1.0  # [s] moving average of a job's time on a worker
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
                self.dispatcher.put(r)
        errors = [r for r in results if isinstance(r, BaseException)]
        if errors:
            await self.close()
            raise errors[0]
        self._background(self._watch())

    async def close(self) -> None:
        """Stop idle workers politely, the rest by force; returns when all have exited."""
        self.closing = True
        self.dispatcher.cancel_all(
            ServiceError(503, "ShuttingDown", "the service is shutting down")
        )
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

    def _background(self, coro) -> None:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _watch(self) -> None:
        """Replace idle workers that died (killed, out of memory) before a job finds them."""
        while not self.closing:
            await asyncio.sleep(WATCH_PERIOD)
            for w in self.dispatcher.idle_workers():
                if not w.process.is_alive() and self.dispatcher.take_idle(w):
                    self._dead_while_idle(w)

    def _dead_while_idle(self, worker: Worker) -> None:
        log.warning(
            "worker %s exited while idle (status %s): replacing it",
            worker.process.name,
            worker.process.exitcode,
        )
        self._background(self._replace(worker, "died_idle"))

    # -- jobs --------------------------------------------------------------------------

    @property
    def ready(self) -> int:
        """Idle workers that are alive: one that died idle is not ready even before the
        watcher replaces it (``/healthz`` must not count it)."""
        return sum(w.process.is_alive() for w in self.dispatcher.idle_workers())

    @property
    def waiting(self) -> int:
        return self.dispatcher.waiting

    def retry_after(self) -> int:
        """Seconds a refused client should wait: about one job's time on a worker."""
        return max(1, math.ceil(self.job_seconds))

    async def run(self, job: tuple, time_limit: float, client: str = ANONYMOUS) -> Answer:
        """Run ``job`` for ``client`` on a worker. The worker gets ``time_limit + grace``
        seconds from the moment it starts; queue time is bounded by the queue's size and
        the per-client limits, not by a clock."""
        if self.closing:
            raise ServiceError(503, "ShuttingDown", "the service is shutting down")
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        try:
            worker = await self.dispatcher.acquire(client)
        except asyncio.CancelledError:
            self.dropped += 1
            raise
        waited = loop.time() - t0
        self.busy += 1
        deadline = time_limit + self.config.grace
        fut = self._threads.submit(_round_trip, worker, job, deadline)
        # The worker goes back (or is replaced) when its answer is in, even if this request
        # was cancelled meanwhile: the callback, not the awaiting coroutine, releases it, and
        # the client keeps its slot until then (disconnecting does not buy more workers).
        fut.add_done_callback(lambda f: loop.call_soon_threadsafe(self._release, worker, client, f))
        try:
            answer = await asyncio.shield(asyncio.wrap_future(fut))
        except asyncio.CancelledError:
            self.abandoned += 1
            raise
        return dataclasses.replace(answer, waited=waited)

    def _release(self, worker: Worker, client: str, fut) -> None:
        self.busy -= 1
        self.served += 1
        worker.jobs += 1
        answer = fut.result() if not fut.cancelled() and fut.exception() is None else None
        if answer is not None:
            # A slow-moving average: Retry-After should not jump with one odd query.
            self.job_seconds += 0.2 * (answer.seconds - self.job_seconds)
        self.dispatcher.finish(client)
        if self.closing:
            return
        if answer is not None and answer.kind in ("plan", "error"):
            self.dispatcher.put(worker)
            return
        reason = answer.kind if answer is not None else "failed"
        log.warning("worker %s %s: replacing it", worker.process.name, reason)
        self._background(self._replace(worker, reason))

    async def _replace(self, worker: Worker, reason: str) -> None:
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
        self.restarts[reason] += 1
        if self.closing:
            await loop.run_in_executor(None, self._stop_all, [new])
            return
        self._all.add(new)
        self.dispatcher.put(new)

    def stats(self) -> dict:
        return dict(
            workers=self.n_workers,
            ready=self.ready,
            busy=self.busy,
            restarting=self.restarting,
            waiting=self.waiting,
            queue=self.queue_size,
            served=self.served,
            restarts=sum(self.restarts.values()),
        )


def _round_trip(worker: Worker, job: tuple, deadline: float) -> Answer:
    """Send a job and wait for its answer at most ``deadline`` seconds (in a thread)."""
    t0 = time.perf_counter()
    try:
        worker.conn.send(job)
        if not worker.conn.poll(deadline):
            return Answer("deadline", (deadline,), seconds=time.perf_counter() - t0)
        answer = worker.conn.recv()
    except (EOFError, OSError):
        # The pipe breaks when the process dies; wait for it so the exit status is known.
        worker.process.join(STOP_TIMEOUT)
        return Answer("crashed", (worker.process.exitcode,), seconds=time.perf_counter() - t0)
    return Answer(answer[0], tuple(answer[1:]), seconds=time.perf_counter() - t0)


def _kill(proc: BaseProcess) -> None:
    if proc.is_alive():
        proc.kill()
    proc.join(STOP_TIMEOUT)


def _discard(worker: Worker) -> None:
    _kill(worker.process)
    worker.conn.close()
