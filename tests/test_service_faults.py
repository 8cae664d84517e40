"""``graspdb serve`` killed with SIGKILL mid-plan: the short version of
bench/bench_faults.py's service rounds (20 there, seeded random moments).

The server (one worker, to start fast) is killed while its worker plans: the client's
connection drops, the orphaned worker exits by itself, a server restarted on the same
file answers a plan that check-plan accepts, and ``graspdb db check`` holds. A worker
killed mid-plan is tests/test_service_ops.py's
test_workers_killed_mid_plan_and_idle_are_replaced.
Nothing asserts a wall-clock time: waits are bounded.
"""

from __future__ import annotations

import os
import shutil
import signal
import threading
import time

import httpx  # noqa: E402  (the test extra installs both: never skipped)
import psutil  # noqa: E402
import pytest

from graspdb.store.check import check_database
from tests.conftest import TEST_DB
from tests.test_service import CLIENT_TIMEOUT, Server, request_for

pytestmark = pytest.mark.slow  # running servers, killed

REGRASP = request_for("regrasp.toml")  # seconds of planning: holds a worker
PAPER = request_for("paper.toml")
ORPHAN_TIMEOUT = 30.0  # [s] for a killed server's workers to see their pipe close


def _workers(server_pid: int) -> list[int]:
    return [
        c.pid
        for c in psutil.Process(server_pid).children()
        if any("spawn_main" in a for a in c.cmdline())
    ]


def _alive(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow  # two server starts: ~1-2 min on 2 cores under load 6, less when quiet
@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="process tree from /proc")
def test_server_killed_mid_plan_restarts_on_the_same_file(tmp_path, check_plan):
    path = tmp_path / "demo.sqlite"
    shutil.copy(TEST_DB, path)  # a copy: serving switches the file to WAL
    srv = Server(path, tmp_path, "--workers", "1", "--queue", "1")
    try:
        srv.wait_ready(1)
        pids = _workers(srv.proc.pid)
        assert len(pids) == 1, pids
        out: list = []

        def post() -> None:
            try:
                out.append(srv.client.post("/v1/plans", json=REGRASP))
            except httpx.TransportError as exc:
                out.append(exc)

        t = threading.Thread(target=post)
        t.start()
        for _ in range(int(CLIENT_TIMEOUT / 0.02)):
            if out or srv.client.get("/healthz").json()["busy"] >= 1:
                break
            time.sleep(0.02)
        assert not out, "the regrasp plan was answered before the kill"
        os.kill(srv.proc.pid, signal.SIGKILL)
        srv.proc.wait(30)
        t.join(CLIENT_TIMEOUT)
        assert out and isinstance(out[0], httpx.TransportError), out
        for _ in range(int(ORPHAN_TIMEOUT / 0.1)):
            if not any(_alive(p) for p in pids):
                break
            time.sleep(0.1)
        left = [p for p in pids if _alive(p)]
        for p in left:  # do not leave them to the rest of the suite
            os.kill(p, signal.SIGKILL)
        assert not left, f"workers {left} outlived the killed server"
    finally:
        srv.stop()
    report = check_database(path)
    assert report.ok, report
    again = Server(path, tmp_path, "--workers", "1", "--queue", "0")
    try:
        resp = again.client.post("/v1/plans", json=PAPER)
        assert resp.status_code == 200 and resp.json()["status"] == "found", resp.text
    finally:
        again.stop()
    rep = check_plan(resp.json())
    assert rep["exit"] == 0 and rep["valid"], rep
    assert check_database(path).ok
