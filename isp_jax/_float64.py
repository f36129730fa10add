"""The float64 policy of isp_jax.

Calibration terms are arcseconds (about 5e-6 rad): float32's 1.2e-7
relative precision leaves barely two significant digits of such a term
after a few rotations, so every computation here runs in float64.

Policy, in two layers:

1. ``import isp_jax`` turns on ``jax_enable_x64`` once, unless the environment
   variable ``ISP_JAX_NO_GLOBAL_X64=1`` is set: at once when JAX is imported
   already, else the moment JAX is first imported (by the package or by the user;
   :mod:`isp_jax.runtime.after_import`), so that ``import isp_jax`` itself does
   not import JAX. This makes the algebra types and kernels float64 by default,
   as a metrology user expects. It is the one global setting the package touches;
   it is documented in the README and tested.
2. The high-level entry points (fit, sample, simulate, sweep, forward) run
   inside :func:`float64`, a ``jax.enable_x64(True)`` context, and cast their
   inputs, so that they return float64 results even when the user has turned
   the global flag off (or set the variable above). The user's global flag is
   left as it was.
"""

from __future__ import annotations

import functools
import os
import sys

__all__ = ["float64", "enable_global_x64"]


#: :func:`float64` calls running that began before JAX was imported (layer 2 then has no
#: context to enter: a numpy computation is float64 as it is)
_NUMPY_CALLS = [0]
#: the opted-out flag to restore once those calls end, when one of them imported JAX
_RESTORE: list[bool] = []


def _opted_out() -> bool:
    return os.environ.get("ISP_JAX_NO_GLOBAL_X64", "") in ("1", "true", "yes")


def enable_global_x64() -> None:
    """Turn on JAX's float64 globally (layer 1), unless opted out by env (run when JAX is
    imported: importing this module does not import it). Opted out, JAX imported inside a
    :func:`float64` call runs float64 until that call returns (layer 2)."""
    import jax  # here: `import isp_jax` must not import JAX (runtime/after_import.py)

    if not _opted_out():
        jax.config.update("jax_enable_x64", True)
    elif _NUMPY_CALLS[0] and not _RESTORE:
        _RESTORE.append(bool(jax.config.read("jax_enable_x64")))
        jax.config.update("jax_enable_x64", True)


def float64(fn):
    """Decorator: run ``fn`` with float64 enabled (layer 2), flag restored after.

    Without JAX imported (a linear fit is numpy throughout) the call enters no JAX
    context and imports nothing; should it import JAX, float64 holds until it returns."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        jax = sys.modules.get("jax")
        if jax is not None and hasattr(jax, "enable_x64"):
            with jax.enable_x64(True):
                return fn(*args, **kwargs)
        _NUMPY_CALLS[0] += 1
        try:
            return fn(*args, **kwargs)
        finally:
            _NUMPY_CALLS[0] -= 1
            if not _NUMPY_CALLS[0] and _RESTORE:
                sys.modules["jax"].config.update("jax_enable_x64", _RESTORE.pop())

    return wrapper
