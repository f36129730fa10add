"""The ``isp-jax apply`` folder: a saved calibration checked on new data, without refitting.

:func:`render_apply` writes the folder of an :class:`isp_jax.workflows.apply.ApplyResult`
into a (staged, empty) folder (:func:`apply_json` is its ``apply.json``): ``residuals.csv``,
the figures
(grids: the residual maps of the saved model and, before it, of the ideal gimbal; runs:
the residuals against both coordinates), ``apply.json`` and ``report.md`` /
``report.html``: the before/after statistics (before: observed minus the ideal gimbal,
no correction; after: observed minus the saved model), the forecast check of the night
against the model's predictive distribution (:mod:`isp_jax.apply.forecast`) and, with a
baseline, the drift of every term in sigma and
the verdict (:func:`isp_jax.apply.drift.compare`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.apply.residuals import write_residuals
from isp_jax.kinds import mount_of
from isp_jax.outputs import atomic_write_json, atomic_write_text
from isp_jax.report.fit_report import fmt
from isp_jax.report.html import markdown_to_html
from isp_jax.report.plot_common import command_label
from isp_jax.report.plot_grid import plot_residual_maps
from isp_jax.report.plot_pointing import plot_residuals_vs_axes

__all__ = ["render_apply", "apply_json", "figure_files", "drift_lines", "forecast_lines",
           "AFTER_TITLE", "BEFORE_TITLE"]  # fmt: skip

AFTER_TITLE = "residual of the saved model (not refitted)"
BEFORE_TITLE = "readout minus the ideal gimbal (no correction)"


def figure_files(source) -> dict[str, str]:
    """The figures of the folder: title -> file name (a grid's maps, a run's residuals)."""
    if source.source_kind == "grid":
        return {f"Before: {BEFORE_TITLE}, arcsec": "before_maps.svg",
                f"After: {AFTER_TITLE}, arcsec": "residual_maps.svg"}  # fmt: skip
    return {f"After: {AFTER_TITLE}, against both coordinates": "residuals_vs_axes.svg"}


def _figures(evaluation, source, stage: Path) -> None:
    table = evaluation.table
    if source.source_kind == "grid":
        first, second = list(source.commands)[:2]
        x, y = np.degrees(source.commands[first]), np.degrees(source.commands[second])
        after = {c: table[f"residual_{c}_arcsec"] for c in ("az", "el")
                 if np.any(np.isfinite(table[f"residual_{c}_arcsec"]))}  # fmt: skip
        problem = evaluation.problem
        raw = np.asarray(problem.residuals(np.zeros(len(problem.names))))
        channels, used = np.asarray(problem.channels), np.asarray(problem.mask) > 0
        before = {c: np.where(used[channels == c], raw[channels == c], np.nan) for c in after}
        labels = (command_label(first), command_label(second))
        plot_residual_maps(x, y, before, stage / "before_maps.svg", labels=labels,
                           what=BEFORE_TITLE)  # fmt: skip
        plot_residual_maps(x, y, after, stage / "residual_maps.svg", labels=labels,
                           what=AFTER_TITLE)  # fmt: skip
        return
    r_az = np.nan_to_num(table["residual_az_sky_arcsec"])
    r_el = np.nan_to_num(table["residual_el_arcsec"])
    plot_residuals_vs_axes(source.obs_az, source.obs_el, r_az, r_el,
                           stage / "residuals_vs_axes.svg", masked=source.masked,
                           labels=mount_of(source).labels)  # fmt: skip


def _table(header, rows) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _statistics_lines(statistics: dict, model) -> list[str]:
    rows = []
    for ch, stages in statistics["residuals"].items():
        for stage in ("before", "after"):
            if stage in stages:
                st = stages[stage]
                rows.append([ch, stage, *(fmt(st.get(k), 3) for k in ("mean", "rms", "max",
                                                                     "min"))])  # fmt: skip
    lines = ["## Before and after (arcsec)", "",
             "Before: observed minus the ideal gimbal (no correction). After: observed minus "
             "the saved model at its values, nothing refitted.", ""]  # fmt: skip
    lines += _table(["channel", "stage", "mean", "rms", "max", "min"], rows) + [""]
    check = statistics.get("check")
    if check is not None:
        lines += forecast_lines(check)
    note = model.statistics.get("covariance_note")
    if note:
        lines += [f"Note: {note}.", ""]
    return lines


def forecast_lines(check: dict) -> list[str]:
    """The report section of the new-night check (:func:`isp_jax.apply.forecast.forecast_check`)."""
    lines = ["## Forecast check", "", f"**Check: {check['verdict']}**: {check['reason']}.", ""]
    test = check.get("test")
    if test is None:
        return lines
    lines += ["The model forecasts the night's residuals as Gaussian with covariance "
              "C = J Σθ Jᵀ + σ² I (its terms' covariance through the Jacobian, and the noise "
              f"it carries: {check['noise']['statistic']}, σ = "
              f"{check['noise']['sigma_arcsec']:.4g} arcsec, dof {check['noise']['dof']}). "
              f"Test: Q = rᵀ C⁻¹ r over the {test['n']} measured residuals, null law "
              f"{test['null']}; one-sided, false-alarm rate α = {check['alpha']:g}.",
              ""]  # fmt: skip
    rows = [[ch, str(c["n"]), fmt(c["rms_arcsec"], 3), fmt(c["predicted_rms_arcsec"], 3)]
            for ch, c in check["channels"].items()]  # fmt: skip
    rows.append(["all", str(test["n"]), fmt(check["observed_rms_arcsec"], 3),
                 fmt(check["predicted_rms_arcsec"], 3)])  # fmt: skip
    return lines + _table(["channel", "n", "observed RMS", "predicted RMS"], rows) + [""]


def drift_lines(drift) -> list[str]:
    """The report section of a :class:`isp_jax.apply.drift.Drift`."""
    lines = ["## Drift against the baseline", "", f"**Verdict: {drift.verdict}**: {drift.reason}.",
             "", "Drift = current minus baseline; sigma from both covariances (independent "
             "calibrations).", ""]  # fmt: skip
    rows = [[n, fmt(b, 3), fmt(c, 3), fmt(d, 3), fmt(s, 3), fmt(z, 2)]
            for n, b, c, d, s, z in zip(drift.names, drift.baseline, drift.current, drift.drift,
                                        drift.sigma, drift.z, strict=True)
            if b or c]  # fmt: skip
    header = ["term", "baseline", "current", "drift", "sigma", "drift / sigma"]
    return lines + _table(header, rows) + [""]


def apply_json(result) -> dict:
    """``apply.json`` of an :class:`~isp_jax.workflows.apply.ApplyResult`: the header, the
    statistics, the forecast check, the figures and, with a baseline, the drift."""
    out = dict(result.header) | dict(result.evaluation.statistics) | {"check": result.check}
    out["figures"] = figure_files(result.source)
    if result.drift is not None:
        out["drift"] = result.drift.to_json()
        out["baseline"] = result.header.get("baseline")
    return out


def render_apply(result, folder) -> None:
    """``residuals.csv``, the figures, ``apply.json``, ``report.md`` and ``report.html`` of
    ``result`` (:class:`~isp_jax.workflows.apply.ApplyResult`) into ``folder``."""
    folder, header, model = Path(folder), result.header, result.model
    write_residuals(folder / "residuals.csv", result.evaluation.table,
                    (f"isp-jax apply {header['model']} {header['source']}",))  # fmt: skip
    _figures(result.evaluation, result.source, folder)
    out = apply_json(result)
    lines = ["# isp-jax apply report", "",
             f"- model: `{header['model']}` ({model.kind}, {len(model.names)} free terms)",
             f"- data: `{header['source']}`", ""]  # fmt: skip
    lines += _statistics_lines(out, model)
    if result.drift is not None:
        lines += drift_lines(result.drift)
    lines += ["## Figures", ""]
    for title, name in out["figures"].items():
        lines += [f"{title}:", "", f"![{title}]({name})", ""]
    markdown = "\n".join(lines)
    atomic_write_text(folder / "report.md", markdown)
    page = markdown_to_html(markdown, title="isp-jax apply report", base_dir=folder)
    atomic_write_text(folder / "report.html", page)
    atomic_write_json(folder / "apply.json", out)
