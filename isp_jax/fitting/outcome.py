"""The solvers' settings and how their outcome is read, without JAX.

The iterative solves (:mod:`isp_jax.fitting.engine`) return an optimistix result, or its
public name when the solve was a kept program; a linear model's closed-form solve
(:mod:`isp_jax.fitting.single`) reports ``"successful"``. The helpers here read either,
importing optimistix only for an item that is not given by name, so a fit that needed no
iterative solve never imports JAX. :mod:`isp_jax.fitting.engine` re-exports them.
"""

from __future__ import annotations

import numpy as np

from isp_jax.errors import InputError
from isp_jax.fitting.registry import SOLVERS

__all__ = ["RESULT_NAMES", "DEFAULT_RTOL", "DEFAULT_ATOL", "DEFAULT_MAX_STEPS", "FIXED_GN",
           "CHORD", "check_solver", "succeeded", "result_message"]  # fmt: skip


def _optx():
    """optimistix, imported when first needed (tracing a solve, reading a result that is
    not given by name)."""
    import optimistix

    return optimistix


#: the batch-only solver: exactly ``fixed_steps`` Gauss-Newton steps, no while loop
FIXED_GN = "gauss_newton_fixed"
#: the batch-only verified chord solver (``engine.gauss_newton_chord``), fit_batch's default
CHORD = "chord"
DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-10
DEFAULT_MAX_STEPS = 256
POLISH_STEPS = 2
#: frozen-Jacobian Gauss-Newton steps of the chord solver before its refresh
CHORD_STEPS = 3
#: Gauss-Newton steps of the chord solver with a fresh Jacobian after the chord
CHORD_REFRESH = 3
#: the chord solver converged: its verifying step moved no term by more than this
#: many standard errors (or than ``atol + rtol·max(1, max|θ|)``)
CHORD_TOLERANCE = 1e-6

#: the members of ``optx.RESULTS`` by their public names (a test checks it lists them all)
RESULT_NAMES = (
    "successful",
    "max_steps_reached",
    "singular",
    "breakdown",
    "stagnation",
    "conlim",
    "nonfinite_input",
    "nonlinear_max_steps_reached",
    "nonlinear_divergence",
    "nonfinite",
)


def check_solver(solver: str, *, batch: bool = False) -> None:
    """InputError naming the valid solvers when ``solver`` is unknown."""
    valid = [*SOLVERS, FIXED_GN, CHORD] if batch else list(SOLVERS)
    if solver not in valid:
        raise InputError(f"solver={solver!r} is not one of {sorted(valid)}")


def _name(result) -> str | None:
    """The name of a result given by name (a kept solve's, also as a numpy string), or None."""
    if isinstance(result, str | np.ndarray) and np.asarray(result).dtype.kind == "U":
        return str(result)
    return None


def succeeded(result) -> np.ndarray:
    """``result == optx.RESULTS.successful`` as a numpy bool (per member when batched)."""
    if (name := _name(result)) is not None:
        return np.asarray(name == "successful")
    return np.asarray(result == _optx().RESULTS.successful)


def _message(item) -> str:
    # optimistix names its own argument; a command-line user sets it with --max-steps
    text = _optx().RESULTS[item] or "converged"
    return text.replace("`max_steps`", "max_steps (the command line's --max-steps)")


def result_message(result) -> str:
    """optimistix's message for one (unbatched) result; ``"converged"`` for success."""
    if (name := _name(result)) is not None:
        return "converged" if name == "successful" else _message(getattr(_optx().RESULTS, name))
    return _message(result)
