"""``--terms smooth``, ``--terms fdr`` and ``--terms auto``: a pointing run's model by method.

:func:`method_plan` runs one method of :mod:`isp_jax.selection.choice` on a run's fitted
stars and says what to fit:

- ``fdr``: the staged FDR term list (free terms, a TPOINT model like any other);
- ``smooth``: the regularised sky model (:mod:`isp_jax.selection.sky_model`). Its standard
  terms are free; its harmonics are held at their posterior means, so the fit of the
  standard terms with them held is the sky model's own solution (the standard terms are
  unpenalised, so their least-squares fit given the harmonics is the joint one), and
  ``model.json`` and ``model.mod`` carry every harmonic as a TPOINT term. The stars it
  clipped are masked. Its coefficients are shrunk toward 0 by the prior, which the report
  says. The record keeps the standard terms' least-squares values on the same stars
  without the harmonics (``"standard_terms_without_harmonics"``, carried into
  ``model.json``'s statistics: a refresh scales the harmonics between the two,
  :mod:`isp_jax.selection.persistence`);
- ``auto``: the sky model where REML's test finds harmonics beyond the standard terms,
  else the standard terms (:func:`~isp_jax.selection.choice.fit_auto`), by the sky
  model's weight (``"smooth_weight"``): 1, the sky model as ``smooth`` (``"chosen":
  "smooth"``); 0, the standard terms themselves (``"standard"``: no evidence of
  harmonics); between, the harmonics held at their posterior means scaled by the weight
  and the standard terms fitted given them (``"average"``). ``"structure_test"`` records
  REML's test on all the stars (its p-value by simulation on the run's design).

Each plan records, in ``meta["sky_model"]`` (fit.json ``"sky_model"``), the procedure's
nested leave-one-out and leave-block-out RMS beside the standard terms' on the same stars.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from isp_jax.io.tpoint_file import PointingRun
from isp_jax.outputs import json_number
from isp_jax.runtime.blas_threads import single_blas_thread
from isp_jax.selection import choice, sky_model
from isp_jax.selection.selection import loo_errors, paired_comparison

__all__ = ["MethodPlan", "method_plan"]


@dataclass(frozen=True)
class MethodPlan:
    """What to fit: the (masked) run, the free terms, the held terms' values, the record."""

    run: PointingRun
    terms: tuple[str, ...]
    fixed: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)


def _procedure(method: str):
    return choice.fit_auto if method == "auto" else choice.METHODS[method]


def _scores(data, method: str) -> dict:
    """The procedure's nested LOO and leave-block-out, and the standard terms' on the same
    stars; each star's squared errors of both LOOs and their paired comparison
    (:func:`isp_jax.selection.selection.paired_comparison`)."""
    stars = np.arange(data.n_stars)
    procedure = _procedure(method)
    nested = choice.nested_loo_errors(data, procedure, desc=f"--terms {method}: nested LOO")
    standard = loo_errors(data.matrix(data.standard, stars), data.y)
    paired = {k: json_number(v) for k, v in paired_comparison(nested, standard).items()}
    return paired | {
        "nested_loo_rms_arcsec": float(np.sqrt(nested.mean())),
        "standard_loo_rms_arcsec": float(np.sqrt(standard.mean())),
        "nested_loo_errors_arcsec2": [float(e) for e in nested],
        "standard_loo_errors_arcsec2": [float(e) for e in standard],
        "leave_block_out_rms_arcsec": choice.leave_block_out(data, procedure),
        "standard_leave_block_out_rms_arcsec": choice.leave_block_out(data, choice.fit_standard),
        "blocks": choice.BLOCKS,
    }  # fmt: skip


def _smooth(run, data, info) -> tuple[PointingRun, tuple, dict, dict]:
    """The smooth fit's free terms, held harmonics, masked run and record."""
    fit, kept = info["fit"], info["kept"]
    used = np.flatnonzero(~np.asarray(run.masked, bool))
    clipped = used[~kept]
    masked = run.masked.copy()
    masked[clipped] = True
    lines = [int(run.lines[i]) for i in clipped] if len(run.lines) == run.n_obs else []
    h = fit.hyper
    record = {
        "decay_azimuth": h.decay_az, "decay_elevation": h.decay_el, "tau_arcsec": h.tau_arcsec,
        "sigma_arcsec": h.sigma_arcsec, "reml_log_likelihood": h.log_likelihood,
        "effective_terms": fit.effective_terms, "loo_rms_arcsec": fit.loo_rms_arcsec,
        # the posterior SD of the fitted offsets at the stars, sigma^2 H_ii: the model's band
        "posterior_sd_at_stars_arcsec": h.sigma_arcsec * float(
            np.sqrt(np.mean(fit.hat_diag[:, 0] + fit.hat_diag[:, 2]))),
        "n_harmonics": len(data.harmonics), "shrunk": True,
        "clip_sigma": sky_model.clip_sigma(data.n_stars),
        "clipped": [{"index": int(i), "line": line} for i, line in
                    zip(clipped, lines or [None] * len(clipped), strict=True)],
    }  # fmt: skip
    # the standard terms by least squares on the same stars without the harmonics: what a
    # refresh's scale of the harmonics moves them back to (isp_jax.selection.persistence)
    stars = np.flatnonzero(kept)
    alone = np.linalg.lstsq(data.matrix(data.standard, stars), data.y[data.rows(stars)],
                            rcond=None)[0]  # fmt: skip
    record["standard_terms_without_harmonics"] = dict(zip(data.standard, map(float, alone),
                                                          strict=True))  # fmt: skip
    held = {n: float(v) for n, v in zip(data.harmonics, fit.c, strict=True)}
    return dataclasses.replace(run, masked=masked), data.standard, held, record


def method_plan(
    run: PointingRun, method: str, *, base: Sequence[str] | None = None,
    held: Sequence[str] = (), order: int = 8, score: bool = True,
) -> MethodPlan:  # fmt: skip
    """The plan of ``method`` (a word of :data:`isp_jax.selection.auto.METHOD_WORDS`) on
    ``run`` (module docstring).

    ``base``: the selections' forced terms; ``held``: terms held at 0 (left out of every
    method); ``score``: compute the out-of-sample scores (nested LOO: n fits of the
    procedure).
    """
    # the choice and its scores are many small eigendecompositions: one BLAS thread each
    with single_blas_thread():
        return _plan(run, method, base, held, order, score)


def _plan(run, method, base, held, order, score) -> MethodPlan:
    data = choice.run_data(run, base=base, order=order, exclude=held)
    stars = np.arange(data.n_stars)
    record = {"method": method}
    chosen = method
    if method == "auto":
        _, info = choice.fit_auto(data, stars)
        # the sky model (weight 1), the standard terms (0: no evidence of harmonics), or
        # between the two
        chosen = {0.0: "standard", 1.0: "smooth"}.get(info["weight"], "average")
        test = sky_model.structure_test(
            data.matrix(data.standard, stars),
            data.matrix(data.harmonics, stars),
            sky_model.harmonic_orders(data.harmonics),
            data.y,
            decomposition=info["decomposition"],  # the same stars' as the weight's
            null=data.null_ratios,
        )
        record |= {"smooth_weight": info["weight"], "structure_test": test.to_json()}
    else:
        _, info = choice.METHODS[chosen](data, stars)
    record["chosen"] = chosen
    fixed, out_run = {}, run
    if method == "auto" and chosen == "average":
        out_run, terms, fixed, record["smooth"] = _smooth(run, data, info)
        fixed = {n: v * info["weight"] for n, v in fixed.items()}
    elif chosen == "smooth":
        out_run, terms, fixed, record["smooth"] = _smooth(run, data, info)
    elif chosen == "standard":
        terms = data.standard
    else:
        terms = tuple(info["selection"].names)
        record["selected_terms"] = list(terms)
        if chosen == "fdr":
            record["fdr"] = {"q": info["selection"].q, "path": info["selection"].path}
    if score:
        record |= _scores(data, method)
    fixed |= {h: 0.0 for h in held}
    return MethodPlan(out_run, tuple(terms), fixed, record)
