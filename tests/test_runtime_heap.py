"""isp_jax.runtime.heap: with the heap held steady, freed buffers are reused, not refaulted."""

import platform
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc",
    reason="glibc's malloc thresholds",
)

#: rounds of three 8 MiB mallocs, written and freed (the pattern of a sweep's chunks: the
#: freed top of the heap, 24 MiB, exceeds glibc's dynamic trim threshold of 16 MiB);
#: prints the page faults of each round
PROBE = r"""
import ctypes, resource, sys
from isp_jax.runtime.heap import steady_heap
if sys.argv[1] == "steady":
    assert steady_heap()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
size, faults = 8 << 20, []
for _ in range(10):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    blocks = [libc.malloc(size) for _ in range(3)]
    for b in blocks:
        ctypes.memset(b, 1, size)
    for b in reversed(blocks):
        libc.free(b)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
print(*faults)
"""


def _faults(mode: str) -> list[int]:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True,
                         check=True, timeout=60)  # fmt: skip
    return [int(x) for x in out.stdout.split()]


def test_steady_heap_reuses_freed_buffers_where_glibc_would_return_them():
    block_pages = (8 << 20) // 4096
    plain, steady = _faults("plain"), _faults("steady")
    # glibc's own thresholds: every round maps at least one block afresh
    assert min(plain[1:]) >= block_pages
    # held steady: after the first round the same memory serves every round
    assert sum(steady[1:]) < block_pages


def test_steady_heap_is_set_once_and_reports_it():
    from isp_jax.runtime.heap import steady_heap

    assert steady_heap() is True
    assert steady_heap() is True
