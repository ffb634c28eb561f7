"""tuner/memory.py: with freed memory kept, a large block reused does not fault its pages in
again (the control: the same loop in a process without it faults on every reuse), and the
settings are made once per process."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from tuner.memory import is_glibc

ROOT = Path(__file__).resolve().parents[3]
LOOP = """
import ctypes, resource, sys
assert ctypes.CDLL(None).prctl(41, 1, 0, 0, 0) == 0  # PR_SET_THP_DISABLE: small pages
import numpy as np
from tuner.memory import keep_freed_memory
ok = keep_freed_memory() if sys.argv[1] == "keep" else None
np.ones(8 << 20).sum()                      # 64 MiB once, so both count reuses only
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    np.ones(8 << 20).sum()                  # 64 MiB allocated, touched and freed
print(ok, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""
ONCE = """
import ctypes
from tuner.memory import keep_freed_memory
first = keep_freed_memory()
ctypes.CDLL = None                          # a second call that reached mallopt would fail
print(first, keep_freed_memory())
"""


def _python(code: str, *args: str) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}  # glibc's
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True,
                          text=True, check=True, cwd=ROOT, env=env).stdout.split()


@pytest.mark.skipif(not is_glibc(), reason="glibc's malloc only")
def test_a_reused_block_is_not_faulted_in_again():
    ok, kept = _python(LOOP, "keep")
    _, control = _python(LOOP, "plain")
    pages = 20 * (64 << 20) // resource.getpagesize()
    assert ok == "True"
    assert int(control) > 0.8 * pages, control  # every reuse a fresh mmap, page by page
    assert int(kept) < 0.05 * pages, (kept, control)


@pytest.mark.skipif(not is_glibc(), reason="glibc's malloc only")
def test_it_is_set_once_per_process():
    assert _python(ONCE) == ["True", "True"]
