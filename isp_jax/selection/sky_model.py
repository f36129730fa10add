"""A regularised sky model of a pointing run (``--terms smooth``).

The model is the mount's standard terms ``X b`` (unpenalised) plus every harmonic ``Z c``
of :func:`isp_jax.selection.selection.candidate_terms` (single-factor and two-factor, up to
multiple ``order``), whose coefficients have the Gaussian prior

    c_k ~ N(0, tau^2 d_k),    d_k = (1 + nA_k)^-sA (1 + nE_k)^-sE

with ``nA_k``, ``nE_k`` the harmonic's azimuth and elevation multiples (hour angle and
declination on an equatorial mount): finer structure is expected to be weaker, with its
own decay along each axis. The stars' on-sky offsets ``y`` (the rows of
:func:`~isp_jax.selection.selection.design`; :func:`isp_jax.selection.choice.run_data`
holds a run's columns) have independent noise ``sigma`` per
coordinate, so ``y ~ N(X b, V)`` with ``V = sigma^2 I + tau^2 Z D Z^T``: a Gaussian process
over the sky whose covariance is spanned by the harmonics.

**Hyperparameters by REML** (restricted marginal likelihood; GCV can nearly interpolate a
run). With ``Q2`` an orthonormal basis of the complement of ``X``'s columns, ``Q2^T y ~
N(0, sigma^2 I + tau^2 Q2^T Z D Z^T Q2)``. For one decay pair ``(sA, sE)``, one
eigendecomposition ``Q2^T Z D Z^T Q2 = U diag(l) U^T`` gives the REML log-likelihood in
closed form for every ``lambda = tau^2 / sigma^2`` (``z = U^T Q2^T y``, ``m = N - p``)::

    v_i = sigma^2 (1 + lambda l_i)
    log L = -1/2 [m log 2pi + sum_i log v_i + sum_i z_i^2 / v_i]

and ``sigma^2`` at its maximum is ``sum_i z_i^2 / (1 + lambda l_i) / m``. The pair and
``lambda`` maximising it are taken over :data:`DECAYS` x :data:`DECAYS` and a grid of
``lambda`` refined by a bounded scalar search.

**The fit** at those hyperparameters is the penalised least-squares solution, the
posterior mean; the posterior covariance of the coefficients is ``sigma^2 (A^T A +
sigma^2 P)^-1`` (``A = [X Z]``, ``P`` the prior precision, 0 on ``b``). Its hat matrix
``H`` maps ``y`` to the fitted offsets, ``I - H = V0^-1 - V0^-1 X G X^T V0^-1`` with
``V0 = I + lambda Z D Z^T`` and ``G = (X^T V0^-1 X)^-1``; its trace is the effective
number of terms, and a star's residuals predicted by the fit without it (same
hyperparameters) are ``(I - H_ii)^-1 e_i`` (the 2x2 block form, exact for a linear smoother
from a penalised least-squares fit).

**Outliers** (:func:`fit_clipped`): on runs of at least :data:`CLIP_MIN_STARS` stars, the
star whose leave-one-out residual exceeds :func:`clip_sigma` sigma is dropped (an outlier
test at family-wise level :data:`CLIP_ALPHA` over the run's stars, Bonferroni), the
hyperparameters are estimated again, and so on, at most a tenth of the stars. Scored out
of sample (:mod:`isp_jax.selection.choice`) this is redone inside every fold, and the
dropped stars are still predicted and scored.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Hyper", "SkyFit", "harmonic_orders", "prior_variance",
           "reml_log_likelihood", "reml", "Decomposition", "decompose", "posterior",
           "coefficient_covariance", "fit_clipped",
           "predict", "DECAYS", "CLIP_ALPHA", "clip_sigma", "CLIP_MIN_STARS", "StructureTest",
           "structure_test", "TEST_DRAWS", "likelihood_ratio", "null_ratios"]  # fmt: skip

#: the decay exponents searched for each axis (module docstring)
DECAYS = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
#: the grid of ``lambda = tau^2 / sigma^2`` searched before refining
_LOG_LAMBDA = np.linspace(np.log(1e-6), np.log(1e6), 97)
#: outliers: the family-wise level of the outlier test over a run's stars (:func:`clip_sigma`)
CLIP_ALPHA = 0.05
#: outliers are dropped only on runs of at least this many stars
CLIP_MIN_STARS = 30
_CLIP_FRACTION = 0.1
#: draws of the simulated null distribution of :func:`structure_test`
TEST_DRAWS = 1000
_TEST_SEED = 20260101
_FACTOR = re.compile(r"([SC])([AEZHD])([0-9]*)")


@dataclass(frozen=True)
class Hyper:
    """REML's hyperparameters: the decays, ``tau`` and ``sigma`` (arcsec), the log-likelihood."""

    decay_az: float
    decay_el: float
    tau_arcsec: float
    sigma_arcsec: float
    log_likelihood: float

    @property
    def ratio(self) -> float:
        """``lambda = tau^2 / sigma^2``."""
        return (self.tau_arcsec / self.sigma_arcsec) ** 2


def harmonic_orders(names: Sequence[str]) -> np.ndarray:
    """``(nA, nE)`` of each harmonic name: its azimuth (hour angle) and elevation
    (declination) multiples, 0 where the factor is absent."""
    out = np.zeros((len(names), 2), int)
    for k, name in enumerate(names):
        for _, coord, multiple in _FACTOR.findall(name[2:]):
            out[k, 0 if coord in "AH" else 1] = int(multiple or 1)
    return out


def prior_variance(orders: np.ndarray, decay_az: float, decay_el: float) -> np.ndarray:
    """``d_k = (1 + nA)^-sA (1 + nE)^-sE`` of each harmonic (the prior variance over tau^2)."""
    orders = np.asarray(orders, np.float64)
    return (1.0 + orders[:, 0]) ** -decay_az * (1.0 + orders[:, 1]) ** -decay_el


def _complement(x: np.ndarray) -> np.ndarray:
    """An orthonormal basis of the complement of ``x``'s columns (REML's contrasts)."""
    q = np.linalg.qr(x, mode="complete")[0]
    return q[:, x.shape[1] :]


def _profile(eigen, z2, log_lambda):
    """REML log-likelihood (module docstring) at ``sigma^2``'s maximum, for each log lambda."""
    m = z2.size
    v = 1.0 + np.exp(np.atleast_1d(log_lambda))[:, None] * eigen[None, :]
    s2 = np.sum(z2 / v, axis=1) / m
    value = -0.5 * (m * np.log(2 * np.pi * s2) + np.sum(np.log(v), axis=1) + m)
    return value, s2


def reml_log_likelihood(x, z, d, y, tau2: float, sigma2: float) -> float:
    """The REML log-likelihood of ``y ~ N(X b, sigma2 I + tau2 Z diag(d) Z^T)`` (module
    docstring), from the contrasts ``Q2^T y``."""
    q2 = _complement(x)
    cov = sigma2 * np.eye(q2.shape[1]) + tau2 * (q2.T @ (z * d)) @ (z.T @ q2)
    w = q2.T @ y
    sign, logdet = np.linalg.slogdet(cov)
    return float(-0.5 * (w.size * np.log(2 * np.pi) + logdet + w @ np.linalg.solve(cov, w)))


@dataclass(frozen=True)
class Decomposition:
    """What REML needs of one set of stars (:func:`decompose`): the decay pairs ``grid``,
    for each the eigenvalues ``eigens`` and eigenvectors ``u`` of ``Q2^T Z D Z^T Q2``, and
    the contrasts ``w = Q2^T y``. The likelihood ratio, the hyperparameters and the test of
    the same stars all read one."""

    grid: list
    eigens: np.ndarray
    u: np.ndarray
    w: np.ndarray

    def likelihood_ratio(self) -> float:
        """REML's likelihood ratio of these stars (:func:`likelihood_ratio`)."""
        return float(_ratio_statistics(self.grid, self.eigens, self.u, self.w[:, None])[0])


def decompose(x, z, orders, y, decays: Sequence[float] = DECAYS) -> Decomposition:
    """REML's contrasts ``w = Q2^T y`` and, for every decay pair of ``decays``, the
    eigendecomposition of ``Q2^T Z D Z^T Q2`` (which does not depend on ``y``)."""
    q2 = _complement(x)
    zq, w = q2.T @ z, q2.T @ y
    # harmonics of the same (nA, nE) share their prior variance: one Gram matrix per pair
    pairs, group = np.unique(np.asarray(orders), axis=0, return_inverse=True)
    members = [np.flatnonzero(group.ravel() == g) for g in range(len(pairs))]
    gram = np.stack([zq[:, m] @ zq[:, m].T for m in members])
    # every decay pair at once: one product builds the 64 covariances, one batched eigh
    # factors them (the same per-matrix LAPACK call as a loop, without its overhead)
    grid = [(a, e) for a in decays for e in decays]
    d = np.stack([prior_variance(pairs, a, e) for a, e in grid])
    eigens, u = np.linalg.eigh((d @ gram.reshape(len(pairs), -1)).reshape(-1, *gram.shape[1:]))
    return Decomposition(grid, np.maximum(eigens, 0.0), u, w)


def reml(x, z, orders, y, decays: Sequence[float] = DECAYS, *,
         decomposition: Decomposition | None = None) -> Hyper:  # fmt: skip
    """The hyperparameters maximising the REML log-likelihood (module docstring);
    ``decomposition``: :func:`decompose` of the same arguments, when already made."""
    from scipy.optimize import minimize_scalar

    found = decomposition or decompose(x, z, orders, y, decays)
    grid, eigens, u, w = found.grid, found.eigens, found.u, found.w
    z2s = np.einsum("gij,i->gj", u, w) ** 2
    values = np.stack([_profile(e, z, _LOG_LAMBDA)[0] for e, z in zip(eigens, z2s, strict=True)])
    g, k = np.unravel_index(int(np.argmax(values)), values.shape)  # first maximum, as a loop
    best = (values[g, k], *grid[g], int(k), eigens[g], z2s[g])
    _, decay_az, decay_el, k, eigen, z2 = best
    lo, hi = _LOG_LAMBDA[max(k - 1, 0)], _LOG_LAMBDA[min(k + 1, _LOG_LAMBDA.size - 1)]
    found = minimize_scalar(lambda t: -_profile(eigen, z2, t)[0][0], bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-6})  # fmt: skip
    log_lambda = found.x if -found.fun >= best[0] else _LOG_LAMBDA[k]
    value, s2 = _profile(eigen, z2, log_lambda)
    sigma2 = float(s2[0])
    return Hyper(decay_az, decay_el, float(np.sqrt(np.exp(log_lambda) * sigma2)),
                 float(np.sqrt(sigma2)), float(value[0]))  # fmt: skip


@dataclass(frozen=True)
class StructureTest:
    """REML's test of harmonic structure beyond the standard terms (:func:`structure_test`):
    the likelihood-ratio statistic, its p-value under no structure, the simulated draws."""

    statistic: float
    p_value: float
    draws: int

    def to_json(self) -> dict:
        return {"statistic": self.statistic, "p_value": self.p_value, "draws": self.draws}


def _ratio_statistics(grid, eigens, u, w) -> np.ndarray:
    """``2 (max log L - log L(tau = 0))`` over the decay pairs and the lambda grid, for each
    column of ``w`` (contrast vectors)."""
    m = w.shape[0]
    lam = np.exp(_LOG_LAMBDA)
    best = np.full(w.shape[1], -np.inf)
    for eigen, vectors in zip(eigens, u, strict=True):
        z2 = (vectors.T @ w) ** 2
        v = 1.0 + lam[:, None] * eigen[None, :]
        value = -0.5 * (m * np.log((1.0 / v) @ z2 / m) + np.sum(np.log(v), axis=1)[:, None])
        best = np.maximum(best, value.max(axis=0))
    return 2.0 * (best + 0.5 * m * np.log(np.sum(w**2, axis=0) / m))


def likelihood_ratio(x, z, orders, y, decays: Sequence[float] = DECAYS) -> float:
    """REML's likelihood ratio ``2 (max log L - log L(tau = 0))`` of harmonic structure
    beyond the standard terms (the maximum over the decay pairs and the lambda grid)."""
    return decompose(x, z, orders, y, decays).likelihood_ratio()


def structure_test(x, z, orders, y, *, draws: int = TEST_DRAWS,
                   decays: Sequence[float] = DECAYS,
                   decomposition: Decomposition | None = None,
                   null: np.ndarray | None = None) -> StructureTest:  # fmt: skip
    """REML's likelihood-ratio test of ``tau = 0`` (no harmonic structure beyond the
    standard terms), its null distribution simulated on the run's own design (module
    docstring); ``decomposition`` as for :func:`reml`, ``null`` its :func:`null_ratios`
    when already drawn."""
    found = decomposition or decompose(x, z, orders, y, decays)
    null = null_ratios(found, draws) if null is None else null
    draws = null.size
    observed = found.likelihood_ratio()
    p_value = (1 + int(np.sum(null >= observed))) / (draws + 1)
    return StructureTest(observed, float(p_value), int(draws))


def null_ratios(decomposition: Decomposition, draws: int = TEST_DRAWS) -> np.ndarray:
    """``draws`` values of REML's likelihood ratio on the design of ``decomposition`` when
    there are no harmonics: the contrasts of white noise (the ratio depends on neither the
    noise's size nor the standard terms). The same draws on every call (a fixed seed), so
    the test and the rules built on it are repeatable."""
    d = decomposition
    rng = np.random.default_rng(_TEST_SEED)
    return _ratio_statistics(d.grid, d.eigens, d.u, rng.standard_normal((d.w.size, draws)))


@dataclass(frozen=True)
class SkyFit:
    """The posterior of a :class:`SkyDesign` at ``hyper`` (module docstring).

    Attributes:
        hyper: the hyperparameters.
        b, c: the standard terms' and the harmonics' posterior means, arcsec.
        fitted: the fitted offsets at the fitted stars; ``residuals = y - fitted``.
        hat_diag: the 2x2 diagonal blocks ``[[H_aa, H_ae], [H_ae, H_ee]]`` per star.
        effective_terms: ``trace H``.
        loo: each star's residuals predicted without it (same hyperparameters), (n, 2).
    """

    hyper: Hyper
    b: np.ndarray
    c: np.ndarray
    fitted: np.ndarray
    residuals: np.ndarray
    hat_diag: np.ndarray
    effective_terms: float
    loo: np.ndarray

    @property
    def loo_rms_arcsec(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.loo**2, axis=1))))


def posterior(x, z, orders, y, hyper: Hyper) -> SkyFit:
    """The posterior mean, hat matrix and leave-one-out residuals at ``hyper``."""
    d = prior_variance(orders, hyper.decay_az, hyper.decay_el)
    lam = hyper.ratio
    v0 = np.eye(y.size) + lam * (z * d) @ z.T
    v0_inv = np.linalg.inv(v0)
    b = np.linalg.solve(x.T @ v0_inv @ x, x.T @ v0_inv @ y)
    alpha = v0_inv @ (y - x @ b)
    c = lam * d * (z.T @ alpha)
    fitted = x @ b + z @ c
    residuals = y - fitted
    vx = v0_inv @ x
    i_minus_h = v0_inv - vx @ np.linalg.solve(x.T @ vx, vx.T)
    n = y.size // 2
    diag = np.diagonal(i_minus_h)
    blocks = np.stack([diag[:n], np.diagonal(i_minus_h[:n, n:]), diag[n:]], axis=1)
    a11, a12, a22 = blocks.T
    det = a11 * a22 - a12 * a12
    ea, ee = residuals[:n], residuals[n:]
    loo = np.stack([(a22 * ea - a12 * ee) / det, (-a12 * ea + a11 * ee) / det], axis=1)
    hat = np.stack([1 - a11, -a12, 1 - a22], axis=1)
    return SkyFit(hyper, b, c, fitted, residuals, hat, float(y.size - np.trace(i_minus_h)), loo)


def coefficient_covariance(x, z, orders, hyper: Hyper) -> np.ndarray:
    """The posterior covariance of ``[b, c]``, ``sigma^2 (A^T A + sigma^2 P)^-1``, arcsec^2."""
    d = prior_variance(orders, hyper.decay_az, hyper.decay_el)
    a = np.concatenate([x, z], axis=1)
    precision = np.concatenate([np.zeros(x.shape[1]), 1.0 / (hyper.ratio * d)])
    return hyper.sigma_arcsec**2 * np.linalg.inv(a.T @ a + np.diag(precision))


def fit_clipped(x, z, orders, y, *, clip: bool = True, decays: Sequence[float] = DECAYS,
                decomposition: Decomposition | None = None
                ) -> tuple[SkyFit, np.ndarray]:  # fmt: skip
    """REML and the posterior, dropping outliers on large runs (module docstring);
    ``decomposition``: :func:`decompose` of all the stars, when already made.

    Returns the fit to the kept stars and the boolean mask of kept stars.
    """
    n = y.size // 2
    kept = np.ones(n, bool)
    limit = int(_CLIP_FRACTION * n) if clip and n >= CLIP_MIN_STARS else 0
    while True:
        rows = np.concatenate([kept, kept])
        first = decomposition if kept.all() else None
        hyper = reml(x[rows], z[rows], orders, y[rows], decays, decomposition=first)
        fit = posterior(x[rows], z[rows], orders, y[rows], hyper)
        if int(np.sum(~kept)) >= limit:
            return fit, kept
        size = _standardised(fit)
        worst = int(np.argmax(size))
        if size[worst] <= clip_sigma(n):
            return fit, kept
        kept[np.flatnonzero(kept)[worst]] = False


def clip_sigma(n_stars: int, alpha: float = CLIP_ALPHA) -> float:
    """The standardised leave-one-out residual beyond which one of ``n_stars`` stars is an
    outlier: ``P(chi2_2 > t^2) = exp(-t^2 / 2) = alpha / n`` (its square is chi-squared
    with 2 degrees of freedom, :func:`_standardised`; Bonferroni over the stars): 3.74
    for 54 stars, 3.86 for 86. A fixed threshold drops more good stars the larger the run."""
    return float(np.sqrt(-2.0 * np.log(alpha / n_stars)))


def _standardised(fit: SkyFit) -> np.ndarray:
    """Each star's leave-one-out residual in sigmas: ``sqrt(l^T (I - H_ii) l) / sigma``, whose
    square is chi-squared with 2 degrees of freedom for a star the model describes (the
    residual's covariance is ``sigma^2 (I - H_ii)^-1``)."""
    h11, h12, h22 = fit.hat_diag.T
    la, le = fit.loo.T
    quad = (1 - h11) * la**2 - 2 * h12 * la * le + (1 - h22) * le**2
    return np.sqrt(np.maximum(quad, 0.0)) / fit.hyper.sigma_arcsec


def predict(x, z, fit: SkyFit) -> np.ndarray:
    """The fitted model's offsets at the rows ``x``, ``z`` (other stars)."""
    return x @ fit.b + z @ fit.c
