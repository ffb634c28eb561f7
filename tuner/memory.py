"""Freed memory kept in the process instead of handed back to the kernel and faulted in again.

A fit allocates and frees the same large blocks thousands of times (MUMPS's factor workspace
each factorization, the sensitivity matrices each Jacobian). glibc serves blocks above its
mmap threshold (at most 32 MiB) with a fresh ``mmap`` each time and returns them on free, so
every reuse faults its pages in again, zeroed by the kernel: on ref01 2.5 million minor page
faults, 7.6 s of system time in an 88 s fit, and two fits side by side then contend for the
memory bandwidth the zeroing takes. With mmap off and a 1 GiB trim threshold the heap keeps
what it freed: 0.22 million faults, 1.2 s of system time, the same fit to the last digit.
The process keeps up to ``trim_bytes`` of freed memory (ref01's peak grows 614 -> 747 MiB).

``mallopt`` reaches the main thread's heap only: a thread has an arena of its own, which
gives freed memory back whatever the thresholds say. A Dask worker fits in a thread, and its
nanny even starts it with ``MALLOC_TRIM_THRESHOLD_=65536`` (its ``pre-spawn-environ``): a
batch worker therefore gets ``WORKER_ENV`` in its environment before it starts (one arena,
no mmap, the same trim threshold).
"""

from __future__ import annotations

import ctypes
import sys

M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
M_MMAP_MAX = -4
TRIM_BYTES = 1 << 30
# glibc reads these at process start: one arena for all threads, no mmap, the trim threshold
WORKER_ENV = {"MALLOC_ARENA_MAX": "1", "MALLOC_MMAP_MAX_": "0",
              "MALLOC_TRIM_THRESHOLD_": str(TRIM_BYTES)}
_DONE: list[bool] = []


def keep_freed_memory(trim_bytes: int = TRIM_BYTES) -> bool:
    """Tell glibc's malloc to serve every block from the heap and keep up to ``trim_bytes``
    of freed memory (process-wide, for allocations from now on; children forked later
    inherit it). True when set; False, and nothing changed, where malloc is not glibc's."""
    if _DONE:
        return _DONE[0]
    ok = False
    if sys.platform.startswith("linux"):
        try:
            mallopt = ctypes.CDLL(None).mallopt  # the process's own C library (glibc's, or
            # musl's, whose mallopt does nothing and says so)
            ok = bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, trim_bytes))
        except (OSError, AttributeError):
            ok = False
    _DONE.append(ok)
    return ok
