"""The runtime layer (base): how the package's programs are compiled, kept and cached.

- :mod:`~isp_jax.runtime.compile_options`: :func:`small_program_jit`, the XLA options of
  small programs on the CPU;
- :mod:`~isp_jax.runtime.kept`: :func:`kept_program`, programs exported once and loaded by
  later processes, and :func:`kept_value`;
- :mod:`~isp_jax.runtime.persistent`: the caches kept across processes (JAX's compilation
  cache and the kept programs), on by default, :func:`enable_compile_cache` and
  :func:`disable_compile_cache`, ``ISP_JAX_CACHE_DIR``;
- :mod:`~isp_jax.runtime.caches`: every in-process cache bounded and registered,
  :func:`clear_caches`;
- :mod:`~isp_jax.runtime.fusion`: ``ZERO`` and :func:`materialised`, which shape what
  XLA is given without changing what is computed.
- :mod:`~isp_jax.runtime.blas_threads`: :func:`~isp_jax.runtime.blas_threads.single_blas_thread`,
  one OpenBLAS thread for many small numpy linear-algebra calls.

Nothing here imports JAX at import time.
"""

from __future__ import annotations

from isp_jax.runtime.caches import BoundedDict, bounded_cache, clear_caches
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.runtime.kept import kept_program, kept_value
from isp_jax.runtime.persistent import (
    disable_compile_cache,
    enable_compile_cache,
    enable_default_cache,
)

__all__ = [
    "BoundedDict",
    "bounded_cache",
    "clear_caches",
    "small_program_jit",
    "kept_program",
    "kept_value",
    "enable_compile_cache",
    "disable_compile_cache",
    "enable_default_cache",
]
