"""tuner/memory.py: with freed memory kept, a large block reused does not fault its pages in
again (the control: the same loop in a process without it faults on every reuse)."""

from __future__ import annotations

import subprocess
import sys

import pytest

LOOP = """
import ctypes, resource, sys
ctypes.CDLL(None).prctl(41, 1, 0, 0, 0)     # PR_SET_THP_DISABLE: 4 KiB pages, as a fit sees
import numpy as np
from tuner.memory import keep_freed_memory
ok = keep_freed_memory() if sys.argv[1] == "keep" else None
np.ones(8 << 20).sum()                      # 64 MiB once, so both count reuses only
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    np.ones(8 << 20).sum()                  # 64 MiB allocated, touched and freed
print(ok, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", LOOP, mode], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc only")
def test_a_reused_block_is_not_faulted_in_again():
    ok, kept = _faults("keep")
    _, control = _faults("plain")
    pages = 20 * (64 << 20) // 4096
    assert ok == "True"
    assert control > 0.8 * pages, control  # every reuse a fresh mmap, zeroed page by page
    assert kept < 0.05 * pages, (kept, control)


def test_it_is_set_once_and_says_so():
    from tuner.memory import keep_freed_memory

    first = keep_freed_memory()
    assert keep_freed_memory() is first
