"""A calibration exported for a controller: a correction table, its coefficients, an evaluator.

:func:`correction_table` evaluates the inverse of a calibration
(:func:`isp_jax.apply.correction.correct`) on a regular grid of the setup's two envelope
commands (paper: the turntable's (Ω, α), default the measured envelope at 1°): at each
nominal pose (the other commands at their defaults) it solves the last two joints'
commands that make the calibrated gimbal read what the ideal gimbal reads there
(:func:`isp_jax.apply.forward.ideal_readout`). The table holds the correction of each
solved command, ``sent = nominal + correction`` (arcsec, azimuth-like wrapped), with its
standard deviation, the uncorrected readout error and the flags of :func:`correct`.

:func:`write_export` writes ``correction_table.csv``, ``coefficients.json`` (format
``isp_jax.export``: the grid, the sign convention, the model's terms and covariance,
the interpolation error) and ``evaluate_correction.py`` (:mod:`isp_jax.export.standalone`,
numpy only). The interpolation error is measured against the full model at the centre
of every grid cell, where the error of bilinear interpolation of a smooth function peaks.
"""

from __future__ import annotations

import datetime
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from isp_jax._version import __version__
from isp_jax.apply import extent
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.correction import correct
from isp_jax.apply.forward import ideal_readout
from isp_jax.apply.modelfile import model_to_json
from isp_jax.apply.residuals import write_residuals
from isp_jax.errors import InputError
from isp_jax.export import standalone
from isp_jax.outputs import atomic_write_json, atomic_write_text, strict_json
from isp_jax.units import ARCSEC, wrap_angle

__all__ = ["ExportTable", "correction_table", "grid_axes", "coefficients", "table_columns",
           "write_export", "CONVENTION", "FORMAT", "DEFAULT_STEP_DEG", "EVALUATOR"]  # fmt: skip

FORMAT = "isp_jax.export"
DEFAULT_STEP_DEG = 1.0
EVALUATOR = "evaluate_correction.py"
CONVENTION = (
    "sent = nominal + correction: the command sent to each solved joint is its nominal "
    "command (its rule in 'nominal') plus correction_<joint>_arcsec / 3600 degrees; the "
    "correction makes the calibrated gimbal read what the ideal gimbal reads at the "
    "nominal pose. error_<az|el>_arcsec is the uncorrected readout minus the ideal one."
)


@dataclass(frozen=True)
class ExportTable:
    """The correction on a grid; arrays of shape ``(n_second, n_first)``.

    Attributes:
        names: the two grid commands (the setup's envelope).
        axes_deg: their grid values, degrees.
        solved: the corrected commands.
        correction, sd: solved command -> correction and its sd (arcsec).
        error_az, error_el: the uncorrected readout error (arcsec).
        status, extrapolated: :func:`correct`'s per node.
        interpolation_error: solved command -> the largest bilinear interpolation error at
            the cell centres against the full model (arcsec).
    """

    names: tuple[str, str]
    axes_deg: tuple[np.ndarray, np.ndarray]
    solved: tuple[str, str]
    correction: dict[str, np.ndarray]
    sd: dict[str, np.ndarray] | None
    error_az: np.ndarray
    error_el: np.ndarray
    status: np.ndarray
    extrapolated: np.ndarray | None
    interpolation_error: dict[str, float]


def _names(model: Calibration) -> tuple[str, str]:
    return tuple(model.commands) if model.setup is None else tuple(model.setup.envelope)


def grid_axes(model: Calibration, spec: str | None = None, step_deg: float = DEFAULT_STEP_DEG):
    """The two grid axes (degrees): ``"A0:A1:STEP,B0:B1:STEP"``, else the measured envelope
    of the two commands at ``step_deg`` (its ends rounded outward to the step)."""
    if spec is None:
        envelope = model.provenance.get(extent.ENVELOPE_KEY)
        if not envelope:
            raise InputError("the model records no measured envelope: give the grid "
                             "(--grid A0:A1:STEP,B0:B1:STEP)")  # fmt: skip
        if not (math.isfinite(step_deg) and step_deg > 0):
            raise InputError(f"step_deg={step_deg!r} must be a positive number (degrees)")
        parts = []
        for name in _names(model):
            lo, hi = envelope[name]
            lo, hi = math.floor(lo / step_deg + 1e-9), math.ceil(hi / step_deg - 1e-9)
            parts.append(f"{lo * step_deg:g}:{hi * step_deg:g}:{step_deg:g}")
        spec = ",".join(parts)
    parts = str(spec).replace(" ", "").split(",")
    if len(parts) != 2:
        raise InputError(f"grid {spec!r}: expected A0:A1:STEP,B0:B1:STEP (degrees)")
    axes = []
    for part, name in zip(parts, _names(model), strict=True):
        try:
            a0, a1, step = (float(x) for x in part.split(":"))
        except ValueError:
            raise InputError(f"grid {spec!r}: {name} must be A0:A1:STEP in degrees") from None
        if not (math.isfinite(a0) and math.isfinite(a1) and step > 0 and a1 > a0):
            raise InputError(f"grid {spec!r}: {name} needs finite A0 < A1 and STEP > 0")
        n = int(round((a1 - a0) / step)) + 1
        if n > 2001 or abs(a0 + (n - 1) * step - a1) > 1e-9 * max(1.0, abs(a1)):
            raise InputError(f"grid {spec!r}: {name} must be A0 + k STEP up to A1 (<= 2001)")
        axes.append(a0 + step * np.arange(n))
    return tuple(axes)


def _nominal(model: Calibration, first, second) -> dict[str, np.ndarray]:
    if model.setup is None:
        return dict(zip(model.commands, (first, second), strict=True))
    return {k: np.asarray(v, dtype=np.float64) for k, v in
            model.setup.pose_commands(first, second).items()}  # fmt: skip


def _solve(model: Calibration, first_deg, second_deg):
    first, second = np.deg2rad(first_deg), np.deg2rad(second_deg)
    nominal = _nominal(model, first, second)
    target = (np.asarray(a) for a in ideal_readout(model.kind, model.setup, nominal, model.mount))
    given = {k: v for k, v in nominal.items() if k not in model.solved_commands}
    corr = correct(model, *target, given)
    delta = {n: np.asarray(wrap_angle(corr.commands[n] - nominal[n])) / ARCSEC
             for n in model.solved_commands}  # fmt: skip
    return corr, delta


def _bilinear(values: np.ndarray) -> np.ndarray:
    return (values[:-1, :-1] + values[1:, :-1] + values[:-1, 1:] + values[1:, 1:]) / 4


def correction_table(model: Calibration, axes_deg) -> ExportTable:
    """The correction of ``model`` on the grid ``axes_deg`` (module docstring)."""
    if model.model_kind.not_invertible:
        raise InputError(model.model_kind.not_invertible)
    a, b = (np.asarray(x, dtype=np.float64) for x in axes_deg)
    grid_b, grid_a = np.meshgrid(b, a, indexing="ij")
    corr, delta = _solve(model, grid_a, grid_b)
    # the full model at the cell centres against the bilinear interpolation there
    centre_b, centre_a = np.meshgrid((b[:-1] + b[1:]) / 2, (a[:-1] + a[1:]) / 2, indexing="ij")
    _, at_centre = _solve(model, centre_a, centre_b)
    interp = {n: float(np.nanmax(np.abs(_bilinear(delta[n]) - at_centre[n])))
              if np.any(np.isfinite(at_centre[n])) else math.nan for n in delta}  # fmt: skip
    nominal = _nominal(model, np.deg2rad(grid_a), np.deg2rad(grid_b))
    readout = model.readout_fn()(np.asarray(model.values), nominal)
    ideal = ideal_readout(model.kind, model.setup, nominal, model.mount)
    error_az = np.asarray(wrap_angle(readout[0] - ideal[0])) / ARCSEC
    error_el = (np.asarray(readout[1]) - np.asarray(ideal[1])) / ARCSEC
    return ExportTable(_names(model), (a, b), tuple(model.solved_commands), delta, corr.sd,
                       error_az, error_el, corr.status, corr.extrapolated, interp)  # fmt: skip


def _rule(model: Calibration, name: str) -> str:
    if name in _names(model) or model.setup is None:
        return name
    joint = model.setup.joint_of(name)
    return joint.default if joint.default is not None else "0"


def coefficients(model: Calibration, table: ExportTable) -> dict:
    """The ``coefficients.json`` dict (module docstring)."""

    saved = model_to_json(model)
    ok = table.status == "ok"
    return {
        "format": FORMAT, "version": 1,
        "convention": CONVENTION,
        "units": {"grid": "degrees", "correction": "arcsec", "terms": "arcsec"},
        "solved": list(table.solved),
        "nominal": {n: _rule(model, n) for n in model.commands},
        "grid": {"order": "rows: second outer, first inner"} | {
            key: {"command": name, "lo_deg": float(ax[0]), "hi_deg": float(ax[-1]),
                  "step_deg": float(ax[1] - ax[0]), "n": int(ax.size),
                  "values_deg": [float(x) for x in ax]}
            for key, name, ax in zip(("first", "second"), table.names, table.axes_deg,
                                     strict=True)
        },
        "interpolation": "bilinear; NaN outside the grid",
        "interpolation_error_arcsec": strict_json(table.interpolation_error),
        "nodes": {"n": int(table.status.size), "ok": int(ok.sum()),
                  "extrapolated": int(np.sum(table.status == "extrapolated")),
                  "not_solved": int(np.sum(~np.isin(table.status, ("ok", "extrapolated"))))},
        "table": standalone.TABLE, "evaluator": EVALUATOR,
        "model": {k: saved[k] for k in ("kind", "setup", "mount", "latitude_deg", "commands",
                                        "terms", "free", "covariance")},
        "provenance": {"isp_jax_version": __version__,
                       "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                       "model": dict(model.provenance)},
    }  # fmt: skip


def table_columns(table: ExportTable) -> dict[str, np.ndarray]:
    """The CSV columns of ``correction_table.csv`` (one row per node, second outer)."""
    grid_b, grid_a = np.meshgrid(table.axes_deg[1], table.axes_deg[0], indexing="ij")
    out = {f"{table.names[0]}_deg": grid_a.ravel(), f"{table.names[1]}_deg": grid_b.ravel()}
    for n in table.solved:
        out[f"correction_{n}_arcsec"] = table.correction[n].ravel()
    for n in table.solved:
        sd = table.sd[n] if table.sd is not None else np.full(table.status.shape, np.nan)
        out[f"{n}_sd_arcsec"] = np.ravel(sd)
    out |= {"error_az_arcsec": table.error_az.ravel(), "error_el_arcsec": table.error_el.ravel()}
    flags = table.extrapolated
    out["extrapolated"] = np.array(
        [""] * table.status.size if flags is None else
        np.where(np.ravel(flags), "true", "false"), dtype=object)  # fmt: skip
    out["status"] = table.status.ravel().astype(object)
    return out


def write_export(out_dir, model: Calibration, table: ExportTable) -> Path:
    """Write the three files of an export into ``out_dir`` (a staging folder: the renderer of
    :class:`isp_jax.workflows.export.ExportResult`); the path."""
    out_dir = Path(out_dir)
    comments = (f"isp-jax export: {CONVENTION}",
                f"grid {table.names[0]} x {table.names[1]} (degrees), second outer; see "
                f"{'coefficients.json'}")  # fmt: skip
    write_residuals(out_dir / standalone.TABLE, table_columns(table), comments)
    atomic_write_json(out_dir / standalone.COEFFICIENTS, coefficients(model, table))
    atomic_write_text(out_dir / EVALUATOR, Path(standalone.__file__).read_text(encoding="utf-8"))
    return out_dir
