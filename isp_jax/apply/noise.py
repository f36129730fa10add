"""The noise a calibration carries: what ``model.json``'s ``"noise"`` block says.

A model forecasts a new night only if it knows its own noise: ``sigma_arcsec`` is the
standard deviation of one residual coordinate (on-sky arcsec for a pointing run: ``dA cos
E`` and ``dE``; a grid's readout channels) the model was fitted with or estimated::

    "noise": {"sigma_arcsec": s, "dof": nu | null, "statistic": ..., "n_residuals": n | null,
              "population": null | {"log_sigma_mean", "log_sigma_sd", "n_nights"}}

The statistics:

- ``sky_rms`` (pointing fits) and ``residual_rms`` (grid fits): ``s = sigma0 sqrt(chi^2 /
  nu)`` with ``nu = n_residuals - n_free``, the residual variance of the fit (``sigma0``
  the sigma the problem was weighted with, 1 arcsec by default). For a run this is the
  sky RMS per coordinate corrected for the fitted terms, ``sky_rms sqrt(n / (2n - m))``
  (``n`` stars, ``m`` terms); ``s^2`` is an estimate with ``nu`` degrees of freedom;
- ``given``: the ``sigma_arcsec`` the fit was told (``--sigma-arcsec``), taken as known
  (``dof`` null);
- ``mod_T_record``: a TPOINT ``.mod`` file's ``T`` record (stars ``n``, sky RMS), as the
  sky RMS of a fit of the file's ``m`` free terms: ``s = sky_rms sqrt(n / (2n - m))`` with
  ``2n - m`` degrees of freedom;
- ``population``: a many-night model's noise of a new night, lognormal: ``log s ~
  N(log_sigma_mean, log_sigma_sd^2)`` (natural log of arcsec).

A posterior (``isp-jax sample``) carries its sampled noise's median with the data's degrees
of freedom (:func:`noise_of_posterior`). A grid fitted with different sigmas per channel
adds ``"channels": {channel: s_c}`` (``sigma_arcsec`` is then their quadratic mean). A
model without the block (older files) has its noise unknown: ``None`` here, and a forecast
is undetermined.
"""

from __future__ import annotations

import math

import numpy as np

from isp_jax.errors import InputError

__all__ = [
    "STATISTICS",
    "noise_of_fit",
    "noise_of_posterior",
    "noise_of_mod",
    "read_noise",
    "channel_sigma",
]

STATISTICS = ("sky_rms", "popn_sd", "residual_rms", "given", "mod_T_record", "population")


def _channel_sigmas(problem) -> dict[str, float]:
    """The sigma each channel's residuals were weighted with (arcsec, one per channel)."""
    channels = np.asarray(problem.channels)
    sigma = np.broadcast_to(np.asarray(problem.sigma, np.float64), channels.shape)
    used = np.asarray(problem.mask) > 0
    out = {}
    for ch in dict.fromkeys(channels.tolist()):
        rows = (channels == ch) & used
        values = sigma[rows] if rows.any() else sigma[channels == ch]
        out[ch] = float(np.sqrt(np.mean(values**2)))
    return out


def noise_of_fit(result) -> dict | None:
    """The noise block of a :class:`~isp_jax.fitting.FitResult` (module docstring); None
    when the fit has no residual variance (no degrees of freedom) and was told no sigma. A
    refresh (``fit --from MODEL``) carries the model's noise, which its check passed."""
    problem = result.problem
    refresh = problem.info.refresh or {}
    if refresh.get("model_noise") is not None:
        return dict(refresh["model_noise"])  # a few refresh stars: the carried noise holds
    stated = bool(problem.info.sigma_stated)
    weighted = _channel_sigmas(problem)
    n = int(problem.n_used)
    if stated:
        per, dof, statistic = weighted, None, "given"
    else:
        s2 = result.residual_variance
        if s2 is None or not np.isfinite(s2) or s2 <= 0:
            return None
        per = {ch: s * math.sqrt(float(s2)) for ch, s in weighted.items()}
        dof = int(result.dof)
        statistic = "sky_rms" if problem.info.mount is not None else "residual_rms"
        smooth = (problem.info.sky_model or {}).get("smooth")
        if smooth and per:  # a regularised sky model: its REML noise, its effective terms
            per, dof = _smooth_noise(smooth, weighted, n)
    return _block(per, dof, statistic, n)


def _block(per: dict, dof, statistic: str, n: int) -> dict:
    """The noise block of per-channel sigmas ``per`` (module docstring): ``sigma_arcsec``
    their quadratic mean, ``channels`` only when they differ."""
    values = list(per.values())
    block = {"sigma_arcsec": float(np.sqrt(np.mean(np.square(values)))), "dof": dof,
             "statistic": statistic, "n_residuals": n, "population": None}  # fmt: skip
    if max(values) - min(values) > 1e-12 * max(values):
        block["channels"] = per
    return block


def _smooth_noise(smooth: dict, weighted: dict, n: int) -> tuple[dict, int]:
    """The noise of a regularised sky model (``--terms smooth``): the fit of its standard
    terms holds the harmonics at their posterior means, so its ``chi^2 / (n - m)`` counts
    only the ``m`` standard terms while about ``trace H`` terms were fitted: too small.
    The sky model's own REML noise is the estimate, with ``n - trace H`` degrees of
    freedom (:mod:`isp_jax.selection.sky_model`)."""
    sigma = float(smooth["sigma_arcsec"])
    scale = sigma / float(np.sqrt(np.mean(np.square(list(weighted.values())))))
    return {ch: s * scale for ch, s in weighted.items()}, max(int(n - smooth["effective_terms"]), 1)


def noise_of_posterior(posterior) -> dict | None:
    """The noise of a :class:`~isp_jax.bayes.Posterior` (``isp-jax sample``): its sampled
    sigma per channel (the parameters after the terms, one per channel in order of first
    appearance), the posterior median, with the data's ``n_used - n_terms`` degrees of
    freedom (a flat-prior posterior of a Gaussian sigma is that scaled inverse chi-square);
    the problem's sigma, ``given``, when the noise was stated and not sampled; else None."""
    problem = posterior.problem
    n, k = int(problem.n_used), int(posterior.n_terms)
    channels = list(dict.fromkeys(np.asarray(problem.channels).tolist()))
    samples = np.asarray(posterior.samples)
    if samples.shape[1] > k:
        per = {ch: float(np.median(samples[:, k + i])) for i, ch in enumerate(channels)}
        if not all(math.isfinite(s) and s > 0 for s in per.values()) or n <= k:
            return None
        dof, statistic = n - k, "sky_rms" if problem.info.mount is not None else "residual_rms"
    elif problem.info.sigma_stated:
        per, dof, statistic = _channel_sigmas(problem), None, "given"
    else:
        return None
    return _block(per, dof, statistic, n)


def noise_of_mod(n_stars: int, sky_rms_arcsec: float, n_free: int) -> dict | None:
    """The noise of a ``.mod`` file's ``T`` record (module docstring); None when the record
    gives no stars, no RMS (TPOINT writes 0 when it has none) or no degrees of freedom."""
    dof = 2 * int(n_stars) - int(n_free)
    rms = float(sky_rms_arcsec)
    if n_stars <= 0 or dof <= 0 or not math.isfinite(rms) or rms <= 0:
        return None
    return {"sigma_arcsec": rms * math.sqrt(n_stars / dof), "dof": dof,
            "statistic": "mod_T_record", "n_residuals": 2 * int(n_stars),
            "population": None}  # fmt: skip


def _number(value, what, path, *, positive=True, integer=False):
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > 0 if positive else value >= 0)
    if ok and integer:
        ok = float(value) == int(value)
    if not ok:
        kind = "an integer" if integer else "a number"
        raise InputError(f"model.json: noise {what} must be {kind} "
                         f"{'> 0' if positive else '>= 0'}, not {value!r}", path=path)  # fmt: skip
    return int(value) if integer else float(value)


def read_noise(block, path=None) -> dict | None:
    """The checked ``"noise"`` block of a ``model.json`` (None when absent: noise unknown);
    InputError naming what is malformed."""
    if block is None:
        return None
    if not isinstance(block, dict):
        raise InputError("model.json: 'noise' must be an object or null", path=path)
    statistic = block.get("statistic")
    if statistic not in STATISTICS:
        raise InputError(f"model.json: noise statistic {statistic!r} is not one of "
                         f"{list(STATISTICS)}", path=path)  # fmt: skip
    out = {"sigma_arcsec": _number(block.get("sigma_arcsec"), "sigma_arcsec", path),
           "statistic": statistic, "dof": None, "n_residuals": None,
           "population": None}  # fmt: skip
    for key in ("dof", "n_residuals"):
        if block.get(key) is not None:
            out[key] = _number(block[key], key, path, integer=True)
    channels = block.get("channels")
    if channels is not None:
        if not isinstance(channels, dict) or not channels:
            raise InputError("model.json: noise 'channels' must map channels to arcsec", path=path)
        out["channels"] = {str(k): _number(v, f"channels.{k}", path) for k, v in channels.items()}
    population = block.get("population")
    if population is not None:
        if not isinstance(population, dict):
            raise InputError("model.json: noise 'population' must be an object or null",
                             path=path)  # fmt: skip
        mean = population.get("log_sigma_mean")
        if not (isinstance(mean, int | float) and not isinstance(mean, bool)
                and math.isfinite(mean)):  # fmt: skip
            raise InputError(f"model.json: noise log_sigma_mean must be a number, not {mean!r}",
                             path=path)  # fmt: skip
        out["population"] = {
            "log_sigma_mean": float(mean),
            "log_sigma_sd": _number(population.get("log_sigma_sd"), "log_sigma_sd", path,
                                    positive=False),
            "n_nights": _number(population.get("n_nights"), "n_nights", path, integer=True),
        }  # fmt: skip
    elif statistic == "population":
        raise InputError("model.json: noise statistic 'population' needs its 'population'",
                         path=path)  # fmt: skip
    return out


def channel_sigma(noise: dict, channel: str) -> float:
    """The noise of one residual channel (arcsec): the block's ``channels`` entry, else
    ``sigma_arcsec``."""
    return float((noise.get("channels") or {}).get(channel, noise["sigma_arcsec"]))
