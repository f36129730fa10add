"""``fit.json``, built once: every number the result folder of a fit shows, from the fit.

:func:`fit_numbers` computes what the folder holds beyond the fit itself: the saved model
(``model.json``) and the residual list, the envelope of the predicted error and, for a
pointing run, the sky statistics, the exact leave-one-star-out RMS, the outlier candidates,
TPOINT's worst-star list, the terms under TPOINT names with their standard errors
propagated from the covariance, the refresh's check, what a smooth sky model's held
harmonics add over the sky; :func:`FitNumbers.json` is
``fit.json`` from them. The report renderers (:mod:`isp_jax.report.fit_report`,
:mod:`isp_jax.report.pointing`) draw and write these numbers and compute none, so
``fit.json`` is the same whether or not a folder is written.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from isp_jax.apply.envelope import EnvelopeMap, around, envelope_map
from isp_jax.apply.model import CalibrationModel
from isp_jax.apply.residuals import residual_table
from isp_jax.data import example_truth_path
from isp_jax.fitting.verdict import refresh_check, refresh_effective_terms
from isp_jax.information.covariance import mapped_stderr
from isp_jax.io.katpoint import TERMS as KATPOINT_TERMS
from isp_jax.io.modfile import tpoint_sigmas
from isp_jax.kinds import get_kind, mount_of
from isp_jax.kinds.catalog import catalog
from isp_jax.models.tpoint.drift import split_drift
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.models.tpoint.terms import corrections
from isp_jax.outputs import json_number, strict_json
from isp_jax.pointing.sky_statistics import sky_stats
from isp_jax.selection.auto import flag_outliers
from isp_jax.selection.selection import design, loo_rms

__all__ = ["FitNumbers", "PointingNumbers", "HarmonicsMap", "fit_numbers", "input_provenance",
           "SLIST_JSON"]  # fmt: skip

#: the worst stars fit.json keeps (the report lists more: :data:`report.pointing.SLIST_REPORT`)
SLIST_JSON = 10
#: the outlier candidates: stars beyond this many popn SDs (``--reject`` masks them)
OUTLIER_SD = 3.0


@dataclass(frozen=True)
class HarmonicsMap:
    """What a smooth sky model's held harmonics add (their posterior means), on the sky
    (arcsec, ``dA cos E`` and ``dE``) at ``az``, ``el`` (radians): a grid over the sky,
    then the stars."""

    az: np.ndarray
    el: np.ndarray
    d_x: np.ndarray
    d_y: np.ndarray


@dataclass(frozen=True)
class PointingNumbers:
    """What a pointing run's folder shows beyond the fit (module docstring).

    Attributes:
        stats: :func:`isp_jax.pointing.sky_statistics.sky_stats` of the fit.
        before, after: on-sky residuals ``(r_x, r_y)`` per star (arcsec) with every free
            term 0 and at the fit.
        outliers: the stars beyond :data:`OUTLIER_SD` popn SDs (fit.json
            ``outlier_candidates``).
        stars: every fitted star, worst first (TPOINT's ``SLIST``).
        masked: fit.json's ``masked_lines``.
        loo_rms_arcsec: the exact leave-one-star-out RMS (None where undefined).
        names, values, sigmas: the terms under TPOINT names (a kinematic fit through its
            first-order map), this library's standard errors; ``mod_sigmas`` TPOINT's.
        sigma_factor: TPOINT's sigma over this library's (``model.mod``'s convention).
        drifts: the drift terms (TPOINT's files have none: no ``model.mod``).
        katpoint_missing: the terms katpoint's model lacks (None: no katpoint file is
            considered: an equatorial mount or drift terms).
        refresh: fit.json's ``refresh`` block (``--from``), or None.
        harmonics: what the held harmonics add over the sky (``sky_harmonics.svg``), or None.
    """

    stats: dict
    before: tuple
    after: tuple
    outliers: list
    stars: list
    masked: dict
    loo_rms_arcsec: float | None
    names: list
    values: list
    sigmas: list | None
    mod_sigmas: list | None
    sigma_factor: float
    drifts: list
    katpoint_missing: list | None
    refresh: dict | None
    harmonics: HarmonicsMap | None = None

    @property
    def mod_file(self) -> str | None:
        """``model.mod``, or None (drift terms: model.json holds the model)."""
        return None if self.drifts else "model.mod"

    @property
    def katpoint_file(self) -> str | None:
        """``model.katpoint`` when every term has a katpoint parameter, else None."""
        return "model.katpoint" if self.katpoint_missing == [] else None


@dataclass(frozen=True)
class FitNumbers:
    """The numbers of a fit's result folder (module docstring); ``json`` is fit.json."""

    model: CalibrationModel
    residual_table: dict
    envelope: EnvelopeMap | None
    measured: tuple | None
    pointing: PointingNumbers | None
    provenance: dict
    meanings: dict
    json: dict


def fit_numbers(result, source, *, embedded_example: bool = False, truth: dict | None = None,
                pointing: PointingNumbers | None = None) -> FitNumbers:  # fmt: skip
    """The numbers of the result folder of the fit ``result`` of ``source`` (a Grid or a
    PointingRun); ``truth``: fit.json's ``truth`` block, or None; ``pointing``: a run's
    :func:`pointing_numbers` when already made."""
    provenance = input_provenance(source, embedded_example=embedded_example, truth=truth)
    if pointing is None and source.source_kind == "run":
        pointing = pointing_numbers(result, source)
    model = CalibrationModel.from_fit(result)
    table = residual_table(result.problem, result.value, source, weights=result.weights,
                           residuals=result.residuals)  # fmt: skip
    measured = _measured(model, source)
    envelope = None
    if model.covariance is not None or model.draws is not None:
        grid = source.source_kind == "grid" and measured is not None
        envelope = envelope_map(model, limits=around(model, *measured) if grid else None)
    fit_json = result.to_json()
    if pointing is not None:
        fit_json |= _pointing_json(result.problem, pointing)
    fit_json |= {"model_file": "model.json"}
    if envelope is not None:
        fit_json["envelope"] = envelope.to_json()
    fit_json["residuals_file"] = "residuals.csv"
    if truth is not None:
        fit_json["truth"] = truth
    fit_json["input"] = provenance
    return FitNumbers(model=model, residual_table=table, envelope=envelope, measured=measured,
                      pointing=pointing, provenance=provenance, meanings=term_meanings(result),
                      json=fit_json)  # fmt: skip


def _json_stats(stats: dict) -> dict:
    """Sky statistics as strict JSON (a NaN is None)."""
    return strict_json(stats)


def _pointing_json(problem, p: PointingNumbers) -> dict:
    """fit.json's entries of a pointing run, in the order the folder has always had them."""
    extra = _json_stats(p.stats) | {
        "outlier_candidates": p.outliers, "loo_rms_arcsec": p.loo_rms_arcsec,
        "masked_lines": p.masked, "tpoint_sigma_factor": p.sigma_factor,
        "worst_stars": p.stars[:SLIST_JSON], "model_file": "model.json"}  # fmt: skip
    if p.katpoint_file:
        extra["katpoint_file"] = p.katpoint_file
    if p.refresh is not None:
        extra["refresh"] = p.refresh
    method = problem.info.sky_model
    if method:
        extra["sky_model"] = method
    extra |= problem.info.selection or {}
    if problem.info.rejected:
        extra["rejected"] = problem.info.rejected
    return extra


def _measured(model, source):
    """The measured poses in degrees of the envelope's two commands, or None."""
    if source.source_kind == "grid":
        names = model.setup.envelope if model.setup is not None else ()
        if all(n in source.commands for n in names) and names:
            return tuple(np.degrees(source.commands[n]) for n in names)
        return None
    return np.degrees(np.mod(source.raw_az, 2 * np.pi)), np.degrees(source.raw_el)


# ---------------------------------------------------------------- a pointing run


def sky_residuals(problem, theta) -> tuple[np.ndarray, np.ndarray]:
    """On-sky residuals ``(r_A cos E, r_E)`` per star, arcsec, at ``theta``."""
    residuals = np.asarray(problem.residuals(np.asarray(theta, dtype=np.float64)))
    channels = np.asarray(problem.channels)
    return residuals[channels == "az"], residuals[channels == "el"]


def pointing_numbers(result, run) -> PointingNumbers:
    """:class:`PointingNumbers` of the fit ``result`` of the pointing run ``run``."""
    problem = result.problem
    stats = sky_stats(problem, result.value)
    after = sky_residuals(problem, result.value)
    masked = np.asarray(run.masked, bool)
    names, values, sigmas = tpoint_values(result)
    drifts = [n for n in (*names, *problem.fixed) if split_drift(n) is not None]
    n, m = stats["n_stars"], problem.n_params
    mount = mount_of(run)
    every = [*names, *problem.fixed]
    katpoint = None if mount.equatorial or drifts else [
        k for k in every if k.upper() not in KATPOINT_TERMS]  # fmt: skip
    return PointingNumbers(
        stats=stats, before=sky_residuals(problem, np.zeros(problem.n_params)), after=after,
        outliers=flag_outliers(*after, stats["popn_sd_arcsec"], OUTLIER_SD, masked=masked,
                               lines=run.lines),
        stars=worst_stars(run, *after), masked=masked_lines(run),
        loo_rms_arcsec=fit_loo_rms(run, result),
        names=names, values=values, sigmas=sigmas,
        mod_sigmas=None if sigmas is None else tpoint_sigmas(sigmas, n, m),
        sigma_factor=tpoint_sigmas([1.0], n, m)[0], drifts=drifts,
        katpoint_missing=katpoint, refresh=refresh_block(result),
        harmonics=harmonics_map(run, problem),
    )  # fmt: skip


def harmonics_map(run, problem) -> HarmonicsMap | None:
    """:class:`HarmonicsMap` of the harmonics a sky model holds (``--terms smooth|auto``) over
    azimuth every 15 deg and elevation 15 to 82.5 deg every 7.5 deg, then at the stars; None
    without a sky model or held harmonics, and on an equatorial mount (no sky quiver map)."""
    mount = mount_of(run)
    held = {n: v for n, v in problem.fixed.items() if harmonic_term(n, mount.name) is not None}
    if not problem.info.sky_model or not held or mount.equatorial:
        return None
    az, el = np.meshgrid(np.radians(np.arange(0.0, 360.0, 15.0)),
                         np.radians(np.arange(15.0, 90.0, 7.5)))  # fmt: skip
    az = np.concatenate([az.ravel(), np.asarray(run.obs_az)])
    el = np.concatenate([el.ravel(), np.asarray(run.obs_el)])
    d_x, d_y = corrections(np.array(list(held.values())), list(held), az, el, mount=mount.name)
    return HarmonicsMap(az=az, el=el, d_x=np.asarray(d_x) * np.cos(el), d_y=np.asarray(d_y))


def fit_loo_rms(run, result) -> float | None:
    """Leave-one-star-out RMS of a linear TPOINT fit (None for other models, and where the
    terms cannot be separated: the hat matrix is then singular and the score undefined).

    Held terms do not change the design: the target loses their contribution. A smooth
    sky model's is its own (the hat matrix of the penalised fit, its hyperparameters held).
    """
    problem = result.problem
    smooth = (problem.info.sky_model or {}).get("smooth")
    if smooth:
        return smooth["loo_rms_arcsec"]
    if not get_kind(problem.model).tpoint_names or "prior" in set(problem.channels):
        return None
    matrix, target = design(run, problem.names)
    if problem.fixed:
        held = design(run, list(problem.fixed))[0]
        target = target - held @ np.array([float(v) for v in problem.fixed.values()])
    score = loo_rms(matrix, target)
    return json_number(score)


def tpoint_values(result) -> tuple[list[str], list[float], list[float] | None]:
    """The fit's values under TPOINT names (the kinematic model through its first-order
    map) and their standard errors, propagated from the fit's covariance."""
    problem = result.problem
    kind = get_kind(problem.model)
    if kind.tpoint_names:
        sig = None if result.stderr is None else [float(x) for x in result.stderr]
        return list(result.names), [float(v) for v in result.value], sig
    mapping = kind.tpoint_mapping(problem.info.setup)
    values = mapping.to_tpoint(dict(zip(result.names, np.asarray(result.value), strict=True)))
    sig = None
    if result.covariance is not None:
        rows = {name: mapping.TPOINT_FROM_CHAIN.get(name, {name: 1.0}) for name in values}
        sig = [float(s) for s in mapped_stderr(result.covariance, result.names, rows)]
    return list(values), [float(v) for v in values.values()], sig


def worst_stars(run, residual_x, residual_y) -> list[dict]:
    """TPOINT's ``SLIST``, worst first: each fitted star's on-sky residuals (arcsec) and
    ``dR = sqrt(dX² + dY²)``, its position (degrees: azimuth and elevation, or hour angle
    and declination) and the file line it was read from."""
    masked = np.asarray(run.masked, bool)
    lines = np.asarray(run.lines) if len(run.lines) == run.n_obs else None
    r_x, r_y = np.asarray(residual_x, float), np.asarray(residual_y, float)
    d_r = np.hypot(r_x, r_y)
    order = [int(i) for i in np.argsort(-d_r, kind="stable") if not masked[i]]
    return [{"star": i + 1, "line": None if lines is None else int(lines[i]),
             "x_deg": float(np.degrees(run.obs_az[i])), "y_deg": float(np.degrees(run.obs_el[i])),
             "dx_arcsec": float(r_x[i]), "dy_arcsec": float(r_y[i]),
             "dr_arcsec": float(d_r[i])} for i in order]  # fmt: skip


def masked_lines(run) -> dict:
    """fit.json's ``masked_lines``: the stars not fitted (``;`` in the file, ``--mask``,
    ``--reject``) and the masked lines that held no observation (``nan`` values, text)."""
    lines = np.asarray(run.lines)[np.asarray(run.masked, bool)]
    unread = [{"line": int(n), "text": text} for n, text in getattr(run, "unread_masked", ())]
    return {"n": int(lines.size) + len(unread), "lines": [int(n) for n in lines],
            "unread": unread}  # fmt: skip


def refresh_block(result) -> dict | None:
    """fit.json's ``refresh`` (``fit --from MODEL``): the refitted, constrained and held
    terms, the carried noise, the sky the stars cover and the check's notes; None otherwise."""
    info = result.problem.info.refresh
    if not info:
        return None
    reasons, notes = refresh_check(result)
    keys = ("refit", "held", "prior", "constrained", "star_sigma_arcsec", "prior_scale",
            "model_noise", "coverage", "carried_harmonics")  # fmt: skip
    effective = refresh_effective_terms(result.problem)
    return {k: info.get(k) for k in keys} | {"effective_terms": effective, "reasons": reasons,
                                             "notes": list(notes)}  # fmt: skip


# ---------------------------------------------------------------- the input


def input_provenance(source, *, embedded_example: bool = False, truth: dict | None = None) -> dict:
    """What was fitted: path, format, size and the file's own comment lines.

    ``truth`` (fit.json's ``truth`` block: ``source``, ``truth_arcsec``) names the truth the
    report compares with; the embedded example's is its truth file by default."""
    info = {"path": str(source.source), **source.describe(), "comments": list(source.comments)}
    info["embedded_example"] = bool(embedded_example)
    if embedded_example:
        truth_file = example_truth_path(source.source)
        info["truth_file"] = str(truth_file)
        info["truth_arcsec"] = json.loads(truth_file.read_text(encoding="utf-8"))["truth_arcsec"]
    if truth is not None:
        info |= {"truth_file": truth["source"], "truth_arcsec": truth["truth_arcsec"]}
    return info


def term_meanings(result) -> dict[str, str]:
    """One-line meaning of each fitted or fixed term, from the catalog (kinds/catalog.py)."""
    problem = result.problem
    docs = {t.name: t.meaning for t in catalog(problem.model, problem.setup or "paper")}
    return {name: docs[name] for name in (*result.names, *problem.fixed) if name in docs}
