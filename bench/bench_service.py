"""Service benchmark: warm latency and throughput of ``graspdb serve`` for the paper task.

    .venv/bin/python -m bench.bench_service [--db PATH] [--requests 50] [--workers 2]
                                            [--clients 4] [--throughput-requests 40]

Starts ``graspdb serve`` on a free loopback port (a temporary database built from
assets/tasks/paper.toml unless --db is given), warms it up, then

- latency: ``--requests`` sequential paper queries (seed 0), median and p95 as the
  client sees them, split by the server's Server-Timing header into queue, resolve
  (task + stored data -> problem), plan (the search) and encode (JSON);
- throughput: ``--clients`` concurrent clients sending ``--throughput-requests``
  queries in all to ``--workers`` workers, in plans per second.

Nothing is asserted; the machine is shared, so figures move between runs.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "assets" / "tasks" / "paper.toml"
START_TIMEOUT = 240.0  # [s]


def paper_request() -> dict:
    data = tomllib.loads(PAPER.read_text())
    for spec in data["parts"].values():
        spec["part"] = Path(spec.pop("mesh")).stem  # stored parts are named by mesh stem
    return data


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _timing(header: str) -> dict[str, float]:
    """'queue;dur=0.1, plan;dur=300' -> {'queue': 0.0001, 'plan': 0.3} [s]."""
    out = {}
    for item in header.split(","):
        name, _, dur = item.strip().partition(";dur=")
        out[name] = float(dur) / 1e3
    return out


def _pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, round(q * (len(values) - 1)))]


def _start(db: Path, workers: int, clients: int, log: Path) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    cmd = [sys.executable, "-m", "cli", "serve", "--db", str(db), "--port", str(port)]
    cmd += ["--workers", str(workers), "--queue", str(max(0, clients - workers))]
    with open(log, "wb") as f:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    t_end = time.monotonic() + START_TIMEOUT
    while time.monotonic() < t_end:
        if proc.poll() is not None:
            raise SystemExit(f"the server exited:\n{log.read_text()[-3000:]}")
        try:
            if httpx.get(f"{url}/healthz", timeout=5).status_code == 200:
                return proc, url
        except httpx.TransportError:
            pass
        time.sleep(0.25)
    proc.kill()
    raise SystemExit("the server did not start")


def latency(url: str, task: dict, n: int) -> None:
    totals, parts = [], []
    with httpx.Client(base_url=url, timeout=300) as c:
        for _ in range(3):  # warm-up: first queries pay lazy imports and caches
            c.post("/v1/plans", json=task)
        for _ in range(n):
            t = time.perf_counter()
            r = c.post("/v1/plans", json=task, params={"seed": 0})
            totals.append(time.perf_counter() - t)
            if r.status_code != 200 or r.json()["status"] != "found":
                raise SystemExit(f"unexpected answer {r.status_code}: {r.text[:300]}")
            parts.append(_timing(r.headers["server-timing"]))
    print(f"latency, paper task, {n} sequential requests (warm):")
    print(
        f"  median {statistics.median(totals):.3f} s   p95 {_pct(totals, 0.95):.3f} s   "
        f"min {min(totals):.3f} s   max {max(totals):.3f} s   (target: median <= 0.5 s)"
    )
    names = list(parts[0])
    row = "   ".join(f"{k} {statistics.median([p[k] for p in parts]):.3f}" for k in names)
    rest = statistics.median([t - sum(p.values()) for t, p in zip(totals, parts, strict=True)])
    print(f"  where the time goes (medians, s): {row}   http+ipc {rest:.3f}")


def throughput(url: str, task: dict, clients: int, total: int, workers: int) -> None:
    counter = iter(range(total))
    lock = threading.Lock()
    statuses: list[int] = []

    def run() -> None:
        with httpx.Client(base_url=url, timeout=300) as c:
            while True:
                with lock:
                    i = next(counter, None)
                if i is None:
                    return
                r = c.post("/v1/plans", json=task, params={"seed": i % 3})
                with lock:
                    statuses.append(r.status_code)

    threads = [threading.Thread(target=run) for _ in range(clients)]
    t = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t
    ok = statuses.count(200)
    print(f"throughput, {workers} workers, {clients} clients, {total} requests:")
    print(
        f"  {ok / wall:.2f} plans/s ({ok} x 200 in {wall:.1f} s; other statuses: "
        f"{sorted(set(statuses) - {200}) or 'none'}; {os.cpu_count()} CPUs on this machine)"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, default=None, help="a database with the paper pair")
    ap.add_argument("--requests", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--throughput-requests", type=int, default=40)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench-service-") as tmp:
        db = args.db
        if db is None:
            db = Path(tmp) / "s.sqlite"
            subprocess.run(
                [sys.executable, "-m", "cli", "build", "--task", str(PAPER), "--db", str(db)],
                cwd=ROOT,
                check=True,
                capture_output=True,
            )
        proc, url = _start(db, args.workers, args.clients, Path(tmp) / "serve.log")
        try:
            task = paper_request()
            latency(url, task, args.requests)
            throughput(url, task, args.clients, args.throughput_requests, args.workers)
        finally:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    main()
