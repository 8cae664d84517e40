"""Distributed builds: a local cluster (``--workers``) and a real ``dask scheduler`` with
``dask worker`` processes on 127.0.0.1, started and stopped here. The rows are those of
a serial build; a worker killed mid-build, a task that kills its workers and a client
killed mid-build lose nothing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from click.testing import CliRunner

from cli.main import cli
from graspdb.build.builder import Status, build
from graspdb.build.catalogue import load_catalogue
from graspdb.build.fanout import DaskExecutor
from graspdb.build.partrows import BuildParams
from graspdb.errors import BuildFailed
from graspdb.store import Database
from tests.buildkit import (
    DaskProcesses,
    box_catalogue,
    box_stl,
    check_consistent,
    json_lines,
    same_rows,
)
from tests.buildkit import cli as run_cli
from tests.conftest import ROOT

pytestmark = pytest.mark.slow  # Dask clusters

pytest.importorskip("distributed")

SAMPLES = "600"
PARAMS = BuildParams(n_samples=int(SAMPLES))
N_BOXES, N_PAIRS = 6, 3


@pytest.fixture(scope="module")
def boxes(tmp_path_factory):
    """(pairs file, serial reference database) for 6 boxes and 3 box-on-box pairs."""
    tmp = tmp_path_factory.mktemp("boxes")
    cat = box_catalogue(tmp / "boxes", N_BOXES, N_PAIRS)
    ref = tmp / "serial.sqlite"
    res = CliRunner().invoke(
        cli, ["build", "--pairs", str(cat), "--db", str(ref), "--samples", SAMPLES]
    )
    assert res.exit_code == 0, res.output
    assert check_consistent(ref) == {"parts": N_BOXES, "assemblies": N_PAIRS}
    return cat, ref


@pytest.fixture
def dask_procs(tmp_path):
    procs = DaskProcesses(tmp_path)
    try:
        yield procs
    finally:
        procs.stop()


def test_local_workers_store_the_same_rows_as_a_serial_build(boxes, tmp_path):
    cat, ref = boxes
    db = tmp_path / "dask.sqlite"
    res = CliRunner().invoke(
        cli,
        ["build", "--pairs", str(cat), "--db", str(db), "--samples", SAMPLES]
        + ["--workers", "2", "--json"],
    )
    assert res.exit_code == 0, res.output
    lines = json_lines(res.output)
    assert len(lines) == N_BOXES + N_PAIRS and {x["status"] for x in lines} == {"built"}
    same_rows(ref, db)


def test_worker_killed_mid_build_the_build_completes(boxes, tmp_path, dask_procs):
    from distributed import Client

    cat, ref = boxes
    dask_procs.add_workers(2, "--no-nanny")  # a killed worker stays dead
    catalogue = load_catalogue(cat)
    killed, after = [], []
    with Client(dask_procs.address, timeout="60s") as watcher:

        def on_report(rep) -> None:
            if killed:
                after.append(rep)
                return
            # Kill a worker that is computing an item right now.
            busy = [w for w, keys in watcher.processing().items() if keys]
            names = {a: w["name"] for a, w in watcher.scheduler_info()["workers"].items()}
            killed.append(names[busy[0]] if busy else None)
            if busy:
                dask_procs.kill(names[busy[0]])

        with Database(tmp_path / "k.sqlite", create=True) as db:
            # The cluster named by its scheduler file (the CLI's --scheduler takes one too).
            with DaskExecutor(scheduler=str(dask_procs.file)) as ex:
                summary = build(
                    db, catalogue.parts, catalogue.pairs, PARAMS, executor=ex, on_report=on_report
                )
    assert killed[0] is not None, "no worker was busy at the first report"
    assert after, "the build was over before the worker was killed"
    assert [r.status for r in summary.reports] == [Status.BUILT] * (N_BOXES + N_PAIRS)
    check_consistent(tmp_path / "k.sqlite")
    same_rows(ref, tmp_path / "k.sqlite")


def test_a_task_that_kills_its_workers_is_reported_and_the_rest_is_stored(tmp_path):
    """The part 'poison' kills every worker that builds it (tests/dask_poison.py): after
    the scheduler's allowed failures it is reported lost, and so is its pair; the rest is
    built and written."""
    folder = tmp_path / "parts"
    folder.mkdir()
    for name, size in (("box0", (0.05, 0.04, 0.03)), ("box1", (0.04, 0.03, 0.02))):
        box_stl(folder / f"{name}.stl", size)
    box_stl(folder / "poison.stl", (0.03, 0.03, 0.03))
    cat = tmp_path / "pairs.toml"
    on_top = "relative = { xyz = [0.0, 0.0, 0.0305], rpy = [0.0, 0.0, 0.0] }"
    cat.write_text(
        'format = "graspdb-pairs/1"\n[parts]\nbox0 = "parts/box0.stl"\nbox1 = "parts/box1.stl"\n'
        f'poison = "parts/poison.stl"\n\n[[pairs]]\na = "box0"\nb = "box1"\n{on_top}\n\n'
        f'[[pairs]]\na = "box0"\nb = "poison"\n{on_top}\n'
    )
    # One task per worker at a time (nothing else shares the poisoned worker's fate) and
    # two deaths allowed before the scheduler gives up on a task.
    env = {
        "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "2",
        "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
    }
    procs = DaskProcesses(tmp_path, scheduler_env=env)
    try:
        procs.add_workers(2, "--preload", str(ROOT / "tests" / "dask_poison.py"))
        catalogue = load_catalogue(cat)
        seen = []
        with Database(tmp_path / "p.sqlite", create=True) as db:
            with DaskExecutor(scheduler=procs.address) as ex, pytest.raises(BuildFailed) as err:
                build(
                    db, catalogue.parts, catalogue.pairs, PARAMS, executor=ex, on_report=seen.append
                )
    finally:
        procs.stop()
    assert err.value.exit_code == 1 and "2 of 5 items failed: poison (lost:" in str(err.value)
    status = {r.label: (r.status, r.error) for r in seen}
    assert status["poison"][0] == Status.FAILED and "died" in status["poison"][1]
    assert status["box0+poison"] == (Status.FAILED, "not built: part poison was not written")
    for ok in ("box0", "box1", "box0+box1"):
        assert status[ok][0] == Status.BUILT, status
    assert check_consistent(tmp_path / "p.sqlite") == {"parts": 2, "assemblies": 1}


def test_client_killed_mid_build_rerun_builds_only_what_is_missing(boxes, tmp_path, dask_procs):
    cat, ref = boxes
    dask_procs.add_workers(2)
    assert dask_procs.listening() == {"127.0.0.1"}
    db = tmp_path / "c.sqlite"
    args = ["build", "--pairs", str(cat), "--db", str(db), "--samples", SAMPLES, "--json"]
    args += ["--scheduler", dask_procs.address]
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli", *args],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1"),
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        first = proc.stdout.readline()  # one item is written: kill the client now
        assert '"status": "built"' in first, first
        proc.send_signal(signal.SIGKILL)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(60)
    counts = check_consistent(db)
    stored = counts["parts"] + counts["assemblies"]
    assert 1 <= stored < N_BOXES + N_PAIRS
    res = run_cli(*args)
    assert res.returncode == 0, res.stdout + res.stderr
    lines = json_lines(res.stdout)
    assert len(lines) == N_BOXES + N_PAIRS
    statuses = [x["status"] for x in lines]
    assert statuses.count("unchanged") == stored
    assert statuses.count("built") == N_BOXES + N_PAIRS - stored
    same_rows(ref, db)


def test_a_local_cluster_listens_on_loopback_only_with_our_worker_environment():
    import psutil

    with DaskExecutor(workers=1) as ex:
        ex._start()
        me = psutil.Process()
        ips = {
            c.laddr.ip
            for p in [me, *me.children(recursive=True)]
            for c in p.net_connections(kind="tcp")
            if c.status == psutil.CONN_LISTEN
        }
        assert ex.cluster.scheduler.address.startswith("tcp://127.0.0.1:")
        # glibc's adaptive malloc kept (MALLOC_TRIM_THRESHOLD_ unset: fanout.worker_environ),
        # one OpenMP thread a worker as Dask sets it
        env = ex.client.submit(dict, os.environ, pure=False).result()
        assert "MALLOC_TRIM_THRESHOLD_" not in env and env.get("OMP_NUM_THREADS") == "1"
    assert ips == {"127.0.0.1"}


def test_a_local_cluster_starts_in_the_background_and_its_errors_surface_at_first_use(
    monkeypatch,
):
    """``with DaskExecutor(workers=N)`` starts the cluster while the build is planned;
    the workers have imported the builder; a start that fails raises where the cluster
    is first needed, and close() waits for the start (no process is left behind)."""
    with DaskExecutor(workers=1) as ex:
        assert ex._starting is not None  # begun by __enter__, not waited for
        ex._start()
        assert ex._starting is None and ex.client is not None
        loaded = ex.client.run(lambda: "graspdb.build.partrows" in sys.modules)
        assert list(loaded.values()) == [True]
    assert ex.client is None and ex.cluster is None

    def refuse(self):
        raise OSError("no port free on 127.0.0.1")

    monkeypatch.setattr(DaskExecutor, "_launch", refuse)
    with DaskExecutor(workers=1) as ex, pytest.raises(OSError, match="no port free"):
        ex._start()
    with DaskExecutor(workers=1) as ex:
        pass  # a build with nothing to do: close() joins the start
    assert ex._starting is None and ex.client is None


def test_hand_started_workers_with_the_readmes_environment_keep_adaptive_malloc(dask_procs):
    """docs/cluster-builds.md's DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON is what --workers gives
    its own workers, and a ``dask worker`` (with its nanny) started with it runs without
    MALLOC_TRIM_THRESHOLD_ (Dask merges an environment given this way into its defaults:
    leaving the key out would keep Dask's value)."""
    import ast

    from distributed import Client

    from graspdb.build.fanout import worker_environ
    from tests.buildkit import readme_worker_environ

    assert ast.literal_eval(readme_worker_environ()) == worker_environ()
    dask_procs.add_workers(1)
    with Client(dask_procs.address, timeout="60s") as c:
        env = c.run(lambda: dict(os.environ))
    ((_, env),) = env.items()
    assert "MALLOC_TRIM_THRESHOLD_" not in env and env.get("OMP_NUM_THREADS") == "1"
