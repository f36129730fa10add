"""Bayesian uncertainty of the calibration terms: ``sample(problem, ...) -> Posterior``.

Modules: ``priors`` (priors and support boxes), ``logpost`` (the jitted,
vmapped log-posterior), ``start`` (walkers from the least-squares fit),
``emcee_driver`` (chunked sampling, checkpoints, resume), ``nuts_driver``
(blackjax NUTS), ``diagnostics`` (τ, n_eff, split R-hat, the verdict),
``shape`` (Gaussianity and Laplace agreement), ``posterior`` (the result).
"""

from isp_jax.bayes.diagnostics import Diagnostics
from isp_jax.bayes.posterior import Posterior
from isp_jax.bayes.priors import (
    DEFAULT_SIGMA_PRIOR,
    DEFAULT_TERM_PRIOR,
    HalfNormal,
    LogUniform,
    Normal,
    Uniform,
    parse_prior,
)
from isp_jax.bayes.sampling import DEFAULTS, SAMPLERS, sample

__all__ = [
    "sample",
    "Posterior",
    "Diagnostics",
    "Normal",
    "Uniform",
    "HalfNormal",
    "LogUniform",
    "parse_prior",
    "DEFAULT_TERM_PRIOR",
    "DEFAULT_SIGMA_PRIOR",
    "DEFAULTS",
    "SAMPLERS",
]
