"""The fit report: ``fit.json``, ``report.md``, ``report.html`` and the figures of a fit.

:func:`render_fit_folder` writes, into one folder (the staging folder of
:func:`isp_jax.outputs.staged_output_dir`, so nothing partial is left if anything
fails), what the fit workflow computed (:mod:`isp_jax.workflows.fit_json`):

- ``fit.json``: as built by :mod:`isp_jax.workflows.fit_json` (the one builder);
- ``report.md``: the input and its provenance, the model and setup, the
  convergence status, the Table 2 comparison (before / η-only / full fit), the
  fitted terms with units and standard errors, the terms dropped from the
  default free set (``fit.json`` ``"dropped_terms"``), the identifiability verdict
  and the figures;
- ``report.html``: the same Markdown through :func:`markdown_to_html`, a small
  converter for exactly the subset written here (headings, paragraphs, lists,
  tables, images, code), which escapes all text;
- the figures, SVG drawn here: a grid's maps (:mod:`isp_jax.report.plot_grid`), a run's
  residuals (:mod:`isp_jax.report.pointing`), and both kinds' correlation and envelope
  figures (:mod:`isp_jax.report.plot_model`).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from isp_jax.outputs import atomic_write_json, atomic_write_text
from isp_jax.report.calibration import calibration_outputs
from isp_jax.report.html import markdown_to_html
from isp_jax.report.plot_common import command_label
from isp_jax.report.plot_grid import plot_azimuth_compensation, plot_residual_maps
from isp_jax.report.plot_model import plot_correlation
from isp_jax.report.pointing import render_pointing
from isp_jax.units import ARCSEC_PER_DEG

__all__ = [
    "PAPER_TABLE2_DEG",
    "write_fit_report",
    "render_fit_folder",
    "render_markdown",
    "markdown_to_html",
    "grid_figures",
]

#: The paper's Table 2 (azimuth, degrees; variance in (°)²): before and after η-only.
PAPER_TABLE2_DEG = {
    "before": {"mean": -0.1703, "variance": 0.1379, "max": 0.6935, "min": -1.5610},
    "eta_only": {"mean": -0.1674, "variance": 0.0492, "max": 0.2496, "min": -0.5880},
}

STAGE_TITLES = {"before": "before", "eta_only": "η-only (eq. 34)", "after": "full fit"}
CHANNEL_TITLES = {"az": "Azimuth", "el": "Elevation"}
STATISTICS = ("mean", "variance", "max", "min", "rms")


# ---------------------------------------------------------------- number text


def fmt(x, digits: int = 4) -> str:
    """``x`` to ``digits`` decimals, or an em dash when missing / not finite."""
    if x is None or not math.isfinite(float(x)):
        return "—"
    return f"{float(x):.{digits}f}"


def fmt_sig(x, sig: int = 4) -> str:
    """``x`` to ``sig`` significant digits (plain notation for ordinary magnitudes)."""
    if x is None or not math.isfinite(float(x)):
        return "—"
    return f"{float(x):.{sig}g}"


def stat_in_deg(name: str, value: float) -> float:
    """A Table 2 statistic in arcsec (variance arcsec²) converted to degrees ((°)²)."""
    power = 2 if name == "variance" else 1
    return value / ARCSEC_PER_DEG**power


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


# ---------------------------------------------------------------- sections


def _input_section(provenance: dict) -> list[str]:
    lines = ["## Input", ""]
    if provenance.get("embedded_example"):
        lines += [
            "**This is the embedded example grid: it is SIMULATED, not a measurement.** "
            f"Its true error terms are in `{provenance.get('truth_file')}`.",
            "",
        ]
    lines += [
        f"- file: `{provenance.get('path')}` (format `{provenance.get('format')}`)",
        f"- poses: {provenance.get('n_poses')}, measured readouts: {provenance.get('n_used')}",
    ]
    comments = [c for c in provenance.get("comments", ()) if c.strip()]
    if comments:
        # Each comment keeps its '#': a comment that starts with a code fence cannot close
        # the block (a closing fence must begin the line), so nothing breaks out of it.
        lines += ["", "Provenance (the file's comment lines):", "", "```"]
        lines += [f"# {c}" for c in comments] + ["```"]
    return lines + [""]


def _verdict_section(fit_json: dict) -> list[str]:
    """The plausibility verdict (:mod:`isp_jax.fitting.verdict`), first in the report."""
    verdict = fit_json.get("verdict")
    if verdict is None:
        return []
    if verdict["trusted"]:
        said = ((fit_json.get("identifiability") or {}).get("determined") or {}).get("text", "")
        return ["## Verdict", "", f"**Trusted.** {said[:1].upper()}{said[1:]}.", ""]
    lines = ["## Verdict", "", "**NOT TRUSTED: do not use these numbers before reading why.**", ""]
    return lines + [f"- {reason}" for reason in verdict["reasons"]] + [""]


def _model_section(fit_json: dict) -> list[str]:
    return [
        "## Model",
        "",
        f"- model: `{fit_json.get('model')}`, setup: `{fit_json.get('setup')}`",
        f"- solver: `{fit_json.get('solver')}`, robust loss: `{fit_json.get('robust') or 'none'}`",
        f"- measured residuals minus free terms (dof): {fit_json.get('dof')}",
        "",
    ]


def _convergence_section(fit_json: dict) -> list[str]:
    steps, message = fit_json["iterations"], fit_json.get("message") or ""
    if fit_json["converged"]:
        text = f"The fit converged after {steps} iterations."
        text += "" if message == "converged" else f" ({message})"
        return ["## Convergence", "", text, ""]
    return [
        "## Convergence",
        "",
        f"**The fit did NOT converge** (stopped after {steps} iterations): {message}.",
        "",
        "The numbers below are those of the last iterate; do not use them.",
        "",
    ]


def _table2_rows(stages: dict, to_deg: bool) -> list[list[str]]:
    rows = []
    for stat in STATISTICS:
        unit = stages[next(iter(stages))]["unit"]
        if to_deg:
            label = f"{stat} ({'(°)²' if stat == 'variance' else '°'})"
            cells = [fmt(stat_in_deg(stat, stages[s][stat]), 4) for s in stages]
        else:
            label = f"{stat} ({unit}{'²' if stat == 'variance' else ''})"
            cells = [fmt(stages[s][stat], 2) for s in stages]
        rows.append([label, *cells])
    return rows


def _paper_rows(stages: dict) -> list[list[str]]:
    rows = []
    for stat in ("mean", "variance", "max", "min"):
        label = f"{stat} ({'(°)²' if stat == 'variance' else '°'})"
        cells = [fmt(stat_in_deg(stat, stages[s][stat]), 4) for s in ("before", "eta_only")]
        paper = [fmt(PAPER_TABLE2_DEG[s][stat], 4) for s in ("before", "eta_only")]
        rows.append([label, cells[0], paper[0], cells[1], paper[1]])
    return rows


_GRID_STATS_TEXT = (
    "Statistics of each channel's residual over the measured poses: `before` is the raw "
    "readout, `η-only` the readout minus the η prediction of eq. 34 (the paper's "
    "compensation; eq. 34 has no elevation part), `full fit` the residual of this fit. "
    "Variance is the population variance (divide by n)."
)
_SKY_STATS_TEXT = (
    "Statistics of the on-sky residuals (azimuth: dA cos E) over the fitted stars: `before` "
    "is the raw offset (observed minus encoder), `full fit` the residual of this fit. "
    "Variance is the population variance (divide by n)."
)


def _table2_section(fit_json: dict) -> list[str]:
    residuals = fit_json["residuals"]
    is_grid = any("eta_only" in stages for stages in residuals.values())
    title = "Compensation (the paper's Table 2)" if is_grid else "Residual statistics"
    lines = [f"## {title}", "", _GRID_STATS_TEXT if is_grid else _SKY_STATS_TEXT, ""]
    for channel, stages in residuals.items():
        header = ["statistic"] + [STAGE_TITLES.get(s, s) for s in stages]
        lines += [f"### {CHANNEL_TITLES.get(channel, channel)}", ""]
        lines += _table(header, _table2_rows(stages, to_deg=False)) + [""]
        if is_grid:
            lines += _table(header, _table2_rows(stages, to_deg=True)) + [""]
        if channel == "az" and {"before", "eta_only"} <= set(stages):
            lines += ["Beside the paper's Table 2 (azimuth, degrees):", ""]
            head = ["statistic", "before", "paper before", "η-only", "paper η-only"]
            lines += _table(head, _paper_rows(stages)) + ["", _eta_only_note(stages), ""]
    return lines


def _eta_only_note(stages: dict) -> str:
    """Why this grid's η-only variance differs from the paper's (Table 2)."""
    here = stat_in_deg("variance", stages["eta_only"]["variance"])
    paper = PAPER_TABLE2_DEG["eta_only"]["variance"]
    rms = math.sqrt(paper)
    return (
        f"Why the η-only variance is {fmt(here, 4)} (°)² here and {paper:g} (°)² in the paper: "
        "eq. 34 removes the η that the counter-rotated platform makes; what the paper had "
        f"left, {rms:.2f}° RMS about the mean, is the scatter of its own measurements, which "
        "no plausible error term of the model reproduces (its data are not published). This "
        "grid's η-only residual is its error terms and readout noise without η: its mean "
        "(a constant offset, which the variance does not count) plus what the full fit "
        'removes. The embedded Table 2 imitation (`ij.example_grid_path("paper_table2")`) '
        "adds 0.2° of noise per readout to stand in for the paper's scatter."
    )


def _stderr_note(fit_json: dict) -> str:
    variance = fit_json.get("residual_variance")
    note = (
        "Standard errors are from the Jacobian of the whitened residuals at the solution, "
        "scaled by the residual variance χ²/dof"
    )
    if variance and fit_json.get("sigma_stated"):
        note += (
            f" = {fmt_sig(variance)}: the residuals scatter {math.sqrt(variance):.3g} times "
            "the stated σ."
        )
    elif variance:  # no σ given: the weights are 1 arcsec, the scatter is the data's own
        note += (
            f" = {fmt_sig(variance)} (no σ was stated: each readout weighs as 1 arcsec, so the "
            "residuals' own scatter sets the standard errors)."
        )
    else:
        note += "."
    if all(p["stderr"] is None for p in fit_json["parameters"].values()):
        note += " **No standard errors are reported** (see Identifiability)."
    return note


def _free_rows(fit_json: dict, meanings: dict, truth: dict | None) -> list[list[str]]:
    rows = []
    for name, p in fit_json["parameters"].items():
        if not p["free"]:
            continue
        row = [f"`{name}`", fmt(p["value"], 2), fmt(p["stderr"], 2), p["unit"]]
        if truth is not None:
            true = truth.get(name, 0.0)
            pull = (p["value"] - true) / p["stderr"] if p["stderr"] else None
            row += [fmt(true, 1), fmt(pull, 2)]
        rows.append(row + [meanings.get(name, "")])
    return rows


def _parameters_section(fit_json: dict, meanings: dict, truth: dict | None = None) -> list[str]:
    lines = ["## Fitted terms", "", _stderr_note(fit_json), ""]
    header = ["term", "value", "stderr", "unit"]
    if truth is not None:
        header += ["truth (simulated)", "(value − truth)/stderr"]
        lines += [
            "The input is simulated, so its true values are known: the last columns compare "
            "(the terms of the truth that are not free are absorbed by the free ones).",
            "",
        ]
    lines += _table([*header, "meaning"], _free_rows(fit_json, meanings, truth)) + [""]
    return lines + _fixed_lines(fit_json)


def _fixed_lines(fit_json: dict) -> list[str]:
    """One sentence listing the terms held fixed (those at 0 together)."""
    fixed = {n: p for n, p in fit_json["parameters"].items() if not p["free"]}
    if not fixed:
        return []
    parts = [f"`{n}` = {fmt(p['value'], 2)} {p['unit']}" for n, p in fixed.items() if p["value"]]
    zero = [f"`{n}`" for n, p in fixed.items() if not p["value"]]
    if zero:
        parts.append(f"{', '.join(zero)} at 0")
    return [f"Held fixed (not fitted): {'; '.join(parts)}.", ""]


STRONG_CORRELATION = 0.95


def strong_correlations(fit_json: dict, threshold: float = STRONG_CORRELATION) -> list[tuple]:
    """Pairs of free terms with ``|correlation| >= threshold``: ``(a, b, rho)``, largest first."""
    corr = fit_json.get("correlation") or {}
    names, matrix = corr.get("names") or [], corr.get("matrix")
    if matrix is None:
        return []
    pairs = [
        (names[i], names[j], matrix[i][j])
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if abs(matrix[i][j]) >= threshold
    ]
    return sorted(pairs, key=lambda p: -abs(p[2]))


def _identifiability_section(fit_json: dict) -> list[str]:
    ident = fit_json.get("identifiability") or {}
    verdict = ident.get("verdict", "")
    lines = ["## Identifiability", "", f"{verdict}.".replace("..", "."), ""]
    lines += [f"- {combo['text']}" for combo in ident.get("combinations", [])]
    if ident.get("suggestion"):
        lines += ["", f"Suggestion: {ident['suggestion']}."]
    pairs = strong_correlations(fit_json)
    if pairs:
        lines += [
            f"Nearly degenerate pairs (|correlation| ≥ {STRONG_CORRELATION}): the grid "
            "determines their combination much better than each term; their standard errors "
            "are large for that reason.",
            "",
        ]
        lines += [f"- `{a}` and `{b}`: correlation {rho:+.4f}" for a, b, rho in pairs]
    if "condition number" not in verdict:
        cond = ident.get("condition_number")
        lines += ["", f"Condition number of the column-scaled Jacobian: {fmt_sig(cond)}."]
    return lines + [""]


def _dropped_section(fit_json: dict) -> list[str]:
    """The candidates the grid could not separate, dropped from the default free set."""
    dropped = fit_json.get("dropped_terms") or []
    if not dropped:
        return []
    lines = ["## Terms dropped from the default free set", "",
             f"This grid cannot separate {len(dropped)} of the default free set's candidates; "
             "they are held at 0, and the kept terms absorb whatever value they have in the "
             "gimbal (the verdict says when that can bias a kept term beyond its standard "
             "error).", ""]  # fmt: skip
    return lines + [f"- `{d['name']}`: {d['reason']}" for d in dropped] + [""]


def _downweighted_section(fit_json: dict) -> list[str]:
    poses = fit_json.get("downweighted") or []
    if not fit_json.get("robust"):
        return []
    lines = ["## Down-weighted residuals (robust loss)", ""]
    if not poses:
        return lines + ["No residual was given a weight below 0.5.", ""]
    rows = [
        [str(d.get("pose", d.get("index"))), str(d.get("channel")), fmt(d.get("weight"), 3),
         fmt(d.get("residual"), 2), str(d.get("line", ""))]
        for d in poses
    ]  # fmt: skip
    header = ["pose (from 0)", "channel", "weight", "residual (arcsec)", "file line"]
    return lines + _table(header, rows) + [""]


def _figures_section(figure_files: dict[str, str]) -> list[str]:
    lines = ["## Figures", ""]
    for caption, name in figure_files.items():
        lines += [f"![{caption}]({name})", ""]
    return lines


def render_markdown(
    fit_json: dict,
    provenance: dict,
    figure_files: dict[str, str],
    *,
    meanings: dict[str, str] | None = None,
    extra_sections: list[str] | None = None,
    truth: dict[str, float] | None = None,
) -> str:
    """The Markdown report of a fit (see the module docstring for its sections).

    ``truth`` (arcsec by name; default ``provenance["truth_arcsec"]`` when
    present), for a simulated input, adds a comparison with the fitted values.
    """
    truth = provenance.get("truth_arcsec") if truth is None else truth
    lines = ["# isp-jax fit report", ""]
    lines += _verdict_section(fit_json)
    lines += _input_section(provenance)
    lines += _model_section(fit_json)
    lines += _convergence_section(fit_json)
    lines += _table2_section(fit_json) if fit_json.get("residuals") else []
    lines += _parameters_section(fit_json, meanings or {}, truth)
    lines += extra_sections or []
    lines += _dropped_section(fit_json)
    lines += _identifiability_section(fit_json)
    lines += _downweighted_section(fit_json)
    lines += _figures_section(figure_files)
    return "\n".join(lines).rstrip() + "\n"


# ---------------------------------------------------------------- Markdown -> HTML


def _per_pose(problem, values, channel: str) -> np.ndarray:
    """The entries of a per-residual array for ``channel``, NaN where not measured."""
    rows = np.asarray(problem.channels) == channel
    mask = np.asarray(problem.mask)[rows] > 0
    return np.where(mask, np.asarray(values, dtype=np.float64)[rows], np.nan)


def _figure_source(grid) -> dict[str, str]:
    """The SVG metadata naming the grid a figure was drawn from: file name and SHA-256."""
    path = Path(grid.source)
    info = {"Source": f"isp-jax fit of {path.name}"}
    if path.is_file():
        info["isp_jax.grid_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return info


def grid_figures(result, grid, out_dir: Path) -> dict[str, str]:
    """The figures of a grid fit in ``out_dir``: caption -> file name."""
    problem, files = result.problem, {}
    setup = problem.info.setup_definition or {}
    first, second = setup.get("envelope", list(grid.commands)[:2])
    omega_deg, alpha_deg = np.degrees(grid.commands[first]), np.degrees(grid.commands[second])
    labels = (command_label(first, setup.get("name")), command_label(second, setup.get("name")))
    channels = list(dict.fromkeys(np.asarray(problem.channels).tolist()))
    info = problem.info
    if "az" in channels and info.readout_arcsec is not None and info.eta_arcsec is not None:
        before = _per_pose(problem, info.readout_arcsec, "az")
        eta_only = before - _per_pose(problem, info.eta_arcsec, "az")
        after = _per_pose(problem, result.residuals, "az")
        panels = {
            "before compensation": (before / ARCSEC_PER_DEG, "°"),
            "after η-only compensation (eq. 34)": (eta_only / ARCSEC_PER_DEG, "°"),
            f"after the full fit ({problem.model} model)": (after, "arcsec"),
        }
        plot_azimuth_compensation(omega_deg, alpha_deg, panels,
                                  out_dir / "azimuth_compensation.svg", labels=labels,
                                  metadata=_figure_source(grid))  # fmt: skip
        files[
            "Azimuth error before compensation and after the η-only compensation (degrees), "
            "and after the full fit (arcsec), as the paper's Figure 8"
        ] = "azimuth_compensation.svg"
    residuals = {c: _per_pose(problem, result.residuals, c) for c in channels}
    plot_residual_maps(omega_deg, alpha_deg, residuals, out_dir / "residual_maps.svg",
                       labels=labels)  # fmt: skip
    files["Residuals of the full fit over the grid, arcsec"] = "residual_maps.svg"
    return files | _correlation_figure(result, out_dir)


def _correlation_figure(result, out_dir: Path) -> dict[str, str]:
    """The correlation matrix figure, when there is a meaningful one (identifiable, > 1 term)."""
    if result.correlation is None or len(result.names) < 2:
        return {}
    path = out_dir / "correlation.svg"
    plot_correlation(list(result.names), np.asarray(result.correlation), path)
    return {"Correlation matrix of the fitted terms": "correlation.svg"}


def write_fit_report(
    out_dir,
    fit_json: dict,
    provenance: dict,
    figure_files: dict[str, str],
    *,
    meanings: dict[str, str] | None = None,
    extra_sections: list[str] | None = None,
) -> Path:
    """Write ``fit.json``, ``report.md`` and ``report.html`` into ``out_dir``; the .md path.

    ``fit_json`` is ``FitResult.to_json()`` with any additions; it is written
    with ``input`` = ``provenance``. The figures are expected in ``out_dir`` already.
    """
    out_dir = Path(out_dir)
    fit_json = {**fit_json, "input": provenance}
    atomic_write_json(out_dir / "fit.json", fit_json)
    markdown = render_markdown(
        fit_json, provenance, figure_files, meanings=meanings, extra_sections=extra_sections
    )
    atomic_write_text(out_dir / "report.md", markdown)
    atomic_write_text(out_dir / "report.html", markdown_to_html(markdown, base_dir=out_dir))
    return out_dir / "report.md"


def render_fit_folder(folder, calibration) -> None:
    """Every file of a fit's result folder into the (staged, empty) ``folder``: the
    figures, ``model.json``, ``residuals.csv``, a pointing run's ``model.mod``, then
    ``fit.json`` and the report. ``calibration``: the fit workflow's result
    (:class:`isp_jax.workflows.fit.CalibrationResult`: ``fit``, ``source``, ``pointing``,
    ``numbers``), whose numbers are rendered here, not computed. Every figure is an SVG
    drawn in this process, before the report that embeds it.
    """
    folder, result, source = Path(folder), calibration.fit, calibration.source
    if calibration.pointing is None:
        figure_files, extra = grid_figures(result, source, folder), []
    else:
        figure_files, extra = render_pointing(folder, result, source, calibration.pointing)
        figure_files |= _correlation_figure(result, folder)
    numbers = calibration.numbers
    files, lines = calibration_outputs(numbers, folder)
    write_fit_report(folder, numbers.json, numbers.provenance, figure_files | files,
                     meanings=numbers.meanings, extra_sections=extra + lines)  # fmt: skip
