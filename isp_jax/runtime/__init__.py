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

Nothing here imports JAX at import time; the names are loaded on first use.
"""

from __future__ import annotations

from isp_jax._lazy import lazy_exports

# name -> module that defines it, loaded on first use: `import isp_jax` reaches this package
# (runtime.after_import), and a numpy-only command needs none of the JAX machinery below
_LAZY = {
    "BoundedDict": "isp_jax.runtime.caches",
    "bounded_cache": "isp_jax.runtime.caches",
    "clear_caches": "isp_jax.runtime.caches",
    "small_program_jit": "isp_jax.runtime.compile_options",
    "kept_program": "isp_jax.runtime.kept",
    "kept_value": "isp_jax.runtime.kept",
    "enable_compile_cache": "isp_jax.runtime.persistent",
    "disable_compile_cache": "isp_jax.runtime.persistent",
    "enable_default_cache": "isp_jax.runtime.persistent",
}

__all__ = list(_LAZY)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
