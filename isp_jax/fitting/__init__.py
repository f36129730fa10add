"""Least-squares fitting, in the inference layer, one job per module (data flow: the
problem's information (:mod:`isp_jax.information`: Jacobian, identifiability,
covariance) -> engine -> robust -> single, batch; verdict):

- :mod:`~isp_jax.fitting.registry`: the registries :data:`SOLVERS` and :data:`LOSSES`.
- :mod:`~isp_jax.fitting.engine`: one optimistix solve, polish steps, results.
- :mod:`~isp_jax.fitting.linear`: ``solve_linear``: linear models in closed form.
- :mod:`~isp_jax.fitting.robust`: IRLS with a loss of :data:`LOSSES`.
- :mod:`~isp_jax.fitting.single`: ``fit(problem) -> FitResult``.
- :mod:`~isp_jax.fitting.batch`: ``fit_batch(problem, data_stack) -> BatchFitResult``.
- :mod:`~isp_jax.fitting.verdict`: the plausibility verdict of a fit.

The names below are loaded on first use, so that the CLI's registries do not import
optimistix.
"""

from __future__ import annotations

from isp_jax._lazy import lazy_exports

_LAZY = {
    "fit": "isp_jax.fitting.single",
    "FitResult": "isp_jax.fitting.single",
    "fit_batch": "isp_jax.fitting.batch",
    "BatchFitResult": "isp_jax.fitting.batch",
    "solve_linear": "isp_jax.fitting.linear",
    "LinearSolution": "isp_jax.fitting.linear",
    "SOLVERS": "isp_jax.fitting.registry",
    "LOSSES": "isp_jax.fitting.registry",
}

__all__ = list(_LAZY)


__getattr__, __dir__ = lazy_exports(__name__, globals(), _LAZY, __all__)
