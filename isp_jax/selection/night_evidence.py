"""The evidence of a hierarchical model of nights, by importance sampling.

``Z = integral p(nights | x) p(x) dx`` over the sampled parameters ``x`` (log spreads, log
noise, ...; the means and, per-night noise, the noise's location already integrated out
analytically, :mod:`isp_jax.selection.night_marginal`). It is estimated as the mean of
``p(x_i) / q(x_i)`` over draws of ``q``, the multivariate Student-t on the mode's Laplace
approximation that the sampler's independence moves use (heavier-tailed than the
posterior, so the weights are bounded). The log estimate, its standard error (delta
method) and the effective sample size ``(sum w)^2 / sum w^2`` say how far it is to be
trusted. Two models whose improper priors are the same flat measure on the same
parameter (the shared noise's ``log s``, the per-night noise's location ``lambda``) can be
compared by their evidence (:func:`isp_jax.selection.hierarchical.choose_noise`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import gammaln, logsumexp

__all__ = ["importance_log_evidence", "student_log_density", "EVIDENCE_DRAWS"]

EVIDENCE_DRAWS = 20000  # proposal draws per evidence


def student_log_density(x: np.ndarray, centre: np.ndarray, chol: np.ndarray, df: float):
    """``log t_df(x; centre, L L^T)`` of draws ``x (n, d)`` (``chol`` = L, lower)."""
    d = centre.size
    z = np.linalg.solve(chol, (x - centre).T).T
    return (gammaln(0.5 * (df + d)) - gammaln(0.5 * df) - 0.5 * d * np.log(df * np.pi)
            - np.sum(np.log(np.abs(np.diag(chol))))
            - 0.5 * (df + d) * np.log1p(np.sum(z**2, axis=1) / df))  # fmt: skip


def importance_log_evidence(
    log_density: Callable[[np.ndarray], np.ndarray],
    centre: np.ndarray,
    chol: np.ndarray,
    df: float,
    *,
    draws: int = EVIDENCE_DRAWS,
    seed: int = 0,
) -> dict:
    """``log Z`` of the normalised log density ``log_density (n, d) -> (n,)`` (``-inf``
    outside its support) by importance sampling from the Student-t ``(centre, chol, df)``.
    Returns ``{"log_evidence", "se", "ess", "draws"}``."""
    rng = np.random.default_rng(seed)
    d = centre.size
    z = rng.standard_normal((draws, d)) / np.sqrt(rng.chisquare(df, draws) / df)[:, None]
    x = centre + z @ chol.T
    log_w = np.asarray(log_density(x), dtype=np.float64) - student_log_density(x, centre, chol, df)
    log_w = np.where(np.isfinite(log_w), log_w, -np.inf)
    log_z = float(logsumexp(log_w) - np.log(draws))
    w = np.exp(log_w - np.max(log_w))
    ess = float(np.sum(w) ** 2 / np.sum(w**2))
    # delta method: Var(log mean w) = Var(w) / (n mean(w)^2)
    se = float(np.std(w) / (np.sqrt(draws) * np.mean(w)))
    return {"log_evidence": log_z, "se": se, "ess": ess, "draws": int(draws)}
