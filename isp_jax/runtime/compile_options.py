"""How the package's small programs are compiled: :func:`small_program_jit`.

A single fit, its Jacobian, a prediction over a few thousand poses, one readout: their
run time is small against their XLA compile time on the CPU, and a user's first
``isp-jax fit`` is mostly compiling. On the CPU these programs are compiled without
XLA's (new) fusion emitters and at LLVM optimisation level 0 (:data:`CPU_OPTIONS`),
which compiles them faster and, for these programs, also runs them faster than XLA's
defaults, with the same results to rounding (IEEE semantics kept, no fast math).
``experiments/bench.py`` measures both.

Large vmapped programs (``fit_batch``, sweeps, the posterior) and calls of more than
:data:`LARGE_INPUT` elements keep XLA's defaults: there the fusion emitters are faster.
On other backends every program keeps XLA's defaults. The options are chosen at the
first call, when JAX's backend is known: creating such a program does not initialise JAX.
"""

from __future__ import annotations

import functools

from isp_jax.runtime.caches import BoundedDict

__all__ = ["CPU_OPTIONS", "GRID_CPU_OPTIONS", "LARGE_INPUT", "small_program_jit"]

#: XLA compile options of small programs on the CPU (``jax.jit(compiler_options=...)``)
CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False, "xla_backend_optimization_level": 0}
#: XLA compile options of the sweeps' grid programs on the CPU (``isp_jax.sweep``): XLA's
#: experimental YNNPACK fusions off. They turn the product of two per-axis values (the
#: sine of Ω times the cosine of α) into a library call of its own, one more pass over the
#: grid's memory; without them it stays in the loop that uses it (the same values)
GRID_CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": ""}
#: a call of more elements than this (:func:`_elements`) is compiled with XLA's defaults
#: (the exact readout of 20,000 simulated grids runs faster with them, the envelope's
#: few thousand poses slower)
LARGE_INPUT = 1 << 17


def _elements(leaves) -> int:
    """The size of a call: its input elements, or the points its inputs broadcast to (a
    readout of ``(n, 1)`` errors at ``(1, m)`` poses evaluates ``n m`` points)."""
    import numpy as np

    shapes = [np.shape(x) for x in leaves if hasattr(x, "shape")]
    total = sum(int(np.prod(s)) for s in shapes)
    try:
        return max(total, int(np.prod(np.broadcast_shapes(*shapes))))
    except ValueError:  # shapes that do not broadcast together (a fit's data)
        return total


def small_program_jit(fn=None, **jit_kwargs):
    """``jax.jit(fn, **jit_kwargs)`` compiled with :data:`CPU_OPTIONS` on the CPU, for calls
    with at most :data:`LARGE_INPUT` input elements (XLA's defaults above).

    Usable as ``small_program_jit(fn)`` or as a decorator
    (``@small_program_jit(static_argnums=0)``). Under an outer trace the call is
    inlined as any nested jit (the outer program's options apply).
    """
    if fn is None:
        return functools.partial(small_program_jit, **jit_kwargs)
    import jax

    nested = jax.jit(fn, **jit_kwargs)  # under a trace: inlined, options are the caller's
    per_backend = BoundedDict(4)  # (backend, small) -> its jitted program

    @functools.wraps(fn)
    def run(*args, **kwargs):
        leaves = jax.tree.leaves((args, kwargs))
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return nested(*args, **kwargs)
        backend = jax.default_backend()
        small = _elements(leaves) <= LARGE_INPUT
        jitted = per_backend.get((backend, small))
        if jitted is None:
            options = dict(CPU_OPTIONS) if backend == "cpu" and small else None
            jitted = jax.jit(fn, compiler_options=options, **jit_kwargs)
            per_backend[(backend, small)] = jitted
        return jitted(*args, **kwargs)

    return run
