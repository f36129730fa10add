"""The fit workflow, ``isp-jax fit`` as one library call: :func:`run` (and :func:`calibrate`).

The steps, in order (each a library function, :mod:`isp_jax.workflows._fit_steps`):

1. the input: a grid CSV, a TPOINT run or an MMT log (:func:`isp_jax.data.load_input`),
   a :class:`~isp_jax.data.Grid` or ``PointingRun`` already in memory, or none (the
   embedded SIMULATED example grid);
2. a pointing run's plan: the ``mask`` lines masked, ``terms="auto[:BASE]"`` resolved by
   its method (:func:`isp_jax.selection.auto.plan`);
3. the problem (:func:`isp_jax.build.build_problem`) and its least-squares fit
   (:func:`isp_jax.fitting.single.fit`);
4. ``reject=K`` (pointing runs): the stars beyond ``K`` popn SDs masked, the problem
   rebuilt and refitted;
5. the selection and the rejected stars recorded in the problem (the report lists them);
6. the plausibility verdict (:attr:`isp_jax.fitting.FitResult.verdict`) and, when a
   truth is known (``truth=``), each free term's difference from it in standard errors
   (:mod:`isp_jax.workflows.truth`).

:func:`run` returns a frozen :class:`CalibrationResult`: its ``to_json()`` is the
complete ``fit.json`` (built once, :mod:`isp_jax.workflows.fit_json`), the same whether
or not anything is written; ``write(out)`` writes the result folder (``fit.json``,
``report.md``/``.html``, the figures, ``model.json``), whole or not at all, through the
report renderers (:func:`isp_jax.report.fit_report.render_fit_folder`).
:func:`calibrate` is ``run`` then ``write`` (``isp_jax.calibrate``).

JAX's persistent compilation cache is turned on first (``compile_cache=True``; the folder
``$ISP_JAX_CACHE_DIR``, ``off`` disables it), as the command line does; when JAX is not
imported yet, at its import (a linear TPOINT fit is numpy throughout and never imports it).
"""

from __future__ import annotations

import copy
import functools
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

from isp_jax._arguments import check_path
from isp_jax.errors import NotConvergedError, NotTrustedError
from isp_jax.outputs import check_output_dir
from isp_jax.report.fit_report import render_fit_folder
from isp_jax.runtime.persistent import enable_default_cache
from isp_jax.workflows._fit_steps import (
    REFIT_PRIORS,
    check_numbers,
    fit_source,
    input_kind,
    load_source,
    model_of,
    plan_of,
    problem_options,
    recorded_setup,
    refit_prior_of,
    refresh_of,
    with_held,
)
from isp_jax.workflows.fit_json import FitNumbers, PointingNumbers, fit_numbers, pointing_numbers
from isp_jax.workflows.result import WorkflowResult
from isp_jax.workflows.truth import (
    read_truth,
    recorded_truth,
    truth_block,
    truth_differences,
    truth_of,
)

__all__ = [
    "run",
    "calibrate",
    "CalibrationResult",
    "REFIT_PRIORS",
    "read_truth",
    "recorded_truth",
    "recorded_setup",
    "truth_differences",
]


@dataclass(frozen=True)
class CalibrationResult(WorkflowResult):
    """What the fit workflow found (:func:`run`), and where it was written.

    Attributes:
        fit: the final :class:`~isp_jax.fitting.FitResult` (after rejection and refit;
            its problem carries the selection and the rejected stars in ``meta``).
        source: the input as fitted (a ``Grid``, or a ``PointingRun`` with the masked
            and rejected stars marked).
        selection: the ``terms="auto"`` selection (``selection.selection.Selection``) or None.
        rejected: the stars ``reject=K`` masked before the refit, or None.
        truth: the true terms (arcsec by name) the fit is compared with, or None.
        truth_source: where the truth came from (a file, the input's comments, given).
        embedded_example: the input is the embedded simulated example grid.
        truth_json: fit.json's ``truth`` block (values, source, differences), or None.
        out: the result folder, or None when nothing was written.
    """

    command: ClassVar[str] = "fit"

    fit: object
    source: object
    selection: object | None
    rejected: list | None
    truth: dict | None
    truth_source: str | None
    embedded_example: bool
    truth_json: dict | None = None
    out: Path | None = None

    @classmethod
    def of_fit(cls, fit, source, *, embedded_example: bool = False,
               truth: dict | None = None) -> CalibrationResult:  # fmt: skip
        """The result of a fit made elsewhere (``fit`` of ``source``); ``truth``: fit.json's
        ``truth`` block, or None."""
        values = None if truth is None else truth["truth_arcsec"]
        return cls(fit=fit, source=source, selection=None, rejected=None, truth=values,
                   truth_source=None if truth is None else truth["source"],
                   embedded_example=embedded_example, truth_json=truth)  # fmt: skip

    # ---------------------------------------------------------------- the numbers

    @functools.cached_property
    def pointing(self) -> PointingNumbers | None:
        """A pointing run's numbers beyond the fit (:mod:`isp_jax.workflows.fit_json`);
        None for a grid."""
        if self.source.source_kind == "grid":
            return None
        return pointing_numbers(self.fit, self.source)

    @functools.cached_property
    def numbers(self) -> FitNumbers:
        """Every number of the result folder (computed once, on first use)."""
        return fit_numbers(self.fit, self.source, embedded_example=self.embedded_example,
                           truth=self.truth_json, pointing=self.pointing)  # fmt: skip

    @property
    def fit_json(self) -> dict:
        """``fit.json`` (:meth:`to_json`)."""
        return self.to_json()

    def to_json(self) -> dict:
        """The complete ``fit.json``, whether or not anything is written (a copy)."""
        return copy.deepcopy(self.numbers.json)

    @property
    def verdict(self):
        """The plausibility verdict of the fit (:mod:`isp_jax.fitting.verdict`)."""
        return self.fit.verdict

    @property
    def trusted(self) -> bool:
        """The fit converged and its verdict is trusted (the CLI exits 0 exactly then)."""
        return bool(self.fit.converged and self.fit.verdict.trusted)

    # ---------------------------------------------------------------- the folder

    def render(self, folder: Path) -> None:
        """The result folder's files (:func:`isp_jax.report.fit_report.render_fit_folder`)."""
        render_fit_folder(folder, self)

    def written_to(self, out: Path) -> CalibrationResult:
        """This result, recording the folder it was written to (its numbers kept)."""
        done = replace(self, out=Path(out))
        done.__dict__.update({k: v for k, v in self.__dict__.items()
                              if k in ("pointing", "numbers")})  # fmt: skip
        return done

    @property
    def report(self) -> Path | None:
        """``out/report.md``, or None when nothing was written."""
        return None if self.out is None else self.out / "report.md"

    def files(self) -> list[Path]:
        """The files written to ``out`` (sorted; empty when nothing was written)."""
        if self.out is None:
            return []
        return sorted(p for p in self.out.iterdir() if p.is_file())

    def summary(self, out: Path | None = None) -> dict:
        """The terminal summary (:func:`isp_jax.report.summary.fit_summary`)."""
        from isp_jax.report.summary import fit_summary  # lazy: --quiet builds no summary

        return fit_summary(self.numbers.json, out)

    def failure(self, out: Path | None = None) -> Exception | None:
        """NotConvergedError or NotTrustedError (exit 3), naming the folder; None when fine."""
        where = "" if out is None else f"; results written to {out}"
        if not self.fit.converged:
            return NotConvergedError(f"{self.fit.message}{where}", self.fit)
        if not self.verdict.trusted:
            reasons = "; ".join(self.verdict.reasons)  # said here too: --quiet prints no summary
            return NotTrustedError(f"the result is NOT TRUSTED ({reasons}){where}", self.fit)
        return None


def run(
    source=None,
    *,
    format: str | None = None,
    model: str | None = None,
    setup="paper",
    free: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    terms: str | Sequence[str] | None = None,
    score: str = "loo",
    harmonic_order: int = 8,
    harmonic_products: bool = True,
    reject: float | None = None,
    mask: str | Sequence[int] | None = None,
    robust: str | None = None,
    sigma_arcsec: float | None = None,
    require_arcsec: float | None = None,
    solver: str = "lm",
    max_steps: int | None = None,
    truth: str | os.PathLike | Mapping[str, float] | None = None,
    from_model=None,
    refit: str | Sequence[str] | None = None,
    prior_from_model: bool = False,
    refit_prior: str | None = None,
    refit_harmonics: str | None = None,
    compile_cache: bool = True,
) -> CalibrationResult:
    """Fit an error model to a measured grid or a pointing run, as ``isp-jax fit`` does; nothing
    is written (``result.write(out)`` writes the folder).

    Args:
        source: a grid CSV / TPOINT run / MMT log path, a ``Grid`` or ``PointingRun``,
            or None for the embedded SIMULATED example grid.
        format: the input format of a path (:data:`isp_jax.data.INPUT_FORMATS`; detected).
        model: ``"kinematic"``, ``"paper"`` or ``"tpoint"``; default
            the registry's default kind of the input (:func:`isp_jax.kinds.default_kind`:
            kinematic for grids, tpoint for pointing runs).
        setup: the gimbal of a grid (built-in name, TOML file or ``Setup``).
        free, fixed: the terms to fit, and terms held at values (arcsec by name).
        terms: TPOINT terms of a pointing run (``"IA,IE,..."`` or a list; ``=NAME`` holds
            one at 0), or a method (:mod:`isp_jax.selection.model_plan`): ``"smooth"``
            (the regularised sky model), ``"fdr"`` (staged FDR selection), ``"stepwise"``
            (stepwise selection by ``score``), ``"auto"`` (the sky model where REML's test
            finds harmonics, else the standard terms), each optionally ``":IA,IE"`` (the
            selections' base), over the standard terms and harmonics up to
            ``harmonic_order``.
        reject: pointing runs: mask the stars beyond ``reject`` popn SDs and refit.
        mask: pointing runs: the file lines (1-based) to mask.
        robust, sigma_arcsec, require_arcsec, solver, max_steps: as
            :func:`isp_jax.fitting.single.fit` and :func:`isp_jax.build.build_problem`.
        truth: the true terms to compare with: a JSON file (``{"name": arcsec}`` or
            ``{"truth_arcsec": {...}}``), a mapping, or ``"auto"``: the truth the input's
            comment lines record (``isp-jax simulate`` writes ``truth_arcsec=``). The
            embedded example is compared with its own truth file by default.
        from_model, refit, prior_from_model: refresh a saved TPOINT-term model (a path
            to a ``model.json`` or ``.mod``, or a loaded model) on a pointing run: the
            ``refit`` terms (default IA, IE; IH, ID equatorial) are fitted, every other term
            is held at the model's value, or fitted with the model's covariance as a
            Gaussian prior (:func:`isp_jax.pointing.refresh.refresh_from_model`), the
            default when the model carries a covariance; ``refit_prior``: ``"model"`` (the
            prior; ``prior_from_model=True`` says the same), ``"integrated"`` or ``"drift"``
            (the prior scaled by the night's drift, averaged over its posterior or at its
            maximum likelihood, :mod:`isp_jax.pointing.prior_scale`), ``"none"`` (hold), or
            None (``"auto"``: ``"integrated"`` when the model carries a covariance);
            ``fixed`` holds further terms. ``refit_harmonics``:
            a carried sky model's harmonics, ``"scale"`` (default: their scale ``rho``
            refitted with the refreshed terms, :mod:`isp_jax.selection.persistence`) or
            ``"hold"`` (at the model's values).
        compile_cache: turn on JAX's persistent compilation cache first.

    Raises:
        InputError: a bad input or argument (the message names the argument).
    """
    check_numbers(max_steps=max_steps, require_arcsec=require_arcsec,
                  harmonic_order=harmonic_order, sigma_arcsec=sigma_arcsec, mask=mask,
                  source=source, reject=reject)  # fmt: skip
    if compile_cache and "jax" in sys.modules:  # else turned on by JAX's import (isp_jax)
        enable_default_cache()
    embedded = source is None
    source = load_source(source, format, setup)
    kind = input_kind(source)
    model = model_of(model, kind, terms)
    the_truth, truth_source = truth_of(truth, source, embedded)
    plan = plan_of(source, kind, model, terms, mask, reject, score, harmonic_order,
                   harmonic_products)  # fmt: skip
    source = source if plan is None else plan.run
    options = problem_options(kind, model, setup, free, with_held(fixed, plan), sigma_arcsec,
                              None if plan is None else plan.terms)  # fmt: skip
    prior = refit_prior_of(refit_prior, prior_from_model)
    refresh = refresh_of(source, kind, model, from_model, refit, prior, terms, free,
                         fixed, sigma_arcsec, refit_harmonics)  # fmt: skip
    fit_options = {"solver": solver, "robust": robust, "require_arcsec": require_arcsec}
    if max_steps is not None:
        fit_options["max_steps"] = max_steps

    def replan(run):  # --reject: the method redone on the kept stars (scores on the same stars)
        again = plan_of(run, kind, model, terms, None, reject, score, harmonic_order,
                        harmonic_products)  # fmt: skip
        return again, problem_options(kind, model, setup, free, with_held(fixed, again),
                                      sigma_arcsec, again.terms)  # fmt: skip

    result, source, rejected = fit_source(source, options, fit_options, plan, reject, refresh,
                                          replan)  # fmt: skip
    # the embedded example's own truth (not asked for) is of the chain: no check for it
    truth_json = truth_block(result, the_truth, truth_source, checked=truth is not None)
    return CalibrationResult(
        fit=result, source=source, selection=None if plan is None else plan.selection,
        rejected=rejected, truth=the_truth, truth_source=truth_source,
        embedded_example=embedded, truth_json=truth_json,
    )  # fmt: skip


def calibrate(source=None, *, out: str | os.PathLike | None = None, **options) -> CalibrationResult:
    """Fit as ``isp-jax fit`` does (:func:`run`, the same keywords) and, with ``out=DIR``,
    write the result folder (replaced whole; see :mod:`isp_jax.outputs`).

    ``out`` is checked before any work (a fit must not be lost to it).

    Raises:
        InputError: a bad input or argument (the message names the argument).
    """
    if out is None:
        return run(source, **options)
    # before any work: a fit must not be lost to its folder
    target = check_output_dir(check_path("out", out))
    result = run(source, **options)
    return result.written_to(result.write(target))
