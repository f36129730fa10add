"""Refresh a pointing model on a new night: refit a few terms, hold or constrain the others.

An observatory keeps its model and refits a few terms (IA and IE) each night from a
few stars. :func:`refresh_problem` builds that fit's :class:`~isp_jax.problem.Problem`
from a model's terms (``{name: arcsec}``, e.g. a ``model.json`` or TPOINT ``.mod``
file read with :func:`isp_jax.apply.load_model`):

- **held** (default): the ``refit`` terms are free, every other term of the model is
  held at the model's value (a term of ``refit`` the model lacks starts at 0);
- **prior** (``prior=True``): every term with a covariance is free as well, with the
  model's covariance ``C`` as a Gaussian prior centred on its values, so it moves only
  as far as the new stars justify. The prior enters as whitened pseudo-residuals
  ``L^-1 (theta_p - mu)`` (``C = L L^T``, channel ``"prior"``) after the stars'
  residuals, which are weighted by the per-coordinate scatter ``s`` of the held fit on
  the same stars (``s^2 = chi^2 / (2n - k)``, k refitted terms): the fit then
  minimises ``|r / s|^2 + (theta_p - mu)^T C^-1 (theta_p - mu)``, the negative log
  posterior of a Gaussian model with noise ``s``, and its minimum is the MAP estimate.

With the carried model's noise known (``model.json``'s ``noise``, a ``.mod`` file's ``T``
record) the stars are weighted by it instead (the noise the prior was learned with).
- **integrated** (``prior="integrated"``, :data:`AUTO_PRIOR`): the prior refresh with ``C``
  scaled to ``k C`` and the stars weighted by ``s``, both averaged over their posterior on
  the night's stars (proper priors, :func:`isp_jax.pointing.prior_scale.drift_posterior`):
  ``C`` is the carried night's in-sample uncertainty, and the terms drift between nights
  by more; **drift** (``prior="drift"``): the same with ``k`` and ``s`` at their maximum
  marginal likelihood, which overfits a few stars. The refresh block's ``prior_scale``
  records the ``method``, ``k``, its interval and ``s``. With a sky model's harmonics
  ``k`` and ``s`` are estimated with them at the model's values, their scale ``rho``
  fitted under ``k C``, and ``k`` and ``s`` estimated once more with them scaled. The
command line's default is the integrated refresh when the model carries a covariance
(``--refit-prior none`` holds instead). The verdict checks the refresh scatter against the
model's noise (:func:`isp_jax.fitting.verdict.refresh_check`); :func:`sky_coverage` says
where the stars lie and warns when they cover little of the sky.

A sky model's harmonics (``--terms auto``/``smooth``) are held at their values times one
scale ``rho``, their persistence on the night, when the caller gives the fit of it
(``persist``, :func:`isp_jax.selection.persistence.harmonic_persistence`: inference, a
layer above this one; ``fit --from``'s default, ``--refit-harmonics hold`` keeps them).
Where the model says its standard terms' values without the harmonics
(``model.json``'s ``statistics.standard_terms_without_harmonics``), the standard terms
move with the scale, by ``(rho - 1)`` times their shift from those values (held ones
exactly, constrained ones as their prior's mean): at ``rho = 0`` the carried model is the
standard terms fitted without the harmonics.

Terms are TPOINT terms (:mod:`isp_jax.models.tpoint.terms`); the model's other held terms
keep their values exactly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.kinds import KINDS, mount_of
from isp_jax.kinds.tpoint import tpoint_problem
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.models.tpoint.terms import parse_terms

__all__ = [
    "refresh_problem",
    "refresh_from_model",
    "sky_coverage",
    "carried_harmonics",
    "model_terms",
    "AUTO_PRIOR",
    "DEFAULT_REFIT",
    "COVERAGE_WARN",
    "WITHOUT_HARMONICS",
]

#: the prior refresh ``prior=None`` (``--refit-prior auto``) makes when the model carries a
#: covariance: the carried covariance scaled by the drift, averaged over its posterior
AUTO_PRIOR = "integrated"
#: the terms refreshed each night by default, by mount
DEFAULT_REFIT = {"altaz": ("IA", "IE"), "equat": ("IH", "ID")}
#: the key of ``model.json``'s ``statistics`` holding a sky model's standard terms fitted
#: without its harmonics on the same stars (``{TPOINT name: arcsec}``)
WITHOUT_HARMONICS = "standard_terms_without_harmonics"


def _scatter(problem) -> float:
    """Per-coordinate residual scatter of a linear TPOINT problem at its least-squares fit."""
    k = problem.n_params
    zero = np.zeros(k)
    base = np.asarray(problem.residuals(zero))
    columns = [base - np.asarray(problem.residuals(np.eye(k)[j])) for j in range(k)]
    theta = np.linalg.lstsq(np.stack(columns, axis=1), base, rcond=None)[0]
    residuals = np.asarray(problem.residuals(theta))
    dof = problem.n_used - k
    if dof <= 0:
        raise InputError(f"{problem.n_used} residuals for {k} refitted terms: observe more stars")
    return float(np.sqrt(np.sum(residuals**2) / dof))


def _check_stars(run, refit) -> None:
    """InputError (exit 2) when the stars give fewer residuals than refitted terms."""
    n, k = 2 * int(run.n_used), len(refit)
    if n < k:
        raise InputError(f"{run.n_used} stars give {n} residuals for {k} refitted terms "
                         f"({', '.join(refit)}): {n - k} degrees of freedom; observe at least "
                         f"{-(-k // 2)} stars or refit fewer terms")  # fmt: skip


#: below this fraction of the sky (the box of the stars' azimuths and elevations over the
#: 2 pi sr above the horizon) a refresh is warned about
COVERAGE_WARN = 0.25


def _span(az_rad: np.ndarray) -> tuple[float, float]:
    """The smallest arc ``(start, width)`` (degrees) holding every azimuth."""
    deg = np.sort(np.mod(np.degrees(az_rad), 360.0))
    if deg.size < 2:
        return (float(deg[0]) if deg.size else 0.0), 0.0
    gaps = np.diff(np.r_[deg, deg[0] + 360.0])
    i = int(np.argmax(gaps))
    start = deg[(i + 1) % deg.size]
    return float(start), float(360.0 - gaps[i])


def sky_coverage(run) -> dict:
    """Where the fitted stars of ``run`` lie: the smallest azimuth arc and the elevation range
    holding them (degrees; hour angle and declination for an equatorial run) and the
    fraction of the sky above the horizon (2 pi sr) in that box, ``dA (sin E1 - sin E0) /
    2 pi``; with a ``warning`` below :data:`COVERAGE_WARN`."""
    used = ~np.asarray(run.masked, bool)
    az, el = np.asarray(run.obs_az)[used], np.asarray(run.obs_el)[used]
    start, width = _span(az)
    lo, hi = (float(np.degrees(el.min())), float(np.degrees(el.max()))) if el.size else (0, 0)
    band = np.sin(np.radians(hi)) - np.sin(np.radians(lo))
    fraction = float(min(1.0, np.radians(width) * band / (2 * np.pi)))

    equat = mount_of(run).equatorial
    first, second = ("hour angle", "declination") if equat else ("azimuth", "elevation")
    out = {"first_from_deg": start, "first_width_deg": width, "second_deg": [lo, hi],
           "sky_fraction": fraction, "warning": None}  # fmt: skip
    if fraction < COVERAGE_WARN:
        out["warning"] = (
            f"warning: the refresh stars cover little of the sky: {first} {start:.0f} to "
            f"{np.mod(start + width, 360.0):.0f} deg ({width:.0f} deg wide), {second} "
            f"{lo:.0f} to {hi:.0f} deg, {100 * fraction:.0f} % of the sky above the horizon "
            f"(below {100 * COVERAGE_WARN:.0f} %): terms refitted there may make the model "
            "worse elsewhere; spread the stars over the sky")  # fmt: skip
    return out


def _with_prior(problem, names, mean, covariance) -> object:
    """``problem`` with the Gaussian prior's whitened rows appended (module docstring)."""
    try:
        lower = np.linalg.cholesky(np.asarray(covariance, dtype=np.float64))
    except np.linalg.LinAlgError:
        raise InputError("the model's covariance is not positive definite") from None
    whiten = np.linalg.inv(lower)
    index = np.array([problem.names.index(n) for n in names])
    stars = problem.residual_fn

    def residual_fn(theta, data):
        prior = data["prior_whiten"] @ (theta[..., data["prior_index"]] - data["prior_mean"])
        return jnp.concatenate([stars(theta, data), prior], axis=-1)

    extra = len(names)
    data = {
        **problem.data,
        "sigma": jnp.concatenate([problem.data["sigma"], jnp.ones(extra)]),
        "mask": jnp.concatenate([problem.data["mask"], jnp.ones(extra)]),
        "prior_whiten": jnp.asarray(whiten),
        "prior_index": jnp.asarray(index),
        "prior_mean": jnp.asarray(np.asarray(mean, dtype=np.float64)),
    }
    return dataclasses.replace(
        problem, residual_fn=residual_fn, data=data,
        channels=np.concatenate([problem.channels, np.array(["prior"] * extra)]),
        theta0=jnp.asarray(np.asarray(problem.theta0)).at[index].set(jnp.asarray(mean)),
    )  # fmt: skip


def _drift(run, refit, constrained, held, mean, cov, how="drift", noise=None) -> dict:
    """The prior scale ``k`` and the stars' noise ``s`` of the drift refresh on ``run``'s
    stars (the refitted terms flat, the ``held`` terms at their values): by maximum marginal
    likelihood (``how="drift"``, :func:`isp_jax.pointing.prior_scale.drift_likelihood`) or
    averaged over their posterior (``"integrated"``, :func:`~isp_jax.pointing.prior_scale.
    drift_posterior`, ``noise`` the model's), and what the search covered."""
    from isp_jax.pointing import prior_scale

    problem = tpoint_problem(run, [*refit, *constrained], fixed=held or None)
    n = problem.n_params
    base = np.asarray(problem.residuals(np.zeros(n)))
    matrix = np.stack([base - np.asarray(problem.residuals(np.eye(n)[j])) for j in range(n)],
                      axis=1)  # fmt: skip
    used = np.asarray(problem.data["mask"]) > 0
    if how == "integrated":
        found = prior_scale.drift_posterior(matrix, base, mean, cov, keep=used,
                                            n_free=len(refit), noise=noise)  # fmt: skip
        return {"method": "integrated", **found}
    found = prior_scale.drift_likelihood(matrix, base, mean, cov, keep=used, n_free=len(refit))
    return {"method": "maximum likelihood", "k": found["k"], "k_interval": found["k_interval"],
            "level": found["level"], "k_bounds": found["k_bounds"],
            "at_bound": found["at_bound"], "s": found["s"],
            "log_likelihood": found["log_likelihood"]}  # fmt: skip


def carried_harmonics(held: Mapping[str, float], mount: str, persistence=None) -> dict | None:
    """What a refresh carries of a sky model's harmonics, or None without harmonics: their
    number, the RMS of the values held (arcsec) and their ``persistence`` (None when held
    at the model's values; else the scale ``rho`` they were held at, refitted on the night,
    :func:`isp_jax.selection.persistence.harmonic_persistence`).

    A sky model's harmonics are its shrunk posterior means: their uncertainty is not
    carried (a model's covariance covers its standard terms given them), and on the runs
    here a night's harmonics persisted to the next only in part (refitted with one free
    scale beside IA and IE: 0.10 ± 0.18 from AuxTel 2020-03-14 to 2022-04-06, 0.78 ± 0.21
    from 2020-02-19 to 2020-03-14; ``experiments/sky_model_carry_table.py``)."""
    values = [v for n, v in held.items() if harmonic_term(n, mount) is not None]
    if not values:
        return None
    return {"n": len(values), "rms_arcsec": float(np.sqrt(np.mean(np.square(values)))),
            "persistence": persistence}  # fmt: skip


def _persisted(persist, run, terms, refit, without, **prior) -> tuple[dict, dict | None]:
    """``terms`` with the harmonics scaled by ``persist``'s ``rho`` and the standard terms
    moved with them by ``(rho - 1)`` times the shift it found (module docstring; ``without``
    the standard terms' values without the harmonics), and what it found."""
    if without:
        prior["without"] = without
    found = None if persist is None else persist(run, terms, refit, **prior)
    if found is None:
        return terms, None
    scaled, rho = set(found["harmonics"]), found["rho"]
    moved = found.get("standard_shift_arcsec") or {}
    found = {k: v for k, v in found.items() if k != "harmonics"}
    return {n: v * rho if n in scaled else v + (rho - 1.0) * moved.get(n, 0.0)
            for n, v in terms.items()}, found  # fmt: skip


def _shift(terms, without, found) -> dict | None:
    """What of the refreshed standard terms came with the harmonics: ``rho`` times their
    shift from the values without them (``rho`` 1 when not refitted). The refreshed
    ``model.json`` records its terms less this as its ``statistics`` ``WITHOUT_HARMONICS``
    (:class:`isp_jax.apply.Calibration`), so a second carry scales between the same two
    models; None when the model does not say its terms without the harmonics."""
    if not without:
        return None
    rho = 1.0 if found is None else float(found["rho"])
    return {n: rho * (terms[n] - v) for n, v in without.items() if n in terms}


def refresh_problem(
    run: PointingRun,
    model_terms: Mapping[str, float],
    refit: str | Sequence[str] | None = None,
    *,
    covariance=None,
    covariance_names: Sequence[str] | None = None,
    prior: bool | str = False,
    sigma_arcsec: float = 1.0,
    noise: dict | None = None,
    persist=None,
    without_harmonics: Mapping[str, float] | None = None,
) -> object:
    """The Problem refreshing ``model_terms`` (``{TPOINT name: arcsec}``) on ``run``.

    ``refit``: the terms fitted freely (default IA, IE; IH, ID for an equatorial run).
    ``prior``: also fit the terms of ``covariance_names`` (the model's free terms) with
    the model's ``covariance`` (arcsec^2, in that order) as a Gaussian prior (module
    docstring); ``"integrated"`` or ``"drift"``: with that covariance scaled by the night's
    own ``k`` (posterior or maximum likelihood); the
    other terms stay held. ``noise``: the carried model's noise block
    (:mod:`isp_jax.apply.noise`): the prior fit weighs the stars by it, the verdict checks
    the refresh scatter against it (:func:`isp_jax.fitting.verdict.refresh_check`) and the
    refreshed model carries it. ``persist``: the fit of a sky model's harmonics' scale
    (module docstring); ``without_harmonics``: its standard terms' values without them.
    InputError when a name is not a TPOINT term of the run's
    mount, ``prior`` is asked without a covariance, or the stars are fewer than the terms.
    """
    mount = getattr(run, "mount", "altaz")
    terms = {k.upper(): float(v) for k, v in model_terms.items()}
    parse_terms(list(terms), mount)
    refit = parse_terms(DEFAULT_REFIT[mount] if refit is None else refit, mount)
    order = [*terms, *(n for n in refit if n not in terms)]
    held = {n: v for n, v in terms.items() if n not in refit}
    _check_stars(run, refit)
    if prior and covariance_names is not None and all(n.upper() in refit for n in covariance_names):
        prior = False  # every term refitted: nothing left for the prior to constrain
    refresh = {"refit": list(refit), "held": sorted(held), "prior": bool(prior),
               "model_noise": noise, "coverage": sky_coverage(run)}  # fmt: skip
    without = {k.strip().upper(): float(v) for k, v in (without_harmonics or {}).items()
               if k.strip().upper() not in refit}  # fmt: skip
    if not prior:
        now, found = _persisted(persist, run, terms, refit, without)
        refresh["harmonic_shift_arcsec"] = _shift(terms, without, found)
        held = {n: now[n] for n in held}
        refresh["carried_harmonics"] = carried_harmonics(held, mount, found)
        problem = tpoint_problem(run, refit, fixed=held or None, sigma_arcsec=sigma_arcsec)
        return problem.with_info(refresh=refresh, term_order=tuple(order))
    if covariance is None or covariance_names is None:
        raise InputError("a prior refresh (the command line's --refit-prior model, integrated "
                         "or drift): "
                         "the model has no covariance (sigmas) to use")  # fmt: skip
    cov_names = [n.upper() for n in covariance_names]
    cov = np.asarray(covariance, dtype=np.float64)
    keep = [k for k, n in enumerate(cov_names) if n not in refit]
    constrained = [cov_names[k] for k in keep]
    unknown = sorted(set(constrained) - set(terms))
    if unknown:
        raise InputError(f"the covariance names terms the model lacks: {unknown}")
    held = {n: v for n, v in held.items() if n not in constrained}
    at_model = {**held, **{n: terms[n] for n in constrained}}
    cov = cov[np.ix_(keep, keep)]
    drift, carried = None, cov
    model_noise = None if noise is None else float(noise["sigma_arcsec"])
    scaled = prior in ("drift", "integrated")
    if scaled:  # k C and s from the night's stars (isp_jax.pointing.prior_scale)
        drift = _drift(run, refit, constrained, held, [terms[n] for n in constrained], carried,
                       prior, model_noise)  # fmt: skip
        cov, scale = drift["k"] * carried, drift["s"]
    elif noise is not None:  # the model's noise: what the stars scatter by, if it holds
        scale = float(noise["sigma_arcsec"])
        drift = {"method": "model", "k": 1.0, "s": scale, "s_from": "the model's noise"}
    else:
        scale = _scatter(tpoint_problem(run, refit, fixed=at_model or None))
        drift = {"method": "model", "k": 1.0, "s": scale,
                 "s_from": "the held refresh's scatter"}  # fmt: skip
    now, found = _persisted(persist, run, terms, refit, without, constrained=constrained,
                            covariance=cov, sigma_arcsec=scale)  # fmt: skip
    refresh["harmonic_shift_arcsec"] = _shift(terms, without, found)
    held = {n: now[n] for n in held}
    if scaled and found is not None:  # k and s again, the harmonics now scaled
        drift = _drift(run, refit, constrained, held, [now[n] for n in constrained], carried,
                       prior, model_noise)  # fmt: skip
        cov, scale = drift["k"] * carried, drift["s"]
    refresh["carried_harmonics"] = carried_harmonics(held, mount, found)
    free = [*refit, *constrained]
    problem = tpoint_problem(run, free, fixed=held or None, sigma_arcsec=scale,
                             prior_rows=len(constrained))  # fmt: skip
    problem = _with_prior(problem, constrained, [now[n] for n in constrained], cov)
    refresh |= {"constrained": constrained, "star_sigma_arcsec": scale, "prior_scale": drift}
    return problem.with_info(refresh=refresh, term_order=tuple(order))


def model_terms(model, fixed: Mapping[str, float] | None = None) -> dict:
    """A saved model's terms ``{NAME: arcsec}`` (free and held), ``fixed`` over them."""
    terms = {**dict(zip(model.names, np.asarray(model.values, dtype=float), strict=True)),
             **dict(model.fixed)}  # fmt: skip
    return terms | {k.strip().upper(): float(v) for k, v in (fixed or {}).items()}


def refresh_from_model(
    run: PointingRun,
    model,
    refit=None,
    *,
    prior: bool | str | None = False,
    fixed: Mapping[str, float] | None = None,
    sigma_arcsec: float = 1.0,
    persist=None,
):
    """:func:`refresh_problem` of a saved TPOINT-term model (``isp_jax.load_model`` of a
    ``model.json`` or ``.mod`` file: ``kind``, ``mount``, ``names``, ``values``, ``fixed``,
    ``covariance``, ``noise``, ``statistics``); ``fixed`` holds further terms at given values
    (arcsec), over the model's. ``prior=None``: shrink toward the model (the
    :data:`AUTO_PRIOR` refresh) exactly when it carries a covariance, else hold (``isp-jax
    fit --from``'s default); ``True``, ``"integrated"``, ``"drift"``: as
    :func:`refresh_problem`'s.
    ``persist``: as :func:`refresh_problem`'s, with the model's standard terms without its
    harmonics where it records them (module docstring; the terms of ``fixed`` stay put).
    """
    kind = KINDS.get(getattr(model, "kind", None))
    if kind is None or not kind.tpoint_names:
        raise InputError(
            "the model to refresh (the command line's --from) must be of TPOINT terms (model.json"
            f" of a --model tpoint fit, or a .mod file), not a {getattr(model, 'kind', '?')} model"
        )
    mount = getattr(run, "mount", "altaz")
    if model.mount != mount:
        raise InputError(f"the model to refresh (--from): an {model.mount} model cannot refresh "
                         f"an {mount} run")  # fmt: skip
    terms = model_terms(model)
    over = {k.strip().upper(): float(v) for k, v in (fixed or {}).items()}
    refit = parse_terms(DEFAULT_REFIT[mount] if refit is None else refit, mount)
    both = sorted(set(over) & set(refit))
    if both:
        raise InputError(f"terms both refitted and fixed: {both}")
    cov_names = [n for n in model.names if n.upper() not in over]
    cov = None
    if model.covariance is not None:
        keep = [k for k, n in enumerate(model.names) if n.upper() not in over]
        cov = np.asarray(model.covariance)[np.ix_(keep, keep)]
    if prior is None:  # the default: shrink toward the model when it has a covariance
        prior = AUTO_PRIOR if cov is not None and len(cov_names) > 0 else False
    without = (getattr(model, "statistics", None) or {}).get(WITHOUT_HARMONICS)
    without = {n: v for n, v in (without or {}).items() if n.upper() not in over}
    return refresh_problem(run, {**terms, **over}, refit, covariance=cov,
                           covariance_names=cov_names, prior=prior,
                           sigma_arcsec=sigma_arcsec, noise=getattr(model, "noise", None),
                           persist=persist, without_harmonics=without)  # fmt: skip
