"""Shared settings of the fuzz tests (tests/test_fuzz_*.py).

``make test`` runs a short, derandomised pass (the same examples every run, so CI is
deterministic); ``make fuzz`` sets ``GRASPDB_FUZZ=long`` for a long randomised one
whose failures Hypothesis keeps in its example database (.hypothesis/), replayed
first on the next run. A failure found either way is kept as an ``@example`` or a
corpus entry of the test it broke.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

LONG = os.environ.get("GRASPDB_FUZZ", "") == "long"


def fuzz_settings(short: int, long: int = 0, **kw) -> settings:
    """``short`` examples (derandomised) in make test, ``long`` (default 20x) in make fuzz."""
    return settings(
        max_examples=(long or 20 * short) if LONG else short,
        derandomize=not LONG,
        deadline=None,  # time is bounded by the resource limits, never asserted
        database=None if not LONG else settings.default.database,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
        **kw,
    )
