"""Test-wide settings. One BLAS thread, as the ``tuner`` command and every batch worker run
(set before numpy and CasADi load theirs): the in-process fits then round as the product does.
The JIT cache (model/jit_cache.py) is a folder of this session's, never the user's cache,
unless ``TOPFUEL_JIT_CACHE`` names one already; child processes inherit it."""

import os

import pytest

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session", autouse=True)
def _jit_cache_folder(tmp_path_factory):
    if os.environ.get("TOPFUEL_JIT_CACHE"):
        yield
        return
    os.environ["TOPFUEL_JIT_CACHE"] = str(tmp_path_factory.mktemp("jit-cache"))
    try:
        yield
    finally:
        os.environ.pop("TOPFUEL_JIT_CACHE", None)
