"""Freed memory kept in the process instead of handed back to the kernel and faulted in again.

A fit allocates and frees the same large blocks thousands of times (MUMPS's factor workspace
each factorization, the sensitivity matrices each Jacobian). glibc serves large blocks with a
fresh ``mmap`` and returns them, and trims the top of its heap, so every reuse faults the
pages in again, zeroed by the kernel: on ref01 2.5 million minor page faults, 7.6 s of
system time in an 88 s fit. With mmap off and a 1 GiB trim threshold the heap keeps what it
freed: 0.22 million faults, 1.2 s of system time, 76 s, the same fit to the last digit. The
process keeps up to ``TRIM_BYTES`` of freed memory (ref01's peak grows 614 -> 747 MiB).

The settings are process-wide, but a thread allocates from an arena of its own, made of
heaps of at most 64 MiB that go back to the kernel as they empty: measured, a thread that
allocates and frees a 64 MiB block faults every page in again with these settings, and not
at all with one arena. A Dask worker fits in a thread, and its nanny even starts it with
``MALLOC_TRIM_THRESHOLD_=65536``: a batch worker gets ``WORKER_ENV`` in its environment
before it starts (one arena for every thread, no mmap, the same trim threshold).
"""

from __future__ import annotations

import ctypes
import functools
import platform
import sys

M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
M_MMAP_MAX = -4
TRIM_BYTES = 1 << 30
# glibc reads these at process start: one arena for all threads, no mmap, the trim threshold
WORKER_ENV = {"MALLOC_ARENA_MAX": "1", "MALLOC_MMAP_MAX_": "0",
              "MALLOC_TRIM_THRESHOLD_": str(TRIM_BYTES)}


def is_glibc() -> bool:
    """Whether this process's C library is glibc (the only one these settings are for)."""
    return sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


@functools.cache
def keep_freed_memory() -> bool:
    """Tell glibc's malloc to serve every block from the heap and keep up to ``TRIM_BYTES``
    of freed memory (process-wide, for allocations from now on; children forked later
    inherit it); once per process. True when both are set; False where the C library is not
    glibc (nothing is changed there)."""
    if not is_glibc():
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0)) & bool(mallopt(M_TRIM_THRESHOLD, TRIM_BYTES))
