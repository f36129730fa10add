"""The Gaussian algebra of nights whose terms are drawn from a population.

Night n: ``y_n = X_n theta_n + e_n`` (:func:`isp_jax.selection.selection.design`, arcsec),
``theta_n ~ N(mu, T)``, ``T = diag(tau^2)``, ``e_n ~ N(0, s_n^2 I)``. Integrating
``theta_n`` out gives ``y_n ~ N(X_n mu, S_n)``, ``S_n = X_n T X_n^T + s_n^2 I``. In
information form (Woodbury, ``Lambda_n = X_n^T X_n / s_n^2 + T^-1``) with ``D = diag(tau)``,
``r = y_n - X_n mu``, ``A = I + D G D / s^2`` (``G = X_n^T X_n``, so ``det Lambda_n det T =
det A``):

    log p(y_n) = -1/2 [ r^T r / s^2 - c^T A^-1 c + log det A + M_n log s^2 + M_n log 2 pi ],
    c = D X_n^T r / s^2,

with ``M_n`` the night's residuals (:func:`night_log_marginal`). It needs only ``G``,
``X^T y``, ``y^T y`` and ``M`` (:func:`night_statistics`), computed from the nights padded to
the largest star count with a mask (padded rows are zeros and add nothing), and is
evaluated for all nights at once (``vmap``, :func:`log_marginal`), in float64, stable when
a spread ``tau_j`` tends to 0 (no ``T^-1``). A night's terms given one draw (:func:`night_terms`):
``theta_n | y_n ~ N(mu + D A^-1 c, D A^-1 D)``.

Given ``tau`` and ``s``, ``mu`` (prior ``N(0, M^2 I)``, ``M`` = :data:`MU_SCALE`) is Gaussian
too: with ``P_n = X_n^T S_n^-1 X_n``, ``h_n = X_n^T S_n^-1 y_n`` (Woodbury again),
``mu | tau, s ~ N(Q^-1 h, Q^-1)``, ``Q = sum_n P_n + I / M^2``, ``h = sum_n h_n``
(:func:`mean_posterior`), and integrating it out (:func:`collapsed_log_marginal`) gives
``sum_n log N(y_n; 0, S_n) + h^T Q^-1 h / 2 - log det Q / 2 - p log M``. Both take the
spreads as one ``tau (p,)`` for all nights or one per night ``(N, p)`` (a Student-t
population given its per-night scales ``w_n``: ``tau / sqrt(w_n)``).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["pad_nights", "night_statistics", "night_log_marginal", "log_marginal",
           "night_terms", "mean_posterior", "collapsed_log_marginal", "MU_SCALE"]  # fmt: skip

MU_SCALE = 3600.0  # arcsec: sd of the population means' normal prior
LOG_2PI = float(np.log(2.0 * np.pi))


def pad_nights(designs: Sequence[tuple[np.ndarray, np.ndarray]]):
    """``[(X_n, y_n), ...]`` -> ``X (N, M, p)``, ``y (N, M)``, ``mask (N, M)`` zero-padded to
    the largest night ``M``."""
    rows = max(x.shape[0] for x, _ in designs)
    p = designs[0][0].shape[1]
    x = np.zeros((len(designs), rows, p))
    y = np.zeros((len(designs), rows))
    mask = np.zeros((len(designs), rows))
    for n, (xn, yn) in enumerate(designs):
        x[n, : xn.shape[0]], y[n, : yn.size], mask[n, : yn.size] = xn, yn, 1.0
    return x, y, mask


def night_statistics(x, y, mask) -> dict:
    """The sufficient statistics of padded nights: ``gram (N, p, p)``, ``xty (N, p)``,
    ``yty (N,)``, ``rows (N,)`` (the residuals counted by ``mask``)."""
    x = jnp.asarray(x) * jnp.asarray(mask)[..., None]
    y = jnp.asarray(y) * jnp.asarray(mask)
    return {
        "gram": jnp.einsum("nmi,nmj->nij", x, x),
        "xty": jnp.einsum("nmi,nm->ni", x, y),
        "yty": jnp.einsum("nm,nm->n", y, y),
        "rows": jnp.sum(jnp.asarray(mask), axis=1),
    }


def _posterior_factor(tau, s, gram, xty_r):
    """Cholesky of ``A = I + D G D / s^2`` and ``c = D X^T r / s^2`` (module docstring)."""
    a = jnp.eye(tau.size) + tau[:, None] * gram * tau[None, :] / s**2
    return jnp.linalg.cholesky(a), tau * xty_r / s**2


def night_log_marginal(mu, tau, s, gram, xty, yty, rows):
    """``log N(y; X mu, X T X^T + s^2 I)`` of one night from its statistics (module
    docstring)."""
    xty_r = xty - gram @ mu
    rtr = yty - 2.0 * mu @ xty + mu @ gram @ mu
    chol, c = _posterior_factor(tau, s, gram, xty_r)
    w = jax.scipy.linalg.solve_triangular(chol, c, lower=True)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(chol))) + rows * jnp.log(s**2)
    return -0.5 * (rtr / s**2 - w @ w + logdet + rows * LOG_2PI)


def log_marginal(mu, tau, s, stats: dict):
    """The nights' summed marginal log-likelihood; ``s`` one per night ``(N,)``."""
    each = jax.vmap(night_log_marginal, in_axes=(None, None, 0, 0, 0, 0, 0))
    return jnp.sum(each(mu, tau, s, stats["gram"], stats["xty"], stats["yty"], stats["rows"]))


def night_terms(mu, tau, s, gram, xty):
    """Mean and covariance of a night's terms given its statistics and one draw."""
    chol, c = _posterior_factor(tau, s, gram, xty - gram @ mu)
    inv = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(tau.size))
    cov = tau[:, None] * inv * tau[None, :]
    return mu + tau * (inv @ c), cov


def _night_mean_terms(tau, s, gram, xty, yty, rows):
    """One night's ``log N(y; 0, S)`` and its information on ``mu``: ``X^T S^-1 X``,
    ``X^T S^-1 y`` (Woodbury, one Cholesky factor of ``A``)."""
    chol, c = _posterior_factor(tau, s, gram, xty)
    dg = tau[:, None] * gram  # D G
    solved = jax.scipy.linalg.cho_solve((chol, True), jnp.concatenate([dg, c[:, None]], 1))
    precision = (gram - dg.T @ solved[:, :-1] / s**2) / s**2
    information = xty / s**2 - dg.T @ solved[:, -1] / s**2
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(chol))) + rows * jnp.log(s**2)
    at_zero = -0.5 * (yty / s**2 - c @ solved[:, -1] + logdet + rows * LOG_2PI)
    return at_zero, precision, information


def _mean_terms(tau, s, stats):
    each = jax.vmap(_night_mean_terms, in_axes=(0 if tau.ndim == 2 else None, 0, 0, 0, 0, 0))
    at_zero, prec, info = each(tau, s, stats["gram"], stats["xty"], stats["yty"], stats["rows"])
    q = jnp.sum(prec, axis=0) + jnp.eye(tau.shape[-1]) / MU_SCALE**2
    return jnp.sum(at_zero), jnp.linalg.cholesky(q), jnp.sum(info, axis=0)


def mean_posterior(tau, s, stats: dict):
    """``mu | tau, s, nights ~ N(Q^-1 h, Q^-1)``, ``Q = sum_n X_n^T S_n^-1 X_n + I / M^2``,
    ``h = sum_n X_n^T S_n^-1 y_n`` (``M`` = :data:`MU_SCALE`): ``(Q^-1 h, Q^-1)``."""
    _, chol, h = _mean_terms(tau, s, stats)
    cov = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(tau.shape[-1]))
    return cov @ h, cov


def collapsed_log_marginal(tau, s, stats: dict):
    """``log p(nights | tau, s)`` with ``mu ~ N(0, M^2 I)`` integrated out as well:
    ``sum_n log N(y_n; 0, S_n) + h^T Q^-1 h / 2 - log det Q / 2 - p log M``."""
    at_zero, chol, h = _mean_terms(tau, s, stats)
    w = jax.scipy.linalg.solve_triangular(chol, h, lower=True)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(chol)))
    return at_zero + 0.5 * w @ w - 0.5 * logdet - tau.shape[-1] * jnp.log(MU_SCALE)
