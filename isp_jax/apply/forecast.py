"""Forecast, then check: a saved model's predictive distribution of a new night's residuals.

A model carried to a new night predicts that night's residuals (observed minus the model
at its values, nothing refitted) to be Gaussian with covariance

    C = J Sigma_theta J^T + D,   D = diag(sigma_i^2),

``J`` the Jacobian of the residuals with respect to the free terms at the model's values
(arcsec per arcsec), ``Sigma_theta`` the model's covariance of its terms (its draws'
covariance for a posterior; none: the parameter part is left out and the check errs toward
``recalibrate``) and ``sigma_i`` the noise the model carries for residual ``i``
(:mod:`isp_jax.apply.noise`). The check is one-sided: a night scattered more than the model
claims fails; a quieter one passes. The statistic is ``Q = r^T C^-1 r`` over the ``n``
measured residuals, and its law under the model depends on what the model knows of its
noise:

- **known** (``given``): ``Q ~ chi2(n)``;
- **estimated with ``dof`` degrees of freedom** (a fit's ``sky_rms`` / ``residual_rms``, a
  ``.mod`` file's ``T`` record): the fit's covariance is ``s^2`` times a fixed matrix, so
  ``C`` is too and ``Q / n ~ F(n, dof)`` (exact for a model linear in its terms, with the
  new night independent of the fit's), the scaled statistic that carries the noise
  estimate's own uncertainty;
- **population** (a many-night model): the night's noise is lognormal, ``log sigma ~
  N(m, t^2)``. ``Q`` is taken with ``C`` at ``sigma = exp(m)`` and its law is the mixture
  over ``sigma``, drawn by Monte Carlo (:data:`DRAWS` nights, fixed seed :data:`SEED`): the
  p-value is ``(1 + #{Q_sim >= Q}) / (DRAWS + 1)``;
- **unknown** (no noise block): ``undetermined``, and said so.

Verdict: ``recalibrate`` when ``p < alpha`` (the false-alarm rate: a night drawn from the
model's own predictive distribution fails with probability ``alpha``, checked by
simulation in ``tests/test_apply_forecast.py``), else ``holds``. With it come the observed
RMS of the residuals and the RMS the model predicted, ``sqrt(trace C / n)``.

``C^-1`` is applied through its low rank (Woodbury: ``Sigma_theta = L L^T``, ``A = J L``,
``C^-1 = D^-1 - D^-1 A (I + A^T D^-1 A)^-1 A^T D^-1``), so a night of thousands of
residuals costs no ``n x n`` matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax.apply.noise import channel_sigma
from isp_jax.information.jacobian import jacobian

__all__ = ["ALPHA", "DRAWS", "SEED", "Forecast", "predictive", "forecast_check", "check_night"]

#: the default false-alarm rate of the new-night check (``--alpha``)
ALPHA = 0.01
#: Monte Carlo nights of a population noise, and their fixed seed
DRAWS, SEED = 20_000, 0


@dataclass(frozen=True)
class Forecast:
    """The predictive distribution of a night's residuals: ``C = A A^T + diag(d)``.

    Attributes:
        d: ``(n,)`` the noise variance of each residual at the reference noise (arcsec^2).
        a: ``(n, k)`` the parameter part's factor ``J L`` (arcsec; ``k = 0`` without a
            covariance).
        channels: ``(n,)`` the channel of each residual.
        noise: the model's noise block.
    """

    d: np.ndarray
    a: np.ndarray
    channels: np.ndarray
    noise: dict

    def quadratic(self, r: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """``r^T C^-1 r`` (Woodbury) for ``r`` ``(n,)`` or rows ``(m, n)``; ``d`` replaces
        the noise variances."""
        d = self.d if d is None else d
        r = np.atleast_2d(r)
        q = np.sum(r**2 / d, axis=1)
        if self.a.shape[1]:
            ad = self.a / d[:, None]
            inner = np.eye(self.a.shape[1]) + self.a.T @ ad
            b = r @ ad
            q = q - np.sum(b * np.linalg.solve(inner, b.T).T, axis=1)
        return q

    def predicted_variance(self) -> np.ndarray:
        """``diag C`` at the noise's expected square (arcsec^2)."""
        return self.d * _mean_square_factor(self.noise) + np.sum(self.a**2, axis=1)


def _mean_square_factor(noise) -> float:
    """``E[sigma^2] / sigma_ref^2``: 1, or ``exp(2 t^2)`` for a lognormal population."""
    pop = noise.get("population")
    if noise["statistic"] != "population" or pop is None:
        return 1.0
    return float(np.exp(2.0 * pop["log_sigma_sd"] ** 2))


def _reference_sigma(noise, channel) -> float:
    pop = noise.get("population")
    if noise["statistic"] == "population" and pop is not None:
        return float(np.exp(pop["log_sigma_mean"]))
    return channel_sigma(noise, channel)


def _covariance(model) -> np.ndarray | None:
    if model.covariance is not None:
        return np.asarray(model.covariance, np.float64)
    if model.draws is not None and model.draws.shape[0] > 1:
        return np.atleast_2d(np.cov(np.asarray(model.draws).T))
    return None


def _factor(cov: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = cov`` (symmetric square root; tiny negative eigenvalues cut)."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = w > max(float(w.max(initial=0.0)), 0.0) * 1e-12
    return v[:, keep] * np.sqrt(w[keep])


def predictive(model, problem) -> Forecast | None:
    """The predictive distribution of ``problem``'s measured residuals under ``model`` (the
    problem of :func:`isp_jax.apply.residuals.problem_for`); None when the noise is unknown."""
    if model.noise is None:
        return None
    used = np.asarray(problem.mask) > 0
    channels = np.asarray(problem.channels)[used]
    ref = {ch: _reference_sigma(model.noise, ch) for ch in dict.fromkeys(channels.tolist())}
    d = np.array([ref[ch] ** 2 for ch in channels])
    cov = _covariance(model)
    a = np.zeros((d.size, 0))
    if cov is not None and len(model.names) and tuple(problem.names) == tuple(model.names):
        jac = jacobian(problem, np.asarray(model.values, np.float64), sigma=1.0)[used]
        a = jac @ _factor(cov)
    return Forecast(d=d, a=a, channels=channels, noise=model.noise)


def _p_value(forecast: Forecast, q: float, n: int) -> tuple[float, str]:
    """The p-value of ``Q`` and the law it was read from (module docstring)."""
    from scipy import stats

    noise = forecast.noise
    if noise["statistic"] == "population" and noise.get("population") is not None:
        rng = np.random.default_rng(SEED)
        t, k = noise["population"]["log_sigma_sd"], forecast.a.shape[1]
        exceed, chunk = 0, max(1, 2_000_000 // max(n, 1))  # bounded memory
        for start in range(0, DRAWS, chunk):
            m = min(chunk, DRAWS - start)
            scale = np.exp(t * rng.standard_normal(m))  # sigma / exp(m)
            sims = scale[:, None] * np.sqrt(forecast.d) * rng.standard_normal((m, n))
            if k:
                sims += rng.standard_normal((m, k)) @ forecast.a.T
            exceed += int(np.sum(forecast.quadratic(sims) >= q))
        law = (f"mixture over the lognormal noise (log sd {t:.3g}), {DRAWS} Monte Carlo "
               f"nights, seed {SEED}")  # fmt: skip
        return (1 + exceed) / (DRAWS + 1), law
    dof = noise.get("dof")
    if noise["statistic"] != "given" and dof:
        return float(stats.f.sf(q / n, n, dof)), f"Q/n ~ F({n}, {dof})"
    return float(stats.chi2.sf(q, n)), f"Q ~ chi2({n})"


def check_night(forecast: Forecast, r: np.ndarray, *, alpha: float = ALPHA) -> dict:
    """The check of the measured residuals ``r`` (arcsec, the forecast's order) against
    ``forecast`` at false-alarm rate ``alpha`` (module docstring): the apply.json block."""
    r = np.asarray(r, np.float64)
    n = int(r.size)
    q = float(forecast.quadratic(r)[0])
    p, law = _p_value(forecast, q, n)
    variance = forecast.predicted_variance()
    observed, predicted = float(np.sqrt(np.mean(r**2))), float(np.sqrt(np.mean(variance)))
    channels = {}
    for ch in dict.fromkeys(forecast.channels.tolist()):
        rows = forecast.channels == ch
        channels[ch] = {
            "n": int(rows.sum()), "rms_arcsec": float(np.sqrt(np.mean(r[rows] ** 2))),
            "predicted_rms_arcsec": float(np.sqrt(np.mean(variance[rows]))),
        }  # fmt: skip
    numbers = (f"observed RMS {observed:.3g} arcsec against {predicted:.3g} predicted over "
               f"{n} residuals; Q = {q:.4g}, {law}, p = {p:.2g}")  # fmt: skip
    if p < alpha:
        verdict = "recalibrate"
        reason = f"the night scatters beyond the model's forecast: {numbers} < alpha {alpha:g}"
    else:
        verdict = "holds"
        reason = f"the night is within the model's forecast: {numbers} >= alpha {alpha:g}"
    if not forecast.a.shape[1]:
        reason += " (the model has no covariance: its terms' uncertainty is left out)"
    return {
        "verdict": verdict, "reason": reason, "level": alpha, "alpha": alpha,
        "test": {"statistic": "Q = r^T C^-1 r, C = J Sigma_theta J^T + sigma^2 I",
                 "null": law, "value": q, "n": n, "p_value": p,
                 "covariance_included": bool(forecast.a.shape[1])},
        "observed_rms_arcsec": observed, "predicted_rms_arcsec": predicted,
        "noise": dict(forecast.noise), "channels": channels,
    }  # fmt: skip


def forecast_check(model, problem, residuals, *, alpha: float = ALPHA) -> dict:
    """``apply``'s check: the residuals of ``problem`` (raw, the problem's layout) against
    ``model``'s forecast (module docstring); ``undetermined`` when the noise is unknown or
    nothing was measured."""
    forecast = predictive(model, problem)
    used = np.asarray(problem.mask) > 0
    if forecast is None or not used.any():
        why = ("the model carries no noise (an older model.json or a .mod file without a T "
               "record): nothing to forecast the night with"
               if forecast is None else "no measured residuals")  # fmt: skip
        return {"verdict": "undetermined", "reason": why, "level": alpha, "alpha": alpha,
                "test": None, "observed_rms_arcsec": None, "predicted_rms_arcsec": None,
                "noise": model.noise, "channels": {}}  # fmt: skip
    return check_night(forecast, np.asarray(residuals, np.float64)[used], alpha=alpha)
