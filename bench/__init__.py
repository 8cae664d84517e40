"""The benchmarks (`make bench`, or one: `python -m bench.bench_plan`)."""

import os

# One BLAS thread, as the CLI and the tests run (see cli/__init__.py), before numpy loads:
# OpenBLAS threading a small product costs a warm paper plan about 0.06 s more CPU.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
