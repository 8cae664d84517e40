"""Faults: ``graspdb build`` killed with SIGKILL at random moments mid-write, then rerun;
and a ``graspdb serve`` worker, or the server itself, killed mid-plan.

Builds: each round builds two parts into one database file (the second round on the file the
first left), kills the build after a random delay, runs ``graspdb db check`` (integrity,
foreign keys, our invariants) on what the kill left, reruns the build to completion
and checks again. The kill moments are drawn up to ``--max-delay`` s, by default 1.1
times the build's own time (one whole build timed first), so that most land while it
runs however loaded the machine is. Odd rounds aim at a write: after the delay they wait (up to
``--aim`` s) until the build holds the file's write lock (a probe's ``BEGIN IMMEDIATE``
finds it locked) and kill it then. Every kill is classed by a probe at the moment it
is sent: inside a write transaction, or not. Printed: rounds, kills that landed while
the build ran and inside a write, checks passed, bytes checked.

Service: one server (2 workers, a token) on a database with the paper and regrasp
pairs. Each of ``--service-rounds`` rounds (alternately a worker and the server) sends
a regrasp plan (seconds on a worker), waits until a worker is busy, then a seeded
random delay, and SIGKILLs the busy worker (the one whose CPU time grew most) or the
server process. A worker killed mid-plan must give that request a 500 WorkerCrashed
JSON answer and be replaced; a killed server is restarted on the same file (its
orphaned workers must exit by themselves). After each round a paper and a regrasp
plan must be found and pass check-plan --require-timed (each distinct plan checked
once, by digest), and ``graspdb db check`` must hold on the served file.

Nothing asserts a time; the round counts are bounded. The exit status is 1 on any
failure.

    python -m bench.bench_faults [--rounds 20] [--service-rounds 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil

from bench.bench_service import _start, _stop
from bench.servekit import build, check_plan, db_check, plan_digest, request_for, worker_pids

ROOT = Path(__file__).resolve().parents[1]
PARTS = [ROOT / "assets" / "parts" / "block.stl", ROOT / "assets" / "parts" / "l_block.stl"]
BUILD_TIMEOUT = 900  # [s] one rerun on 2 shared cores


def _cli(*args: str, timeout: float = BUILD_TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


_check = db_check
PROBE_EVERY = 0.005  # [s] between write-lock probes of an aimed round


def _writing(db: Path) -> bool:
    """Whether another connection holds ``db``'s write lock now (a build inside a write
    transaction): a ``BEGIN IMMEDIATE`` that cannot wait is refused. If the lock is free
    the probe takes and drops it at once."""
    if not db.exists():
        return False
    try:
        con = sqlite3.connect(db, timeout=0, isolation_level=None)
    except sqlite3.Error:
        return False
    try:
        con.execute("BEGIN IMMEDIATE")
        con.execute("ROLLBACK")
        return False
    except sqlite3.OperationalError as exc:
        return "locked" in str(exc) or "busy" in str(exc)
    finally:
        con.close()


def _aim(proc: subprocess.Popen, db: Path, seconds: float) -> None:
    """Return when the build holds the write lock, has ended, or ``seconds`` passed."""
    end = time.monotonic() + seconds
    while time.monotonic() < end and proc.poll() is None and not _writing(db):
        time.sleep(PROBE_EVERY)


def build_faults(args) -> int:
    """The build rounds; returns the number of failures."""
    rng = random.Random(args.seed)
    landed = in_write = checks = failures = 0
    checked_bytes = 0
    with tempfile.TemporaryDirectory() as tmp:
        max_delay = args.max_delay
        if max_delay is None:  # the build's own time, measured on a scratch file
            t0 = time.monotonic()
            _cli("build", *map(str, PARTS), "--db", str(Path(tmp) / "timed.sqlite"))
            max_delay = 1.1 * (time.monotonic() - t0)
            print(f"a whole build: {max_delay / 1.1:.1f} s; kills up to {max_delay:.1f} s")
        for r in range(args.rounds):
            db = Path(tmp) / f"round{r - r % 2}.sqlite"  # a new file; odd: what the even left
            cmd = [sys.executable, "-m", "cli", "build", *map(str, PARTS), "--db", str(db)]
            cmd += ["--force"] if r % 2 else []
            proc = subprocess.Popen(
                cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            start = time.monotonic()
            delay = rng.uniform(0.5, max(max_delay, 0.6))
            aimed = r % 2 == 1
            if aimed:  # from a random moment in the first half, the next write
                delay /= 2
            time.sleep(delay)
            if aimed:
                _aim(proc, db, args.aim)
            writing = _writing(db)
            running = proc.poll() is None
            at = time.monotonic() - start
            if running:
                os.kill(proc.pid, signal.SIGKILL)
                landed += 1
                in_write += writing
            proc.wait()
            results = []
            if db.exists():
                results.append(_check(db))
                checked_bytes += db.stat().st_size
            rerun = _cli("build", *map(str, PARTS), "--db", str(db))
            results.append(_check(db))
            checked_bytes += db.stat().st_size
            checks += len(results)
            bad = [x for x in results if not x.get("ok")]
            failures += len(bad) + (rerun.returncode != 0)
            when = "after it ended"
            if running:
                when = "mid-build, inside a write" if writing else "mid-build"
            print(
                f"round {r}: kill at {at:.1f} s{' (aimed)' if aimed else ''} ({when})"
                f", rerun exit {rerun.returncode}, checks {'ok' if not bad else bad}",
                flush=True,
            )
    print(
        f"faults: {args.rounds} rounds, {landed} kills mid-build ({in_write} inside a write "
        f"transaction), {checks} db checks, {failures} failures, "
        f"{checked_bytes / 2**20:.1f} MiB checked"
    )
    return failures


SERVE_WORKERS = 2
PLAN_SEEDS = 4  # seeds the checks after a kill ask for (each distinct plan checked once)
ORPHAN_TIMEOUT = 30.0  # [s] for a killed server's workers to notice and exit
BUSY_TIMEOUT = 60.0  # [s] for the regrasp request to reach a worker


def _busiest(pids: list[int], before: dict[int, float]) -> int:
    """The worker whose CPU time grew most since ``before`` (the one planning)."""

    def cpu(pid: int) -> float:
        try:
            t = psutil.Process(pid).cpu_times()
            return t.user + t.system
        except psutil.NoSuchProcess:
            return -1.0

    return max(pids, key=lambda p: cpu(p) - before.get(p, 0.0))


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for init to reap it has exited)."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _wait_ready(url: str, workers: int, timeout: float = 240.0) -> dict:
    t_end = time.monotonic() + timeout
    health: dict = {}
    while time.monotonic() < t_end:
        try:
            health = httpx.get(f"{url}/healthz", timeout=10).json()
            if health.get("ready") == workers:
                return health
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"workers not ready: {health}")


class ServiceFaults:
    """One run of the service rounds: the server process, its URL, the figures."""

    def __init__(self, db: Path, tmp: Path, token_file: Path, token: str):
        self.db, self.tmp, self.token_file = db, tmp, token_file
        self.headers = {"Authorization": f"Bearer {token}"}
        self.requests = self.kills_worker = self.kills_server = self.missed = 0
        self.kills_idle = 0
        self.checked: dict[str, dict] = {}
        self.checked_bytes = 0
        self.failures: list[str] = []
        self.restarts = 0
        self.start()

    def start(self) -> None:
        log = self.tmp / f"serve-{self.restarts}.log"
        self.proc, self.url = _start(self.db, SERVE_WORKERS, 2, log, self.token_file)
        self.restarts += 1
        _wait_ready(self.url, SERVE_WORKERS)

    def post(self, task: dict, seed: int, out: list | None = None) -> httpx.Response | None:
        self.requests += 1
        try:
            r = httpx.post(
                f"{self.url}/v1/plans",
                json=task,
                params={"seed": seed},
                headers=self.headers,
                timeout=300,
            )
        except httpx.TransportError as e:
            r = None
            if out is not None:
                out.append(e)
        if out is not None and r is not None:
            out.append(r)
        return r

    def verify(self, label: str, seed: int) -> None:
        """A paper and a regrasp plan found and valid; db check on the served file."""
        for name in ("paper", "regrasp"):
            r = self.post(TASKS_REQ[name], seed)
            if r is None or r.status_code != 200 or r.json().get("status") != "found":
                text = "no answer" if r is None else f"{r.status_code} {r.text[:200]}"
                self.failures.append(f"{label}: {name} after the kill: {text}")
                continue
            plan = r.json()
            d = plan_digest(plan)
            if d not in self.checked:
                self.checked[d] = check_plan(plan)
            rep = self.checked[d]
            if not (rep["exit"] == 0 and rep.get("valid")):
                self.failures.append(f"{label}: {name} plan invalid: {rep}")
        res = db_check(self.db)
        self.checked_bytes += self.db.stat().st_size
        if not res.get("ok"):
            self.failures.append(f"{label}: db check: {res}")

    def round(self, r: int, kill_server: bool, delay: float) -> str:
        pids = worker_pids(self.proc.pid)
        before = {}
        for p in pids:
            t = psutil.Process(p).cpu_times()
            before[p] = t.user + t.system
        out: list = []
        th = threading.Thread(target=self.post, args=(TASKS_REQ["regrasp"], r, out))
        th.start()
        t_end = time.monotonic() + BUSY_TIMEOUT
        while time.monotonic() < t_end and not out:
            if httpx.get(f"{self.url}/healthz", timeout=10).json().get("busy", 0) >= 1:
                break
            time.sleep(0.02)
        time.sleep(delay)
        if out:
            self.missed += 1
            th.join()
            self.verify(f"round {r}", r % PLAN_SEEDS)
            return "answered before the kill"
        if kill_server:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            self.kills_server += 1
            th.join()
            if out and not isinstance(out[0], Exception):
                what = f"an answer {out[0].status_code} though the server was killed"
                self.failures.append(f"round {r}: {what}")
            t_end = time.monotonic() + ORPHAN_TIMEOUT
            while time.monotonic() < t_end and any(_alive(p) for p in pids):
                time.sleep(0.1)
            left = [p for p in pids if _alive(p)]
            if left:
                self.failures.append(f"round {r}: workers {left} outlived the killed server")
                for p in left:  # ours: started by this run's server
                    os.kill(p, signal.SIGKILL)
            self.start()
            what = "server killed mid-plan, restarted"
        else:
            victim = _busiest(pids, before)
            os.kill(victim, signal.SIGKILL)
            th.join()
            resp = out[0] if out else None
            if isinstance(resp, Exception) or resp is None:
                self.failures.append(f"round {r}: no answer after a worker kill: {resp!r}")
            elif resp.status_code == 200:  # the idle one: the planning one answered
                self.kills_idle += 1
            elif resp.status_code != 500 or resp.json().get("error") != "WorkerCrashed":
                self.failures.append(f"round {r}: {resp.status_code} {resp.text[:200]}")
            else:
                self.kills_worker += 1
            health = _wait_ready(self.url, SERVE_WORKERS)
            if victim in worker_pids(self.proc.pid):
                self.failures.append(f"round {r}: worker {victim} still listed")
            mid = "mid-plan" if resp is not None and resp.status_code != 200 else "idle"
            what = f"worker {victim} killed {mid}, replaced (restarts {health['restarts']})"
        self.verify(f"round {r}", r % PLAN_SEEDS)
        return what

    def stop(self) -> None:
        _stop(self.proc)


TASKS_REQ = {"paper": request_for("paper.toml"), "regrasp": request_for("regrasp.toml")}


def service_faults(args) -> int:
    """The service rounds; returns the number of failures."""
    from planner.service.tokens import add_token

    rng = random.Random(args.seed + 1)
    with tempfile.TemporaryDirectory(prefix="bench-faults-serve-") as tmp:
        db = Path(tmp) / "serve.sqlite"
        for task in ("paper.toml", "regrasp.toml"):
            res = build(db, task)
            if res.returncode != 0:
                raise SystemExit(f"build {task} failed: {res.stderr[-2000:]}")
        token_file = Path(tmp) / "tokens"
        sf = ServiceFaults(db, Path(tmp), token_file, add_token(token_file, "faults"))
        try:
            for r in range(args.service_rounds):
                kill_server = r % 2 == 1
                delay = rng.uniform(0.0, args.max_plan_delay)
                what = sf.round(r, kill_server, delay)
                print(f"service round {r}: +{delay:.2f} s after busy: {what}", flush=True)
        finally:
            sf.stop()
    print(
        f"service faults: {args.service_rounds} rounds, {sf.requests} plan requests, "
        f"{sf.kills_worker} workers and {sf.kills_server} servers SIGKILLed mid-plan "
        f"({sf.missed} rounds answered before the kill, {sf.kills_idle} idle workers killed), "
        f"{sf.restarts - 1} server restarts, "
        f"{len(sf.checked)} distinct plans checked by check-plan, "
        f"{args.service_rounds} db checks ({sf.checked_bytes / 2**20:.1f} MiB checked), "
        f"{len(sf.failures)} failures"
    )
    for f in sf.failures[:20]:
        print(f"  FAIL {f}")
    return len(sf.failures)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20, help="build kills")
    ap.add_argument("--service-rounds", type=int, default=20, help="worker/server kills")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-delay", type=float, default=None, help="[s] latest build kill (1.1 x a build)"
    )
    ap.add_argument("--aim", type=float, default=30.0, help="[s] an aimed round waits for a write")
    ap.add_argument("--max-plan-delay", type=float, default=0.5, help="[s] latest kill after busy")
    args = ap.parse_args(argv)
    failures = service_faults(args) if args.service_rounds else 0
    failures += build_faults(args) if args.rounds else 0
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
