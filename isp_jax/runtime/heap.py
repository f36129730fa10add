"""The C heap in the steady state of a long computation (:func:`steady_heap`).

A sweep runs one compiled program per chunk; XLA allocates each chunk's output and
intermediate buffers (a few MiB) with ``malloc`` and frees them when the chunk has been
copied out. glibc adjusts its thresholds as it goes (a freed ``mmap`` chunk raises the
``mmap`` threshold to its size and the trim threshold to twice that) and returns the free
top of a heap to the kernel once it exceeds the trim threshold. Whether a chunk's freed
buffers cross that line depends on the process's history (which thread allocated first,
what was freed before), so in some processes the next chunk's buffers are mapped afresh
and every chunk pays for thousands of page faults (measured on a 4096 x 4096 η surface:
10,000-30,000 faults and up to twice the time of the same call in another process).

:func:`steady_heap` fixes glibc's thresholds at the values its own adjustment reaches in a
long-running process (``mmap`` above 32 MiB, glibc's largest dynamic threshold on 64-bit;
trim above twice that), so repeated chunks reuse their memory in every process. It is
process-wide and not undone (glibc has no way to read or restore its dynamic state);
elsewhere than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import platform
import sys
from functools import cache

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "steady_heap"]

#: ``malloc`` requests above this are mapped on their own (glibc's DEFAULT_MMAP_THRESHOLD_MAX)
MMAP_THRESHOLD = 32 * 1024 * 1024
#: a heap's free top is returned to the kernel above this (glibc's dynamic rule: 2x ``mmap``)
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


@cache
def steady_heap() -> bool:
    """Fix glibc's ``mmap`` and trim thresholds (once per process); ``False`` off glibc."""
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
