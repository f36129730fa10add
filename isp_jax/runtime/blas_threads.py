"""One BLAS thread for many small linear-algebra calls (:func:`single_blas_thread`).

The sky-model choice's scores run tens of thousands of eigendecompositions of matrices of
about a hundred rows. OpenBLAS threads such calls, and the threads' start-up and
synchronisation cost more than the work, more so on a shared machine; one thread does the
same arithmetic (the results agree to rounding). The thread count of every OpenBLAS that
numpy and scipy loaded (each wheel bundles its own) is set through its own entry point and
put back afterwards; where none is found this does nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

__all__ = ["single_blas_thread"]

# the set/get pairs of OpenBLAS builds: scipy-openblas (64- and 32-bit ints), plain OpenBLAS
_ENTRY_POINTS = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)


@cache
def _controls() -> tuple:
    """``(set, get)`` of each OpenBLAS bundled with numpy and scipy."""
    import numpy

    folders = [os.path.join(os.path.dirname(os.path.dirname(numpy.__file__)), name)
               for name in ("numpy.libs", "scipy.libs")]  # fmt: skip
    out = []
    for path in sorted(p for f in folders for p in glob.glob(os.path.join(f, "*openblas*.so*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for set_name, get_name in _ENTRY_POINTS:
            if hasattr(lib, set_name) and hasattr(lib, get_name):
                setter, getter = getattr(lib, set_name), getattr(lib, get_name)
                setter.argtypes, getter.restype = [ctypes.c_int], ctypes.c_int
                out.append((setter, getter))
                break
    return tuple(out)


@contextmanager
def single_blas_thread() -> Iterator[None]:
    """Run the block with one OpenBLAS thread, then restore each library's count."""
    controls = _controls()
    before = [get() for _, get in controls]
    for setter, _ in controls:
        setter(1)
    try:
        yield
    finally:
        for (setter, _), count in zip(controls, before, strict=True):
            setter(count)
