"""Soak: ``graspdb serve`` under steady load for minutes, with a build into the same
database halfway, memory sampled per worker.

    python -m bench.bench_soak [--minutes 10] [--workers 2] [--clients 4] [--seed 0]

One server (``--workers`` workers, a token file with one token per client),
``--clients`` client threads, each with its own token, sending in a seeded random mix
paper-task plans (seed drawn from ``--plan-seeds`` values), ``GET /v1/parts`` and
``GET /healthz``. At half time ``graspdb build --task regrasp.toml`` writes the socket
and peg into the served file; from then on the clients also ask for regrasp plans,
which must be found (the server sees the build written in place; one is asked at
once when the build ends, however long it took).

Checked, and printed as figures:

- no 5xx, and no status but 200 (a 429 would mean the server shed load the clients
  did not exceed: each client has one request in flight and its own token);
- every found plan passes check-plan --require-timed. A task and seed give the same
  plan on any worker (the project's determinism promise, also checked here: one
  digest per task and seed), so each distinct plan is checked once, in a checker
  thread while the soak runs and the rest at the end; every answer's digest (the plan
  but the ``seconds`` entries under ``search``) is among the checked ones (past
  ``--max-checks`` distinct plans the rest go unchecked, and the report says how many);
- no worker replaced, and memory: each worker's RSS (psutil) is sampled every
  ``--sample`` s; its baseline is the median over the second tenth of the run (after
  warm-up: caches, the robot model), its end the median over the last tenth; the
  bound is end - baseline <= max(``--bound-mib``, ``--bound-frac`` x baseline).

Nothing asserts a time; the exit status is 1 if a check fails.
"""

from __future__ import annotations

import argparse
import queue
import random
import statistics
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import httpx

from bench.bench_service import _start, _stop
from bench.servekit import build, check_plan, plan_digest, request_for, rss_mib, worker_pids

CLIENT_TIMEOUT = 300.0  # [s] per request; the server's own limits answer first
PROGRESS = 30.0  # [s] between progress lines


class Soak:
    """The shared state of one soak run: statuses, plans, checks, memory samples."""

    def __init__(self, max_checks: int) -> None:
        self.max_checks = max_checks
        self.skipped: set[str] = set()  # distinct plans past max_checks: not checked
        self.lock = threading.Lock()
        self.statuses: Counter[int] = Counter()
        self.bad: list[str] = []  # one line per unexpected answer
        self.digests: dict[tuple[str, int], set[str]] = {}
        self.found = 0
        self.to_check: queue.Queue = queue.Queue()
        self.queued: set[str] = set()
        self.reports: dict[str, dict] = {}
        self.rss: dict[int, list[tuple[float, float]]] = {}
        self.new_pair = threading.Event()

    def answer(self, kind: str, seed: int, resp: httpx.Response) -> None:
        with self.lock:
            self.statuses[resp.status_code] += 1
            if resp.status_code != 200:
                self.bad.append(f"{kind} seed {seed}: {resp.status_code} {resp.text[:200]}")
                return
            if kind == "parts" or kind == "healthz":
                return
            plan = resp.json()
            if plan.get("status") != "found":
                self.bad.append(f"{kind} seed {seed}: status {plan.get('status')}")
                return
            self.found += 1
            d = plan_digest(plan)
            self.digests.setdefault((kind, seed), set()).add(d)
            if d in self.queued or d in self.skipped:
                return
            if len(self.queued) < self.max_checks:
                self.queued.add(d)
                self.to_check.put((d, plan))
            else:  # a sample: the checker takes ~1-10 s a plan on 2 shared cores
                self.skipped.add(d)


def client(soak: Soak, url: str, token: str, rng: random.Random, t_end: float, args) -> None:
    tasks = {"paper": request_for("paper.toml"), "regrasp": request_for("regrasp.toml")}
    with httpx.Client(
        base_url=url, timeout=CLIENT_TIMEOUT, headers={"Authorization": f"Bearer {token}"}
    ) as c:
        while time.monotonic() < t_end:
            x = rng.random()
            seed = rng.randrange(args.plan_seeds)
            try:
                if x < 0.15:
                    soak.answer("parts", 0, c.get("/v1/parts"))
                elif x < 0.2:
                    soak.answer("healthz", 0, c.get("/healthz"))
                elif x < 0.3 and soak.new_pair.is_set():
                    r = c.post("/v1/plans", json=tasks["regrasp"], params={"seed": seed})
                    soak.answer("regrasp", seed, r)
                else:
                    r = c.post("/v1/plans", json=tasks["paper"], params={"seed": seed})
                    soak.answer("paper", seed, r)
            except httpx.TransportError as e:
                with soak.lock:
                    soak.bad.append(f"transport error: {e!r}")
            time.sleep(args.pause)


def checker(soak: Soak, stop: threading.Event) -> None:
    while not (stop.is_set() and soak.to_check.empty()):
        try:
            d, plan = soak.to_check.get(timeout=0.5)
        except queue.Empty:
            continue
        soak.reports[d] = check_plan(plan)


def sampler(soak: Soak, server_pid: int, period: float, stop: threading.Event) -> None:
    t0 = time.monotonic()
    last = t0
    while not stop.wait(period):
        t = time.monotonic() - t0
        if time.monotonic() - last >= PROGRESS:
            last = time.monotonic()
            with soak.lock:
                n, found, distinct = sum(soak.statuses.values()), soak.found, len(soak.queued)
            print(
                f"  {t:5.0f} s: {n} requests, {found} found, {distinct} distinct plans, "
                f"{len(soak.reports)} checked",
                flush=True,
            )
        for pid in [server_pid, *worker_pids(server_pid)]:
            mib = rss_mib(pid)
            if mib is not None:
                soak.rss.setdefault(pid, []).append((t, mib))


def memory_verdicts(soak: Soak, server_pid: int, seconds: float, args) -> list[str]:
    """One line per process; lines starting 'FAIL' broke the bound."""
    out = []
    for pid, samples in soak.rss.items():
        role = "server" if pid == server_pid else "worker"
        base = [m for t, m in samples if 0.1 * seconds <= t < 0.2 * seconds]
        end = [m for t, m in samples if t >= 0.9 * seconds]
        if not base or not end:
            out.append(f"FAIL {role} {pid}: too few samples ({len(samples)}): replaced?")
            continue
        b, e = statistics.median(base), statistics.median(end)
        bound = max(args.bound_mib, args.bound_frac * b)
        ok = e - b <= bound
        peak = max(m for _, m in samples)
        out.append(
            f"{'ok  ' if ok else 'FAIL'} {role} {pid}: RSS baseline {b:.1f} MiB, end {e:.1f} "
            f"MiB, growth {e - b:+.1f} MiB (bound {bound:.1f}), peak {peak:.1f}, "
            f"{len(samples)} samples"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plan-seeds", type=int, default=6, help="distinct plan seeds asked")
    ap.add_argument("--pause", type=float, default=0.1, help="[s] between a client's requests")
    ap.add_argument("--sample", type=float, default=2.0, help="[s] between RSS samples")
    ap.add_argument(
        "--max-checks", type=int, default=60, help="distinct plans checked; more: a sample"
    )
    ap.add_argument("--bound-mib", type=float, default=32.0)
    ap.add_argument("--bound-frac", type=float, default=0.10)
    args = ap.parse_args(argv)
    from planner.service.tokens import add_token

    soak = Soak(args.max_checks)
    rng = random.Random(args.seed)
    seconds = args.minutes * 60
    with tempfile.TemporaryDirectory(prefix="bench-soak-") as tmp:
        db = Path(tmp) / "soak.sqlite"
        res = build(db, "paper.toml")
        if res.returncode != 0:
            raise SystemExit(f"build failed: {res.stderr[-2000:]}")
        token_file = Path(tmp) / "tokens"
        secrets = [add_token(token_file, f"soak{k}") for k in range(args.clients)]
        # queue room for every client and the one regrasp plan asked after the build
        log = Path(tmp) / "serve.log"
        proc, url = _start(db, args.workers, args.clients + 1, log, token_file)
        stop = threading.Event()
        helpers = [
            threading.Thread(target=checker, args=(soak, stop)),
            threading.Thread(target=sampler, args=(soak, proc.pid, args.sample, stop)),
        ]
        try:
            workers0 = worker_pids(proc.pid)
            t0 = time.monotonic()
            t_end = t0 + seconds
            for h in helpers:
                h.start()
            clients = [
                threading.Thread(
                    target=client,
                    args=(soak, url, secrets[k], random.Random(rng.random()), t_end, args),
                )
                for k in range(args.clients)
            ]
            for c in clients:
                c.start()
            time.sleep(max(0.0, t0 + seconds / 2 - time.monotonic()))
            tb = time.monotonic()
            res = build(db, "regrasp.toml")  # the socket and peg, into the served file
            build_s = time.monotonic() - tb
            if res.returncode != 0:
                soak.bad.append(f"halfway build exit {res.returncode}: {res.stderr[-300:]}")
            else:
                # the build's rows, seen by the live server at once (one regrasp plan
                # from here, whatever the clients' draws and however long the build took)
                with httpx.Client(base_url=url, timeout=CLIENT_TIMEOUT) as c:
                    headers = {"Authorization": f"Bearer {secrets[0]}"}
                    r = c.post("/v1/plans", json=request_for("regrasp.toml"), headers=headers)
                    soak.answer("regrasp", 0, r)
                soak.new_pair.set()
            for c in clients:
                c.join()
            health = httpx.get(f"{url}/healthz", timeout=30).json()
            workers1 = worker_pids(proc.pid)
        finally:
            stop.set()
            for h in helpers:
                if h.is_alive():
                    h.join()
            _stop(proc)
        db_bytes = db.stat().st_size
    mem = memory_verdicts(soak, proc.pid, seconds, args)
    unchecked = soak.queued - set(soak.reports)
    invalid = [d for d, r in soak.reports.items() if not (r["exit"] == 0 and r.get("valid"))]
    nondet = {k: len(v) for k, v in soak.digests.items() if len(v) > 1}
    served = sum(soak.statuses.values())
    five = sum(n for s, n in soak.statuses.items() if s >= 500)
    print(
        f"soak: {args.minutes:g} min, {args.workers} workers, {args.clients} clients with "
        f"{len(secrets)} tokens; {served} requests ({dict(sorted(soak.statuses.items()))}), "
        f"{soak.found} plans found ({Counter(k for k, _ in soak.digests)} task/seed pairs), "
        f"{five} 5xx"
    )
    print(
        f"  halfway build (regrasp pair into the served {db_bytes / 2**20:.1f} MiB file): "
        f"{'ok' if soak.new_pair.is_set() else 'FAILED'} in {build_s:.1f} s; regrasp plans "
        f"after it: {sum(1 for k in soak.digests if k[0] == 'regrasp')} seeds found"
    )
    print(
        f"  check-plan --require-timed: {len(soak.reports)} distinct plans checked, "
        f"{len(invalid)} invalid, {len(unchecked)} unchecked, {len(soak.skipped)} past "
        f"--max-checks not checked (a sample); same task+seed, other plan: {nondet or 'never'}"
    )
    print(f"  workers: {workers0} at start, {workers1} at end, restarts {health.get('restarts')}")
    for line in mem:
        print(f"  {line}")
    for line in soak.bad[:20]:
        print(f"  unexpected: {line}")
    failed = (
        soak.bad
        or invalid
        or unchecked
        or nondet
        or workers0 != workers1
        or any(m.startswith("FAIL") for m in mem)
        or not soak.new_pair.is_set()
        or not any(k[0] == "regrasp" for k in soak.digests)
    )
    print(f"soak: {'FAILED' if failed else 'passed'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
