"""Faults: ``graspdb build`` killed with SIGKILL at random moments mid-write, then rerun.

Each round builds two parts into one database file (the second round on the file the
first left), kills the build after a random delay, runs ``graspdb db check`` (integrity,
foreign keys, our invariants) on what the kill left, reruns the build to completion
and checks again. Printed: rounds, kills that landed while the build ran, checks
passed, bytes checked. Nothing asserts a time; the round count is bounded.

    python -m bench.bench_faults [--rounds 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def _check(db: Path) -> dict:
    res = _cli("db", "check", "--db", str(db), "--json", timeout=300)
    if res.returncode not in (0, 1):
        return {"ok": False, "error": res.stderr.strip()}
    return json.loads(res.stdout)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-delay", type=float, default=20.0, help="[s] latest kill")
    args = ap.parse_args(argv)
    rng = random.Random(args.seed)
    landed = checks = failures = 0
    checked_bytes = 0
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            db = Path(tmp) / f"round{r % 2}.sqlite"  # odd rounds reuse what an even left
            cmd = [sys.executable, "-m", "cli", "build", *map(str, PARTS), "--db", str(db)]
            cmd += ["--force"] if r % 2 else []
            proc = subprocess.Popen(
                cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            delay = rng.uniform(0.5, args.max_delay)
            time.sleep(delay)
            running = proc.poll() is None
            if running:
                os.kill(proc.pid, signal.SIGKILL)
                landed += 1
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
            print(
                f"round {r}: kill at {delay:.1f} s ({'mid-build' if running else 'after it ended'})"
                f", rerun exit {rerun.returncode}, checks {'ok' if not bad else bad}",
                flush=True,
            )
    print(
        f"faults: {args.rounds} rounds, {landed} kills mid-build, {checks} db checks, "
        f"{failures} failures, {checked_bytes / 2**20:.1f} MiB checked"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
