"""The graspdb command line."""

import os

# The build's BLAS products are small (planes x 3 by 3 x directions, edges x 3 by 3 x
# edges): OpenBLAS's threads cost more than they give, and on a loaded machine their
# spinning counts as CPU (the CAD pair's pair stage: 8.1 s CPU with them, 3.5 s
# without, the same rows). One thread unless the user sets it; numpy's OpenBLAS reads
# this when it loads, so it is set before anything imports numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
