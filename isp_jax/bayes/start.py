"""Where the walkers start: the least-squares solution and its covariance, or the user's.

The walkers are drawn from ``N(center, C)`` with ``C`` the fit's covariance
(or, when that is missing or not positive definite, the Gauss-Newton
posterior covariance ``(JᵀJ + P)⁻¹`` with ``J`` the Jacobian of the whitened
residuals and ``P`` the prior precision): a start that already has the
posterior's scale and orientation shortens the burn-in. The Laplace standard
errors reported beside the posterior are the fit's uncertainty rule
(:func:`isp_jax.information.covariance.predicted_covariance`: same Jacobian, same
rank rule) for the posterior's noise model, so ``fit`` and ``sample`` agree on
which terms the grid identifies. A center outside the
prior support is an :class:`~isp_jax.errors.InputError`, never a stuck chain.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from isp_jax.bayes.logpost import LogPosterior, channel_index
from isp_jax.bayes.priors import Normal, Uniform
from isp_jax.errors import InputError
from isp_jax.fitting.single import fit
from isp_jax.information.covariance import predicted_covariance
from isp_jax.information.jacobian import jacobian
from isp_jax.problem import Problem
from isp_jax.runtime.compile_options import small_program_jit

__all__ = ["Start", "initial_walkers", "gauss_newton_information"]


@dataclass(frozen=True)
class Start:
    """The walkers' initial positions and where they came from."""

    walkers: np.ndarray  # (n_walkers, ndim)
    center: np.ndarray  # (ndim,)
    covariance: np.ndarray  # (ndim, ndim) used for the ball
    laplace_stderr: np.ndarray  # (ndim,) least-squares stderr (inf where not identified)
    laplace_covariance: np.ndarray | None  # (ndim, ndim), None where not identified
    source: str


def gauss_newton_information(problem: Problem, theta, sigma=None) -> np.ndarray:
    """``JᵀJ`` of the whitened residuals at ``theta`` (``= Jᵀ W J`` of the raw ones,
    ``W = mask / σ²``): the least-squares information (``σ`` per residual: the
    data's, or the sampled noise level)."""
    jac = jacobian(problem, theta, sigma=sigma)
    return jac.T @ jac


def _prior_precision(logpost: LogPosterior) -> np.ndarray:
    prec = []
    for p in logpost.priors[: logpost.n_terms]:
        if isinstance(p, Normal):
            prec.append(1.0 / p.sd**2)
        elif isinstance(p, Uniform):
            prec.append(12.0 / (p.upper - p.lower) ** 2)
        else:
            prec.append(0.0)
    return np.diag(prec)


def _is_positive_definite(c) -> bool:
    c = np.asarray(c, dtype=np.float64)
    if not np.all(np.isfinite(c)):
        return False
    try:
        np.linalg.cholesky(0.5 * (c + c.T))
    except np.linalg.LinAlgError:
        return False
    return True


def _center_from(start, problem: Problem):
    """(terms center, covariance or None, walkers or None, source)."""
    names = list(problem.names)
    if start is None:
        start = _least_squares(problem)
        if start is None:
            return np.asarray(problem.theta0, dtype=np.float64), None, None, "problem.theta0"
    if hasattr(start, "value") and hasattr(start, "names"):
        order = _order(list(start.names), names, "start (FitResult)")
        value = np.asarray(start.value, dtype=np.float64)[order]
        cov = getattr(start, "covariance", None)
        cov = None if cov is None else np.asarray(cov, dtype=np.float64)[np.ix_(order, order)]
        return value, cov, None, "least-squares fit"
    if isinstance(start, Mapping):
        missing = [n for n in names if n not in start]
        if missing or set(start) - set(names):
            raise InputError(
                f"start: give a value for each free term {names}; missing {missing}, "
                f"unknown {sorted(set(start) - set(names))}"
            )
        return np.array([float(start[n]) for n in names]), None, None, "user start"
    arr = np.asarray(start, dtype=np.float64)
    if arr.ndim == 2:
        return None, None, arr, "user walkers"
    if arr.shape != (len(names),):
        raise InputError(f"start: expected {len(names)} values (one per term), got {arr.shape}")
    return arr, None, None, "user start"


def _least_squares(problem: Problem):
    """The least-squares fit of ``problem`` (``None`` if it gave no finite solution)."""
    result = fit(problem)
    return result if np.all(np.isfinite(result.value)) else None


def _order(given: list[str], wanted: list[str], what: str) -> list[int]:
    if sorted(given) != sorted(wanted):
        raise InputError(f"{what}: its terms {given} are not the problem's free terms {wanted}")
    return [given.index(n) for n in wanted]


def _noise_center(problem: Problem, theta: np.ndarray, n_channels: int):
    """Per-channel RMS of the residuals at ``theta`` and its sd ``rms / sqrt(2 n)``."""
    _, idx = channel_index(problem)
    r = np.asarray(small_program_jit(problem.residuals)(jnp.asarray(theta)), dtype=np.float64)
    m = np.asarray(problem.mask, dtype=np.float64)
    n = np.array([m[idx == c].sum() for c in range(n_channels)])
    rms = np.sqrt(
        np.array([np.sum(m[idx == c] * r[idx == c] ** 2) for c in range(n_channels)])
        / np.maximum(n, 1.0)
    )
    rms = np.maximum(rms, 1e-6)
    return rms, rms / np.sqrt(2.0 * np.maximum(n, 1.0))


def _check_support(logpost: LogPosterior, center: np.ndarray, source: str) -> None:
    outside = ~((center >= logpost.lower) & (center <= logpost.upper))
    for i in np.flatnonzero(outside):
        p = logpost.priors[i]
        raise InputError(
            f"start ({source}): {logpost.names[i]} = {center[i]:.6g} {logpost.units[i]} is "
            f"outside the prior support [{p.lower:g}, {p.upper:g}] ({p.describe()}); "
            "widen that term's prior (priors={name: ...} or --prior NAME=...) or start elsewhere"
        )
    if not np.isfinite(float(logpost.log_prob(jnp.asarray(center)))):
        raise InputError(f"start ({source}): the log-posterior is not finite at the start point")


def _ball(center, cov, n_walkers, rng, logpost) -> np.ndarray:
    """Draws from ``N(center, cov)``; any outside the support is pulled toward the center."""
    chol = np.linalg.cholesky(0.5 * (cov + cov.T))
    walkers = center + rng.standard_normal((n_walkers, len(center))) @ chol.T
    for _ in range(60):
        bad = ~(logpost.inside(walkers) & np.isfinite(logpost.batch(walkers)))
        if not bad.any():
            return walkers
        walkers[bad] = center + 0.5 * (walkers[bad] - center)
    raise InputError("start: could not place the walkers inside the prior support")


def initial_walkers(
    logpost: LogPosterior, problem: Problem, start, n_walkers: int, rng: np.random.Generator
) -> Start:
    """Initial walker positions for ``start`` (FitResult, mapping, array, walkers or None)."""
    terms, cov, walkers, source = _center_from(start, problem)
    if walkers is not None:
        if walkers.shape != (n_walkers, logpost.ndim):
            raise InputError(
                f"start: walkers must have shape ({n_walkers}, {logpost.ndim}), got {walkers.shape}"
            )
        for w in walkers:
            _check_support(logpost, w, source)
        terms = np.median(walkers[:, : logpost.n_terms], axis=0)
    n_noise = logpost.ndim - logpost.n_terms
    sigma = None
    if n_noise:
        rms, rms_sd = _noise_center(problem, terms, n_noise)
        sigma = rms[channel_index(problem)[1]]
    # Laplace errors: the fit's rule with the posterior's noise model (known or sampled sigma)
    laplace = predicted_covariance(problem, terms, sigma=sigma)
    stderr, lap_cov = laplace.stderr_or_inf, laplace.covariance
    if cov is None or not _is_positive_definite(cov):
        info = gauss_newton_information(problem, terms, sigma)
        cov = np.linalg.inv(info + _prior_precision(logpost))
    center = terms
    if n_noise:
        center = np.concatenate([terms, rms])
        zeros = np.zeros((len(terms), n_noise))
        cov = np.block([[cov, zeros], [zeros.T, np.diag(rms_sd**2)]])
        stderr = np.concatenate([stderr, rms_sd])
        if lap_cov is not None:
            lap_cov = np.block([[lap_cov, zeros], [zeros.T, np.diag(rms_sd**2)]])
    if walkers is None:
        _check_support(logpost, center, source)
        walkers = _ball(center, cov, n_walkers, rng, logpost)
    return Start(walkers, center, cov, np.asarray(stderr, dtype=np.float64), lap_cov, source)
