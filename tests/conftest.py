"""Test-wide settings. One BLAS thread, as the ``tuner`` command and every batch worker run
(set before numpy and CasADi load theirs): the in-process fits then round as the product does."""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
