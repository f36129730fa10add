"""How far a carried model's terms drifted since its night (not the drift terms of
:mod:`isp_jax.models.tpoint.drift`, within a night): the prior scale ``k``.

A refresh (:mod:`isp_jax.pointing.refresh`) shrinks the carried terms toward their values
with the model's covariance ``C`` as prior. ``C`` is the first night's in-sample
uncertainty; between nights the terms drift by more (on the AuxTel and MMT pairs, ``k``
of 6 to 5284: ``experiments/sky_model_carry_table.py``). The drift refresh scales the prior
to ``k C`` with ``k`` and the stars' noise ``s`` estimated on the new night's stars by
maximum marginal likelihood: everything is linear, so with the refitted terms flat
(projected out) and the constrained ones integrated over their prior, the stars'
residuals at the carried values are Gaussian,

    z = Q^T (y - X_c mu) ~ N(0, s^2 I + k B B^T),   B = Q^T X_c L,  C = L L^T,

``Q`` an orthonormal basis of what the refitted columns leave. With ``B = U S V^T`` the
density needs only the projections ``U^T z`` and the rest of ``|z|^2``. ``k`` is searched in
:data:`K_BOUNDS` (a profile over ``k``, ``s`` maximised at each); its interval is where the
profile log likelihood is within ``chi2_1(0.68) / 2`` of its maximum (cut at the bounds).

Maximising over ``k`` overfits a few stars: ten numbers cannot tell ``k = 1`` from ``k = 100``,
and the maximum lands anywhere in between. The integrated refresh (``fit --from``'s
default, :func:`drift_posterior`) averages over ``k`` and ``s`` instead, with proper priors
chosen before any held-out score was looked at:

- the drift ``d = k - 1`` log-uniform on :data:`D_BOUNDS` (``k >= 1``: the terms moved by at
  least the carried estimate's own error; seven decades of drift equally likely, from none
  to far more than the pairs here showed);
- ``log s`` normal about the carried model's noise with :data:`NOISE_WIDTH` (a night's
  noise within a factor 2 of the model's, 1 SD; the AuxTel nights' run from 2.3" to 17"),
  or, where the model records no noise, log-uniform from 1 % to 3 times the residuals' RMS.

The posterior of ``(log d, log s)`` is evaluated on a grid (trapezoid rule, which for a
smooth peaked density is accurate far below the grid step). With few stars the Occam
factor (the determinant of ``s^2 I + k B B^T``) keeps ``k`` where the prior and the stars
agree; with many it follows the likelihood. The refresh then uses ``k`` and ``s`` at their
posterior means in log (the Bayes estimates of scales), one Gaussian prior ``N(mu, k C)``
as the other refreshes: a plug-in of the averaged model, not the scale mixture itself.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, minimize_scalar
from scipy.stats import chi2

from isp_jax.errors import InputError

__all__ = [
    "D_BOUNDS",
    "K_BOUNDS",
    "LEVEL",
    "NOISE_WIDTH",
    "drift_likelihood",
    "drift_posterior",
    "log_marginal",
]

#: the range searched for the prior scale k (k = 1: the carried covariance as it is)
K_BOUNDS = (1e-2, 1e5)
#: the coverage of k's profile-likelihood interval
LEVEL = 0.68
#: the integrated refresh's prior on the drift d = k - 1: log-uniform on this range
D_BOUNDS = (1e-2, 1e5)
#: the integrated refresh's prior on log s: SD (natural log) about the model's noise
NOISE_WIDTH = float(np.log(2.0))
#: grid points in log d and in log s^2
_GRID_D, _GRID_S = 141, 401


def _system(matrix, target, mean, cov, keep=None, n_free=2, least=3):
    """``(U^T z, rest of |z|^2, S^2, dim z)`` of the module docstring's marginal."""
    rows = np.ones(np.asarray(target).size, bool) if keep is None else np.asarray(keep, bool)
    a = np.asarray(matrix, np.float64)[rows]
    y = np.asarray(target, np.float64)[rows] - a[:, n_free:] @ np.asarray(mean, np.float64)
    if n_free:
        u, sv = np.linalg.svd(a[:, :n_free], full_matrices=True)[:2]
        rank = int(np.sum(sv > sv.max() * 1e-10 * max(a.shape))) if sv.size else 0
        q = u[:, rank:]
    else:
        q = np.eye(y.size)
    z = q.T @ y
    try:
        lower = np.linalg.cholesky(np.asarray(cov, np.float64))
    except np.linalg.LinAlgError:
        raise InputError("the model's covariance is not positive definite") from None
    u, sv = np.linalg.svd(q.T @ a[:, n_free:] @ lower, full_matrices=False)[:2]
    proj = u.T @ z
    if z.size < least:  # two variances (k, s) from fewer than three numbers: nothing to tell
        raise InputError(
            f"{z.size} residual(s) left after the refitted terms: too few stars to measure "
            "how far the model's terms drifted (--refit-prior drift); observe more stars"
        )
    return proj, max(float(z @ z - proj @ proj), 0.0), sv**2, z.size


def _minus(log_s2, k, proj, rest, sv2, dim):
    """Minus the log density of ``z`` at ``s^2 = exp(log_s2)`` and ``k``."""
    s2 = np.exp(log_s2)
    v = s2 + k * sv2
    return 0.5 * (dim * np.log(2 * np.pi) + np.sum(np.log(v)) + (dim - sv2.size) * np.log(s2)
                  + np.sum(proj**2 / v) + rest / s2)  # fmt: skip


def log_marginal(matrix, target, mean, cov, k, s, keep=None, n_free=2) -> float:
    """The log density of the projected residuals ``z`` (module docstring) at ``k`` and
    ``s`` (arcsec): the first ``n_free`` columns of ``matrix`` flat, the rest with prior
    ``N(mean, k cov)``; ``keep`` the rows used."""
    system = _system(matrix, target, mean, cov, keep, n_free)
    return -float(_minus(2 * np.log(s), k, *system))


def drift_likelihood(matrix, target, mean, cov, keep=None, n_free=2, s=None) -> dict:
    """``k`` and ``s`` by maximum marginal likelihood (module docstring): ``{"k", "s",
    "log_likelihood", "k_interval", "level", "k_bounds", "at_bound"}``.

    ``matrix``: the stars' design (arcsec of residual per arcsec of term), refitted
    columns first (``n_free``) then the constrained ones; ``target``: the residuals at
    zero terms; ``mean`` and ``cov``: the carried values and covariance of the
    constrained terms; ``keep``: the rows used (e.g. a fold's); ``s``: the stars' noise
    given (arcsec), ``k`` alone estimated."""
    proj, rest, sv2, dim = _system(matrix, target, mean, cov, keep, n_free)
    total = float(proj @ proj + rest) / dim
    s2_bounds = (np.log(max(total, 1e-30) * 1e-10), np.log(max(total, 1e-30) * 10.0))

    def profile(log_k):  # minus the log likelihood, s maximised at this k
        k = np.exp(log_k)
        if s is not None:
            return float(_minus(2 * np.log(s), k, proj, rest, sv2, dim)), 2 * np.log(s)
        found = minimize_scalar(
            _minus,
            bounds=s2_bounds,
            method="bounded",
            args=(k, proj, rest, sv2, dim),
            options={"xatol": 1e-8},
        )
        return float(found.fun), float(found.x)

    lo, hi = np.log(K_BOUNDS[0]), np.log(K_BOUNDS[1])
    grid = np.linspace(lo, hi, 43)
    values = [profile(g)[0] for g in grid]
    i = int(np.argmin(values))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    best = minimize_scalar(
        lambda g: profile(g)[0], bounds=(a, b), method="bounded", options={"xatol": 1e-6}
    )
    log_k = float(best.x) if best.fun <= values[i] else float(grid[i])
    fun, log_s2 = profile(log_k)
    drop = chi2.ppf(LEVEL, 1) / 2

    def excess(g):
        return profile(g)[0] - fun - drop

    ends = []
    for end, bound in zip((lo, hi), K_BOUNDS, strict=True):
        if excess(end) < 0 or end == log_k:  # the profile stays high to the bound: cut there
            ends.append(float(bound))
        else:
            ends.append(float(np.exp(brentq(excess, *sorted((log_k, end)), xtol=1e-6))))
    k = float(np.clip(np.exp(log_k), *K_BOUNDS))
    at_bound = bool(np.isclose(log_k, lo, atol=1e-3) or np.isclose(log_k, hi, atol=1e-3))
    return {"k": k, "s": float(np.exp(0.5 * log_s2)), "log_likelihood": -fun,
            "k_interval": ends, "level": LEVEL, "k_bounds": list(K_BOUNDS),
            "at_bound": at_bound}  # fmt: skip


def _trapezoid(n: int) -> np.ndarray:
    w = np.ones(n)
    w[[0, -1]] = 0.5
    return w


def _central(x, weights, level):
    """The central ``level`` interval of ``x`` (a grid) under ``weights`` (summing to 1)."""
    cdf = np.cumsum(weights) - 0.5 * weights
    return [float(np.interp((1 - level) / 2, cdf, x)), float(np.interp((1 + level) / 2, cdf, x))]


def drift_posterior(matrix, target, mean, cov, keep=None, n_free=2, noise=None, grid=False) -> dict:
    """``k`` and ``s`` of the integrated refresh (module docstring): their posterior means in
    log and 68 % central intervals, ``{"k", "k_interval", "s", "s_interval", "level",
    "log_evidence", "prior"}``; arguments as :func:`drift_likelihood`'s, ``noise`` the
    carried model's noise (arcsec; None: not recorded). ``log_evidence`` is the log
    density of the projected residuals with ``d`` and ``s`` integrated over their priors;
    ``grid``: also the quadrature's ``"grid"`` (``k`` and ``s`` of its rows and columns and
    the posterior ``weights``, summing to 1), to average over it."""
    # proper priors: any number of residuals will do (none: the posterior is the prior)
    proj, rest, sv2, dim = _system(matrix, target, mean, cov, keep, n_free, least=0)
    total = max(float(proj @ proj + rest) / dim, 1e-30) if dim else 1.0
    log_d = np.linspace(np.log(D_BOUNDS[0]), np.log(D_BOUNDS[1]), _GRID_D)
    k = 1.0 + np.exp(log_d)
    if noise is not None:  # u = log s^2 ~ N(2 log noise, (2 NOISE_WIDTH)^2), +- 7 SD
        centre, width = 2 * np.log(float(noise)), 2 * NOISE_WIDTH
        lo, hi = centre - 7 * width, centre + 7 * width

        def log_prior_u(u):
            return -0.5 * ((u - centre) / width) ** 2 - np.log(width * np.sqrt(2 * np.pi))

        prior = {"d": "log-uniform", "d_bounds": list(D_BOUNDS), "s": "lognormal",
                 "s_median_arcsec": float(noise), "s_log_sd": NOISE_WIDTH}  # fmt: skip
    else:  # log-uniform on [1 %, 3x] of the residuals' RMS
        lo, hi = np.log(total * 1e-4), np.log(total * 9.0)

        def log_prior_u(u):
            return np.full_like(u, -np.log(hi - lo))

        prior = {
            "d": "log-uniform",
            "d_bounds": list(D_BOUNDS),
            "s": "log-uniform",
            "s_bounds_arcsec": [float(np.sqrt(total) * 1e-2), float(np.sqrt(total) * 3)],
        }
    u = np.linspace(lo, hi, _GRID_S)
    s2 = np.exp(u)[None, :, None]
    v = s2 + k[:, None, None] * sv2[None, None, :]
    log_density = -0.5 * (dim * np.log(2 * np.pi) + np.sum(np.log(v), axis=-1)
                          + (dim - sv2.size) * u[None, :] + np.sum(proj**2 / v, axis=-1)
                          + rest / np.exp(u)[None, :])  # fmt: skip
    log_joint = log_density + log_prior_u(u)[None, :] - np.log(log_d[-1] - log_d[0])
    step = (log_d[1] - log_d[0]) * (u[1] - u[0])
    top = float(log_joint.max())
    mass = np.exp(log_joint - top) * np.outer(_trapezoid(log_d.size), _trapezoid(u.size))
    total_mass = float(mass.sum())
    w_d, w_u = mass.sum(axis=1) / total_mass, mass.sum(axis=0) / total_mass
    log_k = np.log(k)
    out = {"k": float(np.exp(w_d @ log_k)), "k_interval": [float(np.exp(x)) for x in
                                                           _central(log_k, w_d, LEVEL)],
           "s": float(np.exp(0.5 * (w_u @ u))),
           "s_interval": [float(np.exp(0.5 * x)) for x in _central(u, w_u, LEVEL)],
           "level": LEVEL, "log_evidence": top + float(np.log(total_mass * step)),
           "prior": prior}  # fmt: skip
    if grid:
        out["grid"] = {"k": k, "s": np.exp(0.5 * u), "weights": mass / total_mass}
    return out
