"""Residual lists (TPOINT's SLIST) and the evaluation of a saved model on data.

:func:`residual_table` lays out one row per pose (grid) or star (pointing run):

- grids: ``<command>_deg`` for every command, ``observed_az_deg``, ``observed_el_deg``
  (the readouts), ``predicted_az_deg``, ``predicted_el_deg`` (the calibrated model's
  readout), ``residual_az_arcsec``, ``residual_el_arcsec`` (observed minus predicted);
- pointing runs: the raw (encoder) coordinates as the commands (``az_deg``, ``el_deg``;
  equatorial ``ha_deg``, ``dec_deg``), the observed (true) position, the model's
  position ``raw + d(observed)`` (TPOINT evaluates its terms at the observed position,
  :mod:`isp_jax.models.tpoint.terms`), ``residual_az_sky_arcsec`` (``dA cos E``; equatorial
  ``dH cos D``) and ``residual_el_arcsec``;
- both: ``weight`` (the smallest robust weight of the row's readouts, 1 without a robust
  loss, 0 when flagged), ``downweighted`` (weight below 0.5, as the fit's list),
  ``flagged`` (not used: a masked star or a pose without any readout) and ``line``
  (the input file's line).

Empty cells: readouts not measured. :func:`evaluate` builds the
:class:`~isp_jax.problem.Problem` of the data under the saved model's structure (the same
free and fixed terms) and evaluates it at the model's values without refitting: the
residuals, and the statistics block of ``fit.json`` (:func:`isp_jax.stats.compensation_table`,
plus TPOINT's sky RMS and popn SD for runs, :func:`isp_jax.pointing.sky_statistics.sky_stats`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from isp_jax.apply.calibration import Calibration
from isp_jax.kinds import mount_of
from isp_jax.outputs import atomic_write_text, strict_json
from isp_jax.pointing.offsets import constant_offset
from isp_jax.pointing.sky_statistics import sky_stats
from isp_jax.stats import compensation_table
from isp_jax.units import ARCSEC_PER_DEG

__all__ = ["residual_table", "write_residuals", "problem_for", "evaluate", "Evaluation"]

DOWNWEIGHTED = 0.5


def _per_pose(problem, values, channel, n):
    rows = np.asarray(problem.channels) == channel
    if not rows.any():
        return np.full(n, np.nan), np.zeros(n, bool)
    used = np.asarray(problem.mask)[rows] > 0
    return np.where(used, np.asarray(values, dtype=np.float64)[rows], np.nan), used


def _weights(problem, weights, n):
    w = np.ones(problem.mask.shape) if weights is None else np.asarray(weights, np.float64)
    per = [np.where(u, w_c, np.inf) for w_c, u in (
        _per_pose(problem, w, c, n) for c in ("az", "el"))]  # fmt: skip
    low = np.minimum(*per)
    return np.where(np.isfinite(low), low, 0.0)


def _deg(x):
    return np.degrees(np.asarray(x, dtype=np.float64))


def residual_table(
    problem, theta, source, *, weights=None, residuals=None
) -> dict[str, np.ndarray]:
    """The residual list of ``problem`` at ``theta`` (arcsec) for ``source`` (module docstring).

    ``weights``: the fit's robust weights per residual (``FitResult.weights``);
    ``residuals``: the raw residuals at ``theta`` when already known (a fit's
    ``FitResult.residuals``), else they are evaluated. Returns column name -> values, in
    file order.
    """
    if residuals is None:
        residuals = problem.residuals(np.asarray(theta, dtype=np.float64))
    raw = np.asarray(residuals)
    n = problem.channels.size // len(set(np.asarray(problem.channels).tolist()))
    r_az, used_az = _per_pose(problem, raw, "az", n)
    r_el, used_el = _per_pose(problem, raw, "el", n)
    weight = _weights(problem, weights, n)
    if source.source_kind == "grid":
        table = {f"{c}_deg": _deg(v) for c, v in source.commands.items()}
        obs_az = _deg(source.readout_az) if source.readout_az is not None else np.full(n, np.nan)
        obs_el = _deg(source.readout_el) if source.readout_el is not None else np.full(n, np.nan)
        pred_az, pred_el = obs_az - r_az / ARCSEC_PER_DEG, obs_el - r_el / ARCSEC_PER_DEG
        flagged = ~(used_az | used_el)
        names = ("residual_az_arcsec", "residual_el_arcsec")
    else:
        first, second = mount_of(source).commands
        table = {f"{first}_deg": _deg(source.raw_az), f"{second}_deg": _deg(source.raw_el)}
        obs_az, obs_el = _deg(source.obs_az), _deg(source.obs_el)
        sky = np.where(used_az, r_az, 0.0) / np.cos(source.obs_el)
        pred_az = np.where(used_az, obs_az - sky / ARCSEC_PER_DEG, np.nan)
        pred_el = obs_el - r_el / ARCSEC_PER_DEG
        flagged = np.asarray(source.masked, bool)
        names = ("residual_az_sky_arcsec", "residual_el_arcsec")
    weight = np.where(flagged, 0.0, weight)
    return table | {
        "observed_az_deg": obs_az, "observed_el_deg": obs_el,
        "predicted_az_deg": pred_az, "predicted_el_deg": pred_el,
        names[0]: r_az, names[1]: r_el, "weight": weight,
        "downweighted": (weight < DOWNWEIGHTED) & ~flagged, "flagged": flagged,
        "line": np.asarray(source.lines, dtype=np.int64),
    }  # fmt: skip


def _cell(value, column: str) -> str:
    if isinstance(value, str | np.str_):
        return str(value)
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if not np.isfinite(value):
        return ""
    return f"{value:.10f}" if column.endswith("_deg") else f"{value:.6f}"


def format_csv(table: dict[str, np.ndarray], comments=()) -> str:
    """CSV text of a column table (``#`` comment lines first; empty cells for NaN)."""
    lines = [f"# {c}" for c in comments] + [",".join(table)]
    columns = list(table.items())
    for i in range(len(columns[0][1]) if columns else 0):
        lines.append(",".join(_cell(values[i], name) for name, values in columns))
    return "\n".join(lines) + "\n"


def write_residuals(path: str | os.PathLike, table, comments=()) -> Path:
    """Write ``residuals.csv`` (or any column table) atomically; returns the path."""
    path = Path(path)
    atomic_write_text(path, format_csv(table, comments))
    return path


# ---------------------------------------------------------------- a model on data


def problem_for(model: Calibration, source):
    """The Problem of ``source`` (Grid or PointingRun) with the model's free and fixed terms."""
    return model.model_kind.calibration_problem(model, source)


@dataclass(frozen=True)
class Evaluation:
    """A saved model evaluated on data: the problem, residuals, residual list and statistics."""

    problem: object
    residuals: np.ndarray
    table: dict[str, np.ndarray]
    statistics: dict


def evaluate(model: Calibration, source) -> Evaluation:
    """The saved ``model`` on ``source`` (a Grid or a PointingRun), without refitting."""
    problem = problem_for(model, source)
    residuals = np.asarray(problem.residuals(model.values))
    table = compensation_table(problem, SimpleNamespace(residuals=residuals))
    stats = {"residuals": {ch: {stage: st.to_json() for stage, st in stages.items()}
                           for ch, stages in table.items()}}  # fmt: skip
    if source.source_kind == "run":
        sky = sky_stats(problem, model.values)
        stats |= strict_json(sky)
        stats["constant_offset"] = constant_offset(problem, model.values)
    rows = residual_table(problem, model.values, source)
    return Evaluation(problem, residuals, rows, stats)
