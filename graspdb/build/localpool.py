"""A build's items on forked processes of this machine: the local default executor.

:class:`ForkExecutor` has the interface of ``graspdb.build.fanout.SerialExecutor`` (``part``,
``pair``, ``as_completed``, ``cancel``, ``map``) and computes the same pure tasks
(``fanout.part_task``, ``fanout.pair_task``) on a ``concurrent.futures``
ProcessPoolExecutor whose workers are *forked* from this process when the items are
ready: they start in milliseconds with every module this process has imported and
every cache it has filled (a Dask LocalCluster starts new interpreters, about 1.5 s on
two cores, which eats the gain of a two-part build).

Results come back in the serial executor's order (each pair once its parts are done,
else the next part, as submitted), whatever order the processes finish in: the runner
then writes the same rows in the same transactions, in the same order, as a serial
build (the same row ids too). Only this process writes the database. Inputs and rows
cross the process boundary with pickle between our own processes, as Dask's transport
does; nothing read from the database or a request is unpickled.

With fewer than two parts to compute, or ``jobs`` < 2, nothing is forked: the items are
computed here, with the per-stage progress of a serial build.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import dataclasses
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

import numpy as np

from graspdb import tolerances as tol
from graspdb.build.fanout import DaskExecutor, ItemError, Outcome, SerialExecutor, _Job, pair_task
from graspdb.build.partrows import Progress
from graspdb.errors import BuildError
from graspdb.parts.part import Part

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _worker_init(parent: int) -> None:
    """A forked build worker's initializer.

    - SIGTERM kills it (the default action): the pool terminates the other workers when
      one dies, and a Python handler inherited from the parent (a test runner's, a
      server's) would let a worker blocked writing its result retry the write forever,
      and the pool's join with it. SIGINT is ignored: Ctrl-C interrupts the build
      process, which terminates its workers.
    - On Linux the kernel sends it SIGKILL when the build process dies, however it dies
      (a SIGKILLed build left its workers waiting on their queue forever: they hold each
      other's ends of the pipes, so none sees EOF). Elsewhere the workers outlive a
      killed build until their queue's pipe breaks.
    """
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    libc = ctypes.util.find_library("c")
    if libc and hasattr(os, "getppid"):
        try:
            ctypes.CDLL(libc, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))
        except (AttributeError, OSError):  # not Linux: no prctl
            return
        if os.getppid() != parent:  # it died before the prctl took effect
            os._exit(1)


def available_cpus() -> int:
    """CPUs this process may run on (its affinity mask, else the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        return os.cpu_count() or 1


def _guarded(fn: Callable, args: tuple) -> tuple[bool, object]:
    """In a worker: (True, value), or (False, None) when ``fn`` raised (recomputed by the
    caller, which raises the same error itself: exceptions never cross processes)."""
    try:
        value = fn(*args)
    except Exception:
        return False, None
    if isinstance(value, Part):  # its cached trimesh stays here (rebuilt from the arrays)
        value = dataclasses.replace(value, _mesh=None)
    return True, value


def _given(rows, *parts):
    """An item's task when its rows were computed ahead (``ForkExecutor.adopt`` and
    ``pairs_ahead``; a pair's also takes its parts' rows, to come after them)."""
    return rows


class ForkExecutor(SerialExecutor):
    """Items on up to ``jobs`` forked worker processes (None: one a CPU), at most one
    a part to compute."""

    def __init__(self, jobs: int | None = None, progress=None):
        if jobs is not None and (isinstance(jobs, bool) or int(jobs) < 1):
            raise BuildError(f"--jobs must be at least 1, got {jobs}")
        super().__init__(progress)
        self.jobs_max = available_cpus() if jobs is None else int(jobs)
        self._pool: ProcessPoolExecutor | None = None
        self._futs: dict[int, Future] = {}  # id(job) -> its future, while it may be needed
        self._adopted: list[tuple] = []  # (pieces, gripper dict, params, rows): see adopt
        self._ahead: list[tuple] = []  # (a, b, relative, gripper, params, future): pairs_ahead

    def __exit__(self, *exc) -> None:
        self._close(kill=any(e is not None for e in exc))
        super().__exit__(*exc)

    # ------------------------------------------------------------------ pools

    def _open(self, n: int) -> ProcessPoolExecutor:
        """A pool of ``n`` workers, forked now (the fork start method forks them all at
        the first submit, before the pool's own thread starts)."""
        self._close(kill=False)
        self._pool = ProcessPoolExecutor(
            n,
            mp_context=multiprocessing.get_context("fork"),
            initializer=_worker_init,
            initargs=(os.getpid(),),
        )
        return self._pool

    def _close(self, kill: bool) -> None:
        """Shut the pool down; ``kill``: terminate its workers first (an interrupted or
        failed build: nothing they compute would be written)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if kill:
            # No public way to stop a worker that is computing (terminate_workers is
            # Python 3.14's): its processes, if the pool still lists them.
            procs = list((getattr(pool, "_processes", None) or {}).values())
            for proc in procs:
                with contextlib.suppress(Exception):
                    proc.terminate()
            for proc in procs:  # reaped here: none is left behind as a zombie
                with contextlib.suppress(Exception):
                    proc.join(tol.LOCAL_POOL_REAP_TIMEOUT)
        pool.shutdown(wait=not kill, cancel_futures=True)

    def map(self, fn: Callable, arglists: Sequence[tuple]) -> list[Outcome]:
        """``fn(*args)`` for each of ``arglists``, on the workers when there are two or
        more (and ``jobs`` >= 2); a list of :class:`Outcome` in input order."""
        out = [Outcome(fn, tuple(a)) for a in arglists]
        n = min(self.jobs_max, len(out))
        if n < 2:
            return out  # computed here, when asked for
        pool = self._open(n)
        try:
            futs = [pool.submit(_guarded, o.fn, o.args) for o in out]
            for o, f in zip(out, futs, strict=True):
                try:
                    o.ok, o.value = f.result()
                except Exception:  # a worker died (BrokenProcessPool): computed here
                    o.ok, o.value = False, None
        except BaseException:
            self._close(kill=True)
            raise
        self._close(kill=False)
        return out

    # ------------------------------------------------------------------ items

    @property
    def eager_parts(self) -> bool:
        """Parts' rows computed ahead with their pieces are adopted (``adopt``)."""
        return self.jobs_max >= 2

    def adopt(self, pieces, gripper: dict, params, rows) -> None:
        """Rows computed ahead by ``taskbuild.pieces_and_rows``: the part item with these
        very ``pieces`` (the same object), this gripper and these parameters, built whole
        (no other gripper's grasps, no stored base), takes them rather than computing
        them again (``fanout.part_task`` is pure: the same inputs, the same rows)."""
        self._adopted.append((pieces, gripper, params, rows))

    def pairs_ahead(self, pairs: Sequence[tuple]) -> None:
        """Start ``fanout.pair_task(a, b, relative, gripper, params)`` for each of
        ``pairs`` (a, b: part rows handed to ``adopt``) on a pool, now (while the task's
        poses are checked here); the pair item of those very rows, relative pose,
        gripper and parameters takes the result (see :meth:`pair`)."""
        if not pairs:
            return
        pool = self._open(min(self.jobs_max, len(pairs)))
        for a, b, rel, g, p in pairs:
            self._ahead.append((a, b, rel, g, p, pool.submit(pair_task, a, b, rel, g, p)))

    def pair(self, label, a, b, relative, gripper, params) -> _Job:
        rows = [x.args[0] if isinstance(x, _Job) and x.fn is _given else None for x in (a, b)]
        for k, (ra, rb, rel, g, p, fut) in enumerate(self._ahead):
            same = rows[0] is ra and rows[1] is rb and g == gripper and p == params
            if same and np.array_equal(rel, relative):
                del self._ahead[k]
                try:
                    value = fut.result()
                except Exception:  # a worker died: the item computes it
                    break
                if isinstance(value, ItemError):
                    break  # its message names the pair's label: the item computes it
                # After its parts, as the pair it stands for (the same order of results)
                job = _Job(_given, (value, a, b), True)
                for dep in (a, b):
                    dep.users += 1
                self.jobs.append(job)
                return job
        return super().pair(label, a, b, relative, gripper, params)

    def part(self, label, part, gripper, params, pieces=None, also=(), base=None) -> _Job:
        for k, (dec, g, p, rows) in enumerate(self._adopted):
            if pieces is not None and pieces is dec and not also and base is None:
                if g == gripper and p == params:
                    del self._adopted[k]
                    job = _Job(_given, (rows,), False)
                    self.jobs.append(job)
                    return job
        return super().part(label, part, gripper, params, pieces, also, base)

    def as_completed(self) -> Iterator[tuple[_Job, object, BaseException | None]]:
        if self._ahead:  # pairs computed ahead that no item took: stop them
            self._ahead.clear()
            self._close(kill=True)
        todo = [j for j in self.jobs if j.fn is not _given and not j.cancelled]
        n = min(self.jobs_max, sum(not j.is_pair for j in todo) or len(todo))
        if n < 2:
            yield from super().as_completed()
            return
        pool = self._open(n)
        done = False
        try:
            yield from self._in_serial_order(pool, self._futs)
            done = True
        finally:
            self._futs.clear()
            self._close(kill=not done)

    def _launch(self, pool: ProcessPoolExecutor, futs: dict[int, Future]) -> None:
        """Submit every item not submitted yet whose inputs are computed: every part, and
        each pair whose parts' results are in."""
        for j in self.jobs:
            if id(j) in futs or j.cancelled or j.done:
                continue
            deps = [a for a in j.args if isinstance(a, _Job)]
            if any(d.cancelled for d in deps):
                continue  # its group has failed: the runner never asks for it
            if any(id(d) not in futs or not futs[id(d)].done() for d in deps):
                continue
            if any(futs[id(d)].exception() is not None for d in deps):
                continue  # its part was lost: the runner fails the pair
            if j.fn is _given:  # rows computed ahead: no worker needed
                futs[id(j)] = fut = Future()
                fut.set_result(j.args[0])
                continue
            args = tuple(futs[id(a)].result() if isinstance(a, _Job) else a for a in j.args)
            if not j.is_pair:
                args = (*args[:4], None, *args[5:])  # no progress from a worker
            futs[id(j)] = pool.submit(j.fn, *args)

    def _next(self) -> _Job | None:
        """The item a serial build yields next (``SerialExecutor.as_completed``'s rule)."""
        live = [j for j in self.jobs if not (j.done or j.cancelled)]
        ready = [j for j in live if j.is_pair and self._ready(j)] or [
            j for j in live if not j.is_pair
        ]
        return ready[0] if ready else None

    def _in_serial_order(self, pool, futs) -> Iterator[tuple[_Job, object, BaseException | None]]:
        while (job := self._next()) is not None:
            self._launch(pool, futs)
            if id(job) not in futs:  # a pair of a lost part: reported as lost too
                job.done = True
                yield job, None, BuildError("lost: one of its parts' processes died")
                continue
            fut = futs[id(job)]
            while not fut.done():
                pending = [f for f in futs.values() if not f.done()]
                wait(pending, return_when=FIRST_COMPLETED)
                self._launch(pool, futs)
            exc = fut.exception()
            job.value, job.done = (None if exc is not None else fut.result()), True
            yield job, job.value, exc
            # As the serial executor: a part's rows are let go once its pairs have them.
            for dep in [a for a in job.args if isinstance(a, _Job)]:
                dep.users -= 1
                if dep.users == 0:
                    dep.value = None
                    futs.pop(id(dep), None)
            if job.users == 0:
                job.value = None
                futs.pop(id(job), None)

    def cancel(self, job: _Job) -> None:
        super().cancel(job)
        fut = self._futs.get(id(job))
        if fut is not None:
            fut.cancel()  # not started yet: never computed


def open_executor(
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
    jobs: int | None = None,
):
    """The executor for ``--workers N`` / ``--scheduler ADDRESS`` (Dask), else for
    ``--jobs N``: forked processes of this machine (``graspdb.build.localpool``; None: one a
    CPU, at most one a part; 1: serial, in this process).

    Raises BuildError for ``workers`` or ``jobs`` < 1, Dask and ``jobs`` both given, a
    malformed address or a scheduler that cannot be reached (checked here, before
    anything is built).
    """
    if workers is None and scheduler is None:
        if jobs is not None and (isinstance(jobs, bool) or int(jobs) < 1):
            raise BuildError(f"--jobs must be at least 1, got {jobs}")
        if jobs == 1:
            return SerialExecutor(progress)
        return ForkExecutor(jobs, progress)
    if workers is not None and scheduler is not None:
        raise BuildError(
            "give --workers (a local cluster) or --scheduler (a running one), not both"
        )
    if jobs is not None:
        raise BuildError("--jobs is for a build on this machine: give it or --workers/--scheduler")
    return DaskExecutor(workers=workers, scheduler=scheduler)
