"""The several-night fit of ``isp-jax fit A.dat B.dat ...`` as one library call: :func:`run`.

The terms are shared by every night except ``per_night`` (default IA, IE), fitted per
night (:func:`isp_jax.selection.nights.fit_pooled`). The result's ``to_json()`` is the
folder's ``fit.json`` (:func:`isp_jax.selection.nights.pooled_json`, each night's model
files named); ``write(out)`` writes, replacing ``out`` whole: ``fit.json``, ``report.md``
and a self-contained ``report.html`` (:mod:`isp_jax.report.nights_report`) and, for each
night, the night's whole model (shared terms, then the night's own) as
``model_<k>_<name>.json`` (with its covariance: ``isp-jax apply`` and ``predict`` read
it) and as a TPOINT file ``model_<k>_<name>.mod`` (TPOINT's sigma convention; none with
drift terms). NOT TRUSTED (exit 3) when a term is not determined.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from isp_jax._arguments import check_option
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.modelfile import write_model
from isp_jax.errors import NotTrustedError
from isp_jax.io.modfile import tpoint_sigmas, write_mod
from isp_jax.models.tpoint.drift import split_drift
from isp_jax.outputs import atomic_write_json
from isp_jax.report.nights_report import write_pooled_report
from isp_jax.report.summary import table_summary
from isp_jax.runtime.persistent import enable_default_cache
from isp_jax.selection.nights import DEFAULT_PER_NIGHT, PooledFit, fit_pooled, pooled_json
from isp_jax.workflows._nights import check_nights_model, read_nights
from isp_jax.workflows.result import WorkflowResult

__all__ = ["run", "NightsFit"]


@dataclass(frozen=True)
class NightsFit(WorkflowResult):
    """A pooled fit of several nights (:func:`run`).

    Attributes:
        pooled: the :class:`~isp_jax.selection.nights.PooledFit`.
        runs: the nights' ``PointingRun``; ``sources`` their paths.
        fit_json: the folder's ``fit.json`` (each night's ``model_json``, ``model_file``).
        models: each night's whole model (a :class:`~isp_jax.apply.calibration.Calibration`).
        mod_sigmas: each night's TPOINT sigmas of its ``.mod`` file (None: no ``.mod``).
    """

    command: ClassVar[str] = "fit"

    pooled: PooledFit
    runs: tuple
    sources: tuple[str, ...]
    fit_json: dict
    models: tuple
    mod_sigmas: tuple

    def to_json(self) -> dict:
        return copy.deepcopy(self.fit_json)

    def render(self, folder: Path) -> None:
        """The nights' models, ``fit.json`` and the report."""
        for k, night in enumerate(self.fit_json["nights"]):
            write_model(folder / night["model_json"], self.models[k])
            model, name = self.models[k], night["model_file"]
            if name is not None:
                write_mod(folder / name, list(model.names), list(model.values),
                          self.mod_sigmas[k], caption=self.runs[k].caption,
                          n_obs=night["n_stars"],
                          rms_arcsec=self.pooled.sky_rms_arcsec)  # fmt: skip
        atomic_write_json(folder / "fit.json", self.fit_json)
        write_pooled_report(folder, self.fit_json)

    def summary(self, out: Path | None = None) -> dict:
        pooled, result = self.pooled, self.fit_json
        headline = (f"fit of {len(self.runs)} nights ({result['n_stars']} stars): "
                    f"{len(pooled.shared)} shared terms, per night "
                    f"{', '.join(pooled.per_night)}")  # fmt: skip
        stats = [{"label": "sky RMS", "value": pooled.sky_rms_arcsec, "unit": "arcsec"}]
        summary = table_summary("fit", headline, stats, out) | {
            "terms": _term_rows(result), "verdict": result["verdict"]}  # fmt: skip
        if out is not None:
            summary["report"] = str(Path(out) / "report.md")
        return summary

    def failure(self, out: Path | None = None) -> Exception | None:
        verdict = self.fit_json["verdict"]
        if verdict["trusted"]:
            return None
        where = "" if out is None else f"; results written to {out}"
        return NotTrustedError(f"NOT TRUSTED: {verdict['reasons'][0]}{where}")


def _term_rows(result: dict) -> list[dict]:
    """The summary's terms: the shared ones, then each night's own (``IA (night 2)``)."""
    rows = [{"name": n, "value": t["value"], "stderr": t["stderr"], "unit": t["unit"]}
            for n, t in result["shared_terms"].items()]  # fmt: skip
    for k, night in enumerate(result["nights"]):
        rows += [{"name": f"{n} (night {k + 1})", "value": t["value"], "stderr": t["stderr"],
                  "unit": t["unit"]} for n, t in night["terms"].items()]  # fmt: skip
    return rows


def _night_model(k: int, path, run, pooled: PooledFit, names) -> Calibration:
    """Night ``k``'s whole model (shared terms, then its own), its covariance included."""
    terms = pooled.terms(k)
    rows = 2 * sum(pooled.n_stars)  # the pooled fit's residuals and its degrees of freedom
    dof = rows - len(pooled.shared) - len(pooled.n_stars) * len(pooled.per_night)
    noise = {"sigma_arcsec": pooled.sigma_arcsec, "dof": dof, "statistic": "sky_rms",
             "n_residuals": rows, "population": None}  # fmt: skip
    return Calibration(
        kind="tpoint", setup=None, names=tuple(names), values=[terms[n] for n in names],
        covariance=pooled.night_covariance(k), mount=getattr(run, "mount", "altaz"),
        latitude_rad=float(getattr(run, "latitude_rad", 0.0)),
        statistics={"sigma_arcsec": pooled.sigma_arcsec, "sky_rms_arcsec": pooled.sky_rms_arcsec,
                    "n_obs": pooled.n_stars[k]},
        provenance={"source": str(path), "from": "isp-jax fit (several nights, pooled)",
                    "centres": dict(pooled.centres)},
        noise=noise,
    )  # fmt: skip


def run(
    sources: Sequence[str | os.PathLike],
    *,
    terms: str | None = None,
    per_night: str | Sequence[str] = "IA,IE",
    format: str | None = None,
    model: str | None = None,
    require_arcsec: float | None = None,
    compile_cache: bool = True,
) -> NightsFit:
    """Fit the pointing runs ``sources`` (several nights) as one model (module docstring).

    Args:
        sources: two or more TPOINT runs or MMT logs, one night each.
        terms: the model's TPOINT terms (``"IA,IE,..."``; default the mount's standard).
        per_night: the terms fitted per night (the others shared).
        format: the input format (detected by content when None).
        model: None or a kind with TPOINT's terms (``"tpoint"``).
        require_arcsec: a term counts as determined when its standard error is at most
            this (default 60 arcsec).

    Raises:
        InputError: a bad input or argument (a grid, a night given twice, ...).
    """
    check_option("require_arcsec", require_arcsec, command="fit")
    check_nights_model(model, terms, "fitted")
    if compile_cache:
        enable_default_cache()
    sources = tuple(os.fspath(p) for p in sources)
    runs = read_nights(sources, format)
    pooled = fit_pooled(runs, terms, per_night or DEFAULT_PER_NIGHT)
    result = pooled_json(pooled, sources, require_arcsec=require_arcsec or 60.0, runs=runs)
    n_total = sum(pooled.n_stars)
    n_params = len(pooled.shared) + len(runs) * len(pooled.per_night)
    models, sigmas = [], []
    for k, (path, night) in enumerate(zip(sources, result["nights"], strict=True)):
        every = {**result["shared_terms"], **night["terms"]}
        names = list(every)
        models.append(_night_model(k, path, runs[k], pooled, names))
        night["model_json"] = f"model_{k + 1}_{Path(path).stem}.json"
        if any(split_drift(n) for n in names):  # TPOINT's files have no drift terms
            night["model_file"] = None
            sigmas.append(None)
            continue
        sigmas.append(tpoint_sigmas([t["stderr"] for t in every.values()], n_total, n_params))
        night["model_file"] = f"model_{k + 1}_{Path(path).stem}.mod"
    return NightsFit(pooled=pooled, runs=tuple(runs), sources=sources, fit_json=result,
                     models=tuple(models), mod_sigmas=tuple(sigmas))  # fmt: skip
