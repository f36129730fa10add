"""A float64 arc tangent that XLA's CPU code vectorises: :func:`vector_atan_jit`.

XLA lowers the float64 ``atan`` primitive on the CPU to scalar code: over a grid of
millions of poses (the η surface, eq. 34) it costs most of the time. :func:`atan` is the
same function written as Cephes' ``atan`` (three-interval range reduction, a degree 4/5
rational approximation, the reduction's ``π/4`` carried in two parts) with ``where`` for
the branches, so that XLA emits vectorised loops. It agrees with the correctly rounded
result to 1 ulp over the whole float64 range, signed zeros, infinities and NaN included
(``tests/test_runtime_vector_atan.py``; subnormal inputs are returned as they are, as by
XLA's ``atan``).

:func:`vector_atan_jit` compiles a program with :func:`atan` in place of the float64
``atan`` primitive, on the CPU only and only for that program: a user's own
``jax.jit`` programs and all derivatives (the primitive's JVP rule is unchanged) are
not affected. The sweeps (``isp_jax.sweep``) use it; the equations keep calling
``jnp.arctan``.

``atan2`` keeps XLA's lowering: on the exact-readout surfaces it is a small part of the
cost, and written the same way its divisions split the program's loop into several, each
evaluating the chain of rotations that feeds it again (measured slower there).
"""

from __future__ import annotations

import functools
import math

from isp_jax.runtime.caches import BoundedDict

__all__ = ["atan", "vector_atan_jit"]

# Cephes atan.c: atan(t) = t + t z P(z) / Q(z), z = t², for |t| <= 0.66 after reduction
_P = (-8.750608600031904122785e-01, -1.615753718733365076637e01, -7.500855792314704667340e01,
      -1.228866684490136173410e02, -6.485021904942025371773e01)  # fmt: skip
_Q = (2.485846490142306297962e01, 1.650270098316988542046e02, 4.328810604912902668951e02,
      4.853903996359136964868e02, 1.945506571482613964425e02)  # fmt: skip
_TAN_3PI_8 = 2.41421356237309504880
#: π/4 - fl(π/4): the part of π/4 that float64 drops, added before fl(π/4)
_PIO4_LO = 3.061616997868382943065e-17
#: below this atan(x) rounds to x (x²/3 < 2⁻⁵⁴); XLA's CPU code flushes subnormal
#: operands of arithmetic to zero, so the tiny inputs are passed through
_TINY = 2.0**-27


def atan(x):
    """``arctan(x)`` for float64 ``x``, from vectorisable operations (to 1 ulp)."""
    import jax.numpy as jnp

    ax = jnp.abs(x)
    big, mid = ax > _TAN_3PI_8, ax > 0.66
    # the reduced argument -1/|x| (big), (|x|-1)/(|x|+1) (mid) or |x|, in one division
    t = jnp.where(big, -1.0, jnp.where(mid, ax - 1.0, ax)) / jnp.where(
        big, ax, jnp.where(mid, ax + 1.0, 1.0)
    )
    z = t * t
    p = (((_P[0] * z + _P[1]) * z + _P[2]) * z + _P[3]) * z + _P[4]
    q = ((((z + _Q[0]) * z + _Q[1]) * z + _Q[2]) * z + _Q[3]) * z + _Q[4]
    quarters = big.astype(ax.dtype) + mid.astype(ax.dtype)  # 0, π/4 or π/2 added
    r = (t + t * (z * p / q) + quarters * _PIO4_LO) + quarters * (math.pi / 4)
    return jnp.copysign(jnp.where(ax < _TINY, ax, r), x)


@functools.cache
def _lowering():
    """JAX's lowering parameters with float64 ``atan`` lowered through :func:`atan` (any
    other dtype by JAX's own rule); ``None`` where this JAX has no lowering overrides
    (the programs then compile with XLA's ``atan``: the same values, slower)."""
    import numpy as np
    from jax import lax
    from jax.interpreters import mlir

    try:  # JAX's (private) per-program lowering overrides, as used by jax2tf and Pallas
        from jax._src.interpreters.mlir import LoweringParameters, _lowerings
    except ImportError:
        return None
    default = _lowerings.get(lax.atan_p)
    if default is None or "override_lowering_rules" not in LoweringParameters.__dataclass_fields__:
        return None
    ours = mlir.lower_fun(atan, multiple_results=False)

    def rule(ctx, x, **params):
        if ctx.avals_in[0].dtype == np.float64:
            return ours(ctx, x)
        return default.rule(ctx, x, **params)

    return LoweringParameters(override_lowering_rules=((lax.atan_p, rule),))


def _signature(x) -> tuple:
    """What a traced argument's program depends on (``jax.jit``'s own cache key, roughly)."""
    import numpy as np

    dtype = x.dtype if hasattr(x, "dtype") else np.result_type(x)
    return (type(x), np.shape(x), dtype, getattr(x, "weak_type", False),
            getattr(x, "sharding", None))  # fmt: skip


def vector_atan_jit(fn, *, cpu_compiler_options: dict | None = None, **jit_kwargs):
    """``jax.jit(fn, **jit_kwargs)`` whose float64 ``atan`` is compiled as :func:`atan` on
    the CPU (the same values to 1 ulp, vectorised).

    One compiled program per argument signature (types, shapes, dtypes, shardings), in a
    bounded cache; on other backends, or under an outer trace, it is ``jax.jit``. The
    program takes positional array arguments (no static ones: ``jit_kwargs`` may not
    name any). ``cpu_compiler_options``: XLA options of the CPU compile; an XLA that
    rejects them (an experimental option it no longer has) compiles with its defaults.
    """
    import jax

    if {"static_argnums", "static_argnames"} & set(jit_kwargs):
        raise TypeError("vector_atan_jit: static arguments are not supported")

    jitted = jax.jit(fn, **jit_kwargs)
    compiled = BoundedDict(8)

    @functools.wraps(fn)
    def run(*args):
        leaves, tree = jax.tree.flatten(args)
        lowering = _lowering()
        if (
            lowering is None
            or jax.default_backend() != "cpu"
            or any(isinstance(x, jax.core.Tracer) for x in leaves)
        ):
            return jitted(*args)
        key = (tree, bool(jax.config.jax_enable_x64), *(_signature(x) for x in leaves))
        program = compiled.get(key)
        if program is None:
            lowered = jitted.trace(*args).lower(_private_parameters=lowering)
            try:
                program = lowered.compile(cpu_compiler_options)
            except jax.errors.JaxRuntimeError:
                if not cpu_compiler_options:
                    raise
                program = lowered.compile()  # an option this XLA does not have
            compiled[key] = program
        return program(*args)

    return run
