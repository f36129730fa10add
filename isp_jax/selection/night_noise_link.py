"""The refresh stars' noise and their night's: a link learned from the training nights.

A night's first K stars lie close together, so the terms fitted on them alone take up
part of the misfit that varies over the sky, and their scatter about their own fit is not
their night's noise (:mod:`isp_jax.selection.hierarchical`, **A refreshed night's
noise**). The link (chosen before any held-out score was looked at):

- ``u = log`` of the first K stars' scatter about their own least-squares fit of the
  terms, ``RSS_K / nu_K`` (``nu_K = 2K - rank``, :func:`start_scatter`);
- ``RSS_K / s^2 = exp(2 delta) chi2_nu_K``, ``s`` the night's noise: ``log s_refresh =
  log s + delta``, ``delta ~ N(m, t^2)`` per night;
- ``m ~ N(0, 1)`` and ``t ~ half-Cauchy(0, 1)`` (proper, so that with few nights ``t``
  stays wide and the refresh stars say little of the night's noise: the behaviour without
  the link), on a grid (``m`` in steps of 0.1 over +-5, ``log t`` over 0.02-10);
- on a training night ``s`` is told by its later stars' own fit (``RSS_L / nu_L``,
  independent of the first stars'): the ratio of the two mean squares is ``exp(2 delta)``
  times an ``F(nu_K, nu_L)`` variable, ``delta`` integrated out numerically
  (:func:`link_posterior`);
- on the refreshed night, per posterior draw of the noise population ``(lambda, omega)``
  and of ``(m, t)``, its noise is drawn from ``log s ~ N(lambda, omega^2)`` conditioned on
  its refresh stars' ``u`` (:func:`rest_log_noise`).

``u`` stands for the refresh stars' noise parameter: with the index terms' wide spreads
the K stars' terms are nearly free, and their own-fit scatter is what tells that noise.
Nights with no degree of freedom on either side (``nu < 1``) do not count; a refreshed
night without one is not updated (its noise the population's draw).
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln, logsumexp

__all__ = ["start_scatter", "link_posterior", "link_draws", "rest_log_noise",
           "log_ratio_density", "log_chi_density"]  # fmt: skip

M_PRIOR_SD = 1.0  # sd of m's normal prior (log arcsec)
T_PRIOR_SCALE = 1.0  # scale of t's half-Cauchy prior (log arcsec)
M_GRID = np.linspace(-5.0, 5.0, 101)
LOG_T_GRID = np.linspace(np.log(0.02), np.log(10.0), 61)
#: the grid over the log-chi (and log-F) variable the densities are integrated over
_ETA = np.arange(-10.0, 4.0, 0.01)


def start_scatter(x: np.ndarray, y: np.ndarray, first: int) -> dict:
    """A night's first ``first`` stars' and its later stars' own least-squares mean
    squares (``x`` rows all azimuths, then elevations): ``{"ms_first", "nu_first",
    "ms_rest", "nu_rest"}`` (a mean square ``nan`` where its ``nu`` is below one)."""
    n = x.shape[0] // 2
    k = min(first, n)
    head = np.zeros(2 * n, bool)
    head[:k], head[n : n + k] = True, True
    out = {}
    for name, rows in (("first", head), ("rest", ~head)):
        xr, yr = x[rows], y[rows]
        nu = int(yr.size - (np.linalg.matrix_rank(xr) if yr.size else 0))
        ms = np.nan
        if nu >= 1:
            theta, *_ = np.linalg.lstsq(xr, yr, rcond=None)
            ms = float(np.sum((yr - xr @ theta) ** 2) / nu)
        out[f"ms_{name}"], out[f"nu_{name}"] = ms, nu
    return out


def log_chi_density(eta: np.ndarray, nu: float) -> np.ndarray:
    """Log density of ``eta = log(chi2_nu / nu) / 2``."""
    w = nu * np.exp(2.0 * eta)
    a = 0.5 * nu
    return a * np.log(0.5 * w) - 0.5 * w - gammaln(a) + np.log(2.0)


def log_ratio_density(eta: np.ndarray, nu1: float, nu2: float) -> np.ndarray:
    """Log density of ``eta = log F(nu1, nu2) / 2``."""
    a, b = 0.5 * nu1, 0.5 * nu2
    r = 2.0 * eta + np.log(nu1 / nu2)  # log(nu1 F / nu2)
    return (a * r - (a + b) * np.logaddexp(0.0, r) - gammaln(a) - gammaln(b)
            + gammaln(a + b) + np.log(2.0))  # fmt: skip


def _log_convolved(v: float, t: np.ndarray, log_eta: np.ndarray) -> np.ndarray:
    """``log integral N(v - eta; m, t^2) p(eta) d eta`` on the grid :data:`M_GRID` x ``t``,
    ``log_eta`` the log density of ``eta`` on :data:`_ETA` (``-inf`` where the integral
    underflows). ``m``'s step is a whole number ``r`` of ``eta``'s, so ``v - m_i - eta_j``
    depends on ``r i + j`` only: the Gaussian is evaluated once per ``t`` on those values and
    each ``m`` reads its window of them."""
    h = _ETA[1] - _ETA[0]
    r = int(round((M_GRID[1] - M_GRID[0]) / h))
    if not np.isclose(r * h, M_GRID[1] - M_GRID[0]):
        raise ValueError("M_GRID's step must be a whole number of _ETA's steps")
    shift = np.max(log_eta)
    offsets = (v - M_GRID[0] - _ETA[0]) - h * np.arange(r * (M_GRID.size - 1) + _ETA.size)
    kernel = np.exp(-0.5 * (offsets[None, :] / t[:, None]) ** 2)  # (t, r i + j)
    p = np.exp(log_eta - shift)
    total = np.stack([kernel[:, r * i : r * i + _ETA.size] @ p for i in range(M_GRID.size)])
    with np.errstate(divide="ignore"):
        return np.log(total * h / (t * np.sqrt(2.0 * np.pi))) + shift


def link_posterior(nights: list[dict]) -> dict:
    """The posterior of ``(m, t)`` on the grid from the training nights'
    :func:`start_scatter` (module docstring): ``{"m", "log_t"`` (the grids), ``"log_post"``
    (normalised, ``(len(m), len(log_t))``), ``"nights"`` (those that counted)``}``."""
    m, log_t = np.meshgrid(M_GRID, LOG_T_GRID, indexing="ij")
    t = np.exp(log_t)
    # m ~ N(0, 1); t ~ half-Cauchy(0, 1), on the log t grid (Jacobian t)
    lp = -0.5 * (m / M_PRIOR_SD) ** 2 + log_t - np.log1p((t / T_PRIOR_SCALE) ** 2)
    used = 0
    for night in nights:
        if not (night["nu_first"] >= 1 and night["nu_rest"] >= 1):
            continue
        if not (night["ms_first"] > 0 and night["ms_rest"] > 0):
            continue
        v = 0.5 * np.log(night["ms_first"] / night["ms_rest"])
        log_eta = log_ratio_density(_ETA, night["nu_first"], night["nu_rest"])
        lp = lp + _log_convolved(v, t[0], log_eta)
        used += 1
    return {"m": M_GRID, "log_t": LOG_T_GRID, "log_post": lp - logsumexp(lp), "nights": used}


def link_draws(posterior: dict, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` draws of ``(m, t)`` from the grid posterior (grid points)."""
    p = np.exp(posterior["log_post"]).ravel()
    pick = np.random.default_rng(seed).choice(p.size, size=n, p=p / p.sum())
    i, j = np.unravel_index(pick, posterior["log_post"].shape)
    return np.asarray(posterior["m"])[i], np.exp(np.asarray(posterior["log_t"])[j])


def rest_log_noise(lam, omega, m, t, u: float, nu: int, seed: int) -> np.ndarray:
    """Per draw, ``log s`` of the refreshed night's noise: ``log s ~ N(lambda, omega^2)``
    given the refresh stars' ``u = log(RSS_K / nu) / 2`` with ``u = log s + delta + eta``,
    ``delta ~ N(m, t^2)``, ``eta = log(chi2_nu / nu) / 2``. The sum ``S = log s + delta ~
    N(lambda + m, omega^2 + t^2)`` is drawn on a grid of ``eta = u - S`` (its density
    explicit), then ``log s | S`` from its Gaussian conditional."""
    lam, omega, m, t = (np.asarray(a, float) for a in (lam, omega, m, t))
    rng = np.random.default_rng(seed)
    var_s = omega**2 + t**2
    if not nu >= 1 or not np.isfinite(u):  # nothing to learn: the population's draw
        return lam + omega * rng.standard_normal(lam.shape)
    log_chi, pick = log_chi_density(_ETA, nu), rng.uniform(size=lam.shape)
    k = np.empty(lam.shape, int)
    for lo in range(0, lam.size, 500):  # in blocks: draws x grid
        rows = slice(lo, lo + 500)
        log_w = log_chi - 0.5 * (u - _ETA - (lam + m)[rows, None]) ** 2 / var_s[rows, None]
        cdf = np.cumsum(np.exp(log_w - log_w.max(axis=1, keepdims=True)), axis=1)
        k[rows] = (cdf < pick[rows, None] * cdf[:, -1:]).sum(axis=1)
    total = u - _ETA[np.minimum(k, _ETA.size - 1)]
    gain = omega**2 / var_s
    mean = lam + gain * (total - lam - m)
    return mean + np.sqrt(gain * t**2) * rng.standard_normal(lam.shape)
