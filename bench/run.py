"""``make bench``: every benchmark in turn (none is a test; nothing asserts times)."""

from __future__ import annotations

import importlib
import sys

SUITES = (
    "bench.bench_build",
    "bench.bench_repair",
    "bench.bench_cad_build",
    "bench.bench_exact_sweep",  # issue 21: the insertion sweep on the meshes vs the pieces
    "bench.bench_distributed",
    "bench.bench_floor",  # issue 25: the whole plan process against the floor
    "bench.bench_plan",
    "bench.bench_sequence",
    "bench.bench_scale",  # issue 25: build and plan time against N parts; service vs clients
    "bench.bench_catalogue",  # issue 25: 1,000 parts and 500 pairs, the paper task in it
    "bench.bench_random",
    "bench.bench_families",
    "bench.bench_timing",
    "bench.bench_robot",
    "bench.bench_batch",  # issue 25: batched collision checks, before / after in one run
    "bench.bench_service",
    "bench.bench_soak",  # issue 24: 10 min of serve, a build halfway, RSS per worker
    "bench.bench_faults",  # issue 24: builds, serve workers and the server SIGKILLed
    "bench.bench_simulate",
    "bench.bench_screw",  # issue 26: screw joints, plan time against turns, regrasps
)


def main() -> int:
    """Run every bench; a bench that reports a failure (a nonzero return: an invalid plan,
    a broken comparison) is named at the end and makes the exit status 1."""
    failed = []
    for name in SUITES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            print(f"\n== {name}: not available ({exc})")
            continue
        print(f"\n== {name}", flush=True)
        rc = mod.main([]) if "argv" in mod.main.__code__.co_varnames else mod.main()
        if isinstance(rc, int) and not isinstance(rc, bool) and rc != 0:
            failed.append(name)
    if failed:
        print(f"\n== failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
