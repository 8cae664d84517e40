"""Where a build's items are computed: in this process, or on a Dask cluster.

Two executors with one interface (``part``, ``pair``, ``as_completed``, ``cancel``):

- :class:`SerialExecutor`: in this process, one item after another (the default);
- :class:`DaskExecutor`: a ``distributed`` cluster, either started here
  (``LocalCluster``: worker processes with one thread each, no dashboard, bound to
  127.0.0.1) or an existing one reached through its scheduler. One task per part, one
  per pair; a pair's task takes its parts' tasks as inputs, so Dask runs it once they
  are done, where their results already are.

The tasks (:func:`part_task`, :func:`pair_task`) are pure: plain inputs (a part's
arrays, the gripper as a dict, frozen parameter dataclasses) to plain rows (dataclasses
of numpy arrays and builtins). Dask moves them between our own processes with its
pickle-based transport; nothing read from the database or from a request is ever
unpickled. Workers never touch the database: the client writes every row.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import re
import threading
import traceback
import uuid
import warnings
from asyncio import CancelledError
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspdb import tolerances as tol
from graspdb.build.pairside import GraspSetBuild, PairSide, pair_rows, side_from_rows, side_from_set
from graspdb.build.partrows import BuildParams, Progress, grasp_set_rows, part_rows
from graspdb.errors import BuildError, GraspdbError
from graspdb.geometry.decompose import Decomposition
from graspdb.grippers.gripper import Gripper
from graspdb.pairs.pairparams import AssemblyParams
from graspdb.parts.part import Part
from graspdb.store import AssemblyRows, PartRows


@dataclass(frozen=True)
class ItemError:
    """A task's answer when its item cannot be built (a GraspdbError's message)."""

    label: str
    message: str


def transport_part(part: Part) -> Part:
    """The part as sent to a task: its arrays only (not the file's bytes; the client keeps
    them and puts them back into the rows it writes)."""
    return dataclasses.replace(part, source_bytes=b"", _mesh=None)


def _item_error(label: str, exc: Exception) -> ItemError:
    """A GraspdbError's message; for anything else (a bug), its type, message and where
    it was raised, since its traceback stays in the task."""
    if isinstance(exc, GraspdbError):
        return ItemError(label, str(exc))
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""
    return ItemError(label, f"{type(exc).__name__}: {_first_line(exc)}{where}")


def part_task(
    part: Part,
    gripper: dict,
    params: BuildParams,
    pieces: Decomposition | None = None,
    progress: Progress | None = None,
    also: tuple[dict, ...] = (),
    base: PairSide | None = None,
) -> PartRows | GraspSetBuild | ItemError:
    """One part's rows (``graspdb.build.partrows.part_rows``, with the grasps of ``gripper`` and of
    each of ``also``), or, given the stored part's ``base`` side, only its grasps for
    ``gripper`` on the stored pieces and placements (a GraspSetBuild); or ItemError
    saying why not.

    Never raises: an error comes back as a plain value, like the rows (Dask's own
    exception transport can fail on some tracebacks and leave the client waiting)."""
    try:
        g = Gripper.from_dict(gripper)
        if base is not None:

            def report(stage: str, frac: float) -> None:
                if progress is not None:
                    progress(part.name, stage, frac)

            poses = base.placements.part_in_table
            return GraspSetBuild(base, grasp_set_rows(part, base.pieces, poses, g, params, report))
        others = [Gripper.from_dict(d) for d in also]
        return part_rows(part, g, params, progress, pieces, also=others)
    except Exception as exc:
        return _item_error(part.name, exc)


def pair_task(
    a: PartRows | GraspSetBuild | PairSide | ItemError,
    b: PartRows | GraspSetBuild | PairSide | ItemError,
    relative: np.ndarray,
    gripper: dict,
    params: AssemblyParams,
    label: str = "",
) -> AssemblyRows | ItemError:
    """One pair's rows from its parts' rows (fresh or stored) for ``gripper``, or
    ItemError saying why not (never raises, as :func:`part_task`)."""
    for x in (a, b):
        if isinstance(x, ItemError):
            return ItemError(label, f"not built: part {x.label} failed")
    try:
        g = Gripper.from_dict(gripper)
        sa, sb = (_side_of(x, g) for x in (a, b))
        return pair_rows(sa, sb, relative, g, params)
    except Exception as exc:
        return _item_error(label, exc)


def _side_of(x: PartRows | GraspSetBuild | PairSide, gripper: Gripper) -> PairSide:
    if isinstance(x, PairSide):
        return x
    if isinstance(x, GraspSetBuild):
        return side_from_set(x)
    return side_from_rows(x, gripper)


# ---------------------------------------------------------------------- in process


class Outcome:
    """One input of an executor's ``map``: its value, computed in a worker
    (``graspdb.build.localpool.ForkExecutor``) or, when that failed or nothing was forked,
    computed here by :meth:`get`, so that an error is raised here, where and as a
    serial computation raises it."""

    def __init__(self, fn: Callable, args: tuple):
        self.fn, self.args = fn, args
        self.ok, self.value = False, None

    def get(self):
        if not self.ok:
            self.value, self.ok = self.fn(*self.args), True
        return self.value


@dataclass(eq=False)
class _Job:
    fn: Callable
    args: tuple
    is_pair: bool
    done: bool = False
    cancelled: bool = False
    value: object = None
    users: int = 0  # pairs still to compute from this part's rows


class SerialExecutor:
    """Items computed in this process when :meth:`as_completed` asks for them: each pair
    as soon as its parts are done, else the next part, in the order submitted."""

    def __init__(self, progress: Progress | None = None):
        self.progress = progress
        self.jobs: list[_Job] = []

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(self, *exc) -> None:
        self.jobs.clear()

    def part(self, label, part, gripper, params, pieces=None, also=(), base=None) -> _Job:
        job = _Job(part_task, (part, gripper, params, pieces, self.progress, also, base), False)
        self.jobs.append(job)
        return job

    def pair(self, label, a, b, relative, gripper, params) -> _Job:
        job = _Job(pair_task, (a, b, relative, gripper, params, label), True)
        for dep in (a, b):
            if isinstance(dep, _Job):
                dep.users += 1
        self.jobs.append(job)
        return job

    def cancel(self, job: _Job) -> None:
        job.cancelled = True

    def map(self, fn: Callable, arglists) -> list:
        """``fn(*args)`` for each of ``arglists``, each computed when its ``get()`` is
        called (:class:`Outcome`; a forked pool computes them at once)."""
        return [Outcome(fn, tuple(a)) for a in arglists]

    # Whether a part's rows computed ahead (``taskbuild.pieces_and_rows``) are adopted:
    # only where they are computed in parallel (graspdb.build.localpool.ForkExecutor).
    eager_parts = False

    def adopt(self, pieces, gripper: dict, params, rows) -> None:
        raise NotImplementedError("only an executor with eager_parts adopts rows")

    def pairs_ahead(self, pairs) -> None:
        raise NotImplementedError("only an executor with eager_parts computes pairs ahead")

    def _ready(self, job: _Job) -> bool:
        return all(a.done for a in job.args if isinstance(a, _Job))

    def as_completed(self) -> Iterator[tuple[_Job, object, BaseException | None]]:
        while True:
            live = [j for j in self.jobs if not (j.done or j.cancelled)]
            ready = [j for j in live if j.is_pair and self._ready(j)] or [
                j for j in live if not j.is_pair
            ]
            if not ready:
                return  # only pairs whose parts were cancelled are left
            job = ready[0]
            args = tuple(a.value if isinstance(a, _Job) else a for a in job.args)
            job.value, job.done = job.fn(*args), True
            yield job, job.value, None
            # A part's rows are kept until its pairs are computed, then let go (the
            # runner keeps them until they are written).
            for dep in [a for a in job.args if isinstance(a, _Job)]:
                dep.users -= 1
                if dep.users == 0:
                    dep.value = None
            if job.users == 0:
                job.value = None


# ---------------------------------------------------------------------- Dask

_ADDRESS = re.compile(r"^tcp://[^\s/:]+:\d{1,5}$")


PRE_SPAWN = "distributed.nanny.pre-spawn-environ"


def worker_environ() -> dict:
    """Dask's environment for worker processes, with ``MALLOC_TRIM_THRESHOLD_`` unset.

    Dask sets it so that workers hand freed memory back to the OS; but setting it turns
    off glibc's adaptive mmap threshold, and a part's build (many mid-sized numpy
    arrays) then runs about 20% slower (0.45 -> 0.54 s for a socket, measured). Our
    tasks are short and their rows leave the worker, so glibc's default is kept. The
    rest (one OpenMP/BLAS thread a worker) stays. The value None is how Dask's nanny
    is told to unset a variable: Dask merges a configuration given in the environment
    into its defaults, so leaving the key out would keep Dask's value. ``dask worker``
    processes started by hand take this through
    ``DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON`` (docs/cluster-builds.md; tested)."""
    # Dask: loaded only by a cluster build (its import costs seconds)
    import dask
    import distributed  # noqa: F401 (loads Dask's defaults for the nanny)

    env = dict(dask.config.get(PRE_SPAWN, default={}) or {})
    env["MALLOC_TRIM_THRESHOLD_"] = None
    return env


class DaskExecutor:
    """Items as tasks on a Dask cluster: a LocalCluster of ``workers`` processes started
    here (in the background from ``__enter__``, else at the first task), or the cluster
    whose scheduler is ``scheduler`` (``tcp://HOST:PORT`` or a scheduler file),
    connected to at once."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        if (workers is None) == (scheduler is None):
            raise BuildError("give either a number of local workers or a scheduler address")
        if workers is not None and (isinstance(workers, bool) or int(workers) < 1):
            raise BuildError(f"--workers must be at least 1, got {workers}")
        self.workers, self.scheduler = workers, scheduler
        self.cluster = self.client = None
        self.futures: dict = {}
        self.token = uuid.uuid4().hex[:8]  # keys unique to this build
        self.count = 0
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None
        if scheduler is not None:
            self._connect(scheduler)

    def _connect(self, scheduler: str) -> None:
        # Dask: loaded only by a cluster build (its import costs seconds)
        from distributed import Client

        kw: dict = {}
        if _ADDRESS.match(scheduler):
            kw["address"] = scheduler
        elif Path(scheduler).is_file():
            kw["scheduler_file"] = scheduler
        else:
            raise BuildError(
                f"--scheduler must be tcp://HOST:PORT or a Dask scheduler file, got {scheduler!r}"
            )
        try:
            self.client = Client(timeout=f"{tol.DASK_CONNECT_TIMEOUT}s", **kw)
        except (OSError, TimeoutError, ValueError) as exc:
            raise BuildError(
                f"cannot reach the Dask scheduler at {scheduler} "
                f"({_first_line(exc)}; waited {tol.DASK_CONNECT_TIMEOUT:g} s)"
            ) from None

    def _start(self) -> None:
        """Have a client: wait for the start begun by ``__enter__``, or start now."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
            err, self._start_error = self._start_error, None
            if err is not None:
                raise err
        if self.client is None:
            self._launch()

    def _launch(self) -> None:
        # Dask: loaded only by a cluster build (its import costs seconds)
        import dask
        from distributed import Client, LocalCluster

        with dask.config.set({PRE_SPAWN: worker_environ()}):
            self.cluster = LocalCluster(
                n_workers=int(self.workers),
                threads_per_worker=1,  # our tasks hold the GIL: processes give the parallelism
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
                # Workers import the builder as they start (about 1 s), while the client
                # plans, rather than when their first task arrives.
                preload=[__name__],
            )
        self.client = Client(self.cluster)

    def _launch_in_background(self) -> None:
        try:
            self._launch()
        except BaseException as exc:  # raised again where the cluster is first needed
            self._start_error = exc

    def __enter__(self) -> DaskExecutor:
        # A local cluster starts while the build is planned (the database opened, the
        # parts hashed and looked up): its 0.5-1 s of process start-up and imports are
        # then off the build's time. A build with nothing to do pays for it at close.
        if self.workers is not None and self.client is None and self._starting is None:
            self._starting = threading.Thread(
                target=self._launch_in_background, name="graspdb-cluster-start", daemon=True
            )
            self._starting.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        self.futures.clear()
        with contextlib.suppress(Exception):
            if self.client is not None:
                self.client.close()
        with contextlib.suppress(Exception):
            if self.cluster is not None:
                self.cluster.close()
        self.client = self.cluster = None

    def _submit(self, kind: str, label: str, fn, *args, priority: int = 0):
        self._start()
        self.count += 1
        key = f"graspdb-{kind}-{self.count}-{label}-{self.token}"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "large graph": a part's arrays go with its task
            fut = self.client.submit(fn, *args, key=key, priority=priority, pure=False)
        self.futures[fut.key] = fut
        return fut

    def part(self, label, part, gripper, params, pieces=None, also=(), base=None):
        # Parts that need a convex decomposition (an exact split or seconds of coacd)
        # start first, so that no worker is left with a long one at the end while the
        # others idle.
        heavy = pieces is None and base is None and not _is_convex(part)
        return self._submit(
            "part", label, part_task, part, gripper, params, pieces, None, also, base,
            priority=int(heavy),
        )  # fmt: skip

    def pair(self, label, a, b, relative, gripper, params):
        # A pair whose parts are done runs before the next part: its rows are written early.
        return self._submit(
            "pair", label, pair_task, a, b, relative, gripper, params, label, priority=2
        )

    def cancel(self, fut) -> None:
        with contextlib.suppress(Exception):
            fut.cancel()

    def map(self, fn: Callable, arglists) -> list[Outcome]:
        """As ``SerialExecutor.map``: in this process (a task's loads and checks)."""
        return [Outcome(fn, tuple(a)) for a in arglists]

    eager_parts = False  # rows are computed on the cluster, as submitted

    def as_completed(self) -> Iterator[tuple[object, object, BaseException | None]]:
        # Dask: loaded only by a cluster build (its import costs seconds)
        from distributed import as_completed

        if not self.futures:
            return
        # On this client's event loop: another client in the process may be the default.
        for fut in as_completed(list(self.futures.values()), loop=self.client.loop):
            self.futures.pop(fut.key, None)
            if fut.cancelled():
                continue  # cancelled here: its group has failed already
            try:
                # Waits when the result was lost with its worker and is being recomputed;
                # raises the task's error (KilledWorker when its workers kept dying).
                value = fut.result()
            except CancelledError:
                continue
            except Exception as exc:
                yield fut, None, exc
                continue
            yield fut, value, None


def _is_convex(part: Part) -> bool:
    """Whether the part is convex, without caching a mesh in the part (which would then
    travel with its task)."""
    # trimesh-heavy: a worker imports it only when a part is checked here
    import trimesh

    return bool(trimesh.Trimesh(part.vertices, part.faces, process=False).is_convex)


def describe(exc: BaseException) -> str:
    """One line for a task that did not come back (its workers died, the cluster failed)."""
    from concurrent.futures.process import BrokenProcessPool

    if isinstance(exc, BrokenProcessPool):  # graspdb.build.localpool: a forked worker died
        return "lost: the build process computing it died"
    try:  # Dask only: not loaded for local builds (nor needed when not installed)
        from distributed.scheduler import KilledWorker
    except ImportError:
        KilledWorker = ()  # noqa: N806 (isinstance of nothing)
    if isinstance(exc, KilledWorker):
        return "lost: every worker that ran it died (see the workers' logs)"
    return f"lost: {type(exc).__name__}: {_first_line(exc)}"


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0][:200] if lines else type(exc).__name__
