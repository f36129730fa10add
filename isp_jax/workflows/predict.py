"""The ``isp-jax predict`` workflow: a saved calibration's predicted error, with 68/95 % bands.

:func:`run` loads the model (a path or a loaded model), reads the poses of a grid spec or a
CSV (:func:`isp_jax.apply.tables.pose_table`) and predicts there
(:func:`isp_jax.apply.prediction.predict`): the :class:`PredictResult` holds the CSV's
columns, one row per pose; the rows of ``correct``'s output that it could not solve come
back with their status and empty predictions.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.apply import extent
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.model import load_model
from isp_jax.apply.prediction import predict
from isp_jax.apply.residuals import write_residuals
from isp_jax.apply.tables import PoseTable, flag_column, pose_table
from isp_jax.errors import InputError
from isp_jax.outputs import strict_json
from isp_jax.report.summary import table_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["PredictResult", "run", "prediction_table", "with_passed_rows", "METHODS"]

#: how the bands are drawn: ``auto`` takes the draws when the model has them
METHODS = ("auto", "linear", "draws")


def prediction_table(model, commands, *, method="auto") -> tuple[dict, str | None]:
    """The predict CSV columns at ``commands``; and a note when no bands could be given."""
    note = None
    try:
        pred = predict(model, commands, uncertainty=True, method=method)
    except InputError as exc:
        if model.covariance is not None or model.draws is not None:
            raise
        pred, note = predict(model, commands), f"no bands: {exc}"
    if model.draws is not None and pred.method == "linear" and method == "auto":
        note = (f"bands by linear propagation of the covariance: the model's "
                f"{len(model.draws)} posterior draws are too few for percentile bands")  # fmt: skip
    table = {f"{c}_deg": np.degrees(v) for c, v in pred.commands.items()}
    table |= {
        "predicted_az_deg": np.degrees(pred.readout_az),
        "predicted_el_deg": np.degrees(pred.readout_el),
        "error_az_arcsec": pred.error_az,
        "error_el_arcsec": pred.error_el,
    }
    nan = np.full(pred.error_az.shape, np.nan)
    for level in ("95", "68"):
        for ch in ("az", "el"):
            for side in ("lo", "hi"):
                band = pred.bands[ch][f"{side}{level}"] if pred.bands else nan
                table[f"error_{ch}_{side}{level}"] = band
    shape = pred.error_az.shape
    table["extrapolated"] = flag_column(extent.extrapolated(model, pred.commands), shape)
    table["in_field"] = flag_column(extent.in_field(model, pred.readout_az, pred.readout_el), shape)
    return table, note


def with_passed_rows(table: dict, poses: PoseTable) -> dict:
    """``table`` (of the predicted rows of ``poses``) over every row: the commands as given,
    the other cells empty in the rows not predicted; ``status`` last when the input had one."""
    rows = poses.predicted
    out = {}
    for name, values in table.items():
        command = name.removesuffix("_deg")
        if name.endswith("_deg") and command in poses.commands:
            out[name] = np.degrees(poses.commands[command])
            continue
        values = np.asarray(values)
        full = np.full(rows.shape, "" if values.dtype == object else np.nan, dtype=values.dtype)
        full[rows] = values
        out[name] = full
    if poses.status is not None:
        out["status"] = poses.status
    return out


@dataclass(frozen=True)
class PredictResult(WorkflowResult):
    """The predicted rows of the poses.

    Attributes:
        table: the CSV's columns (name -> one value per row, flat).
        predicted: per row, whether it was predicted (correct's unsolved rows are not).
        status: correct's status per row when the poses are its output, else None.
        note: why the bands are missing or linear, or None.
        model_name, grid: the model and the poses as given (the CSV's comment line).
    """

    command: ClassVar[str] = "predict"
    output: ClassVar[str] = "file"
    model: Calibration
    table: dict
    predicted: np.ndarray
    status: np.ndarray | None
    note: str | None
    model_name: str
    grid: str

    def to_json(self) -> dict:
        """The table's columns (NaN as null) with the model, the poses and the notes."""
        columns = {k: np.asarray(v).tolist() for k, v in self.table.items()}
        return strict_json({"model": self.model_name, "kind": self.model.kind,
                            "grid": self.grid, "columns": columns,
                            "notes": self.notes()})  # fmt: skip

    def render_file(self, path: Path) -> None:
        comments = (f"isp-jax predict {self.model_name} --grid {self.grid}",
                    "errors and bands in arcsec; angles in degrees")  # fmt: skip
        write_residuals(path, self.table, comments)

    def notes(self) -> list[str]:
        """The summary's notes: the bands' note, passed rows, flagged poses."""
        rows, table = self.predicted, self.table
        n = int(np.sum(rows))
        notes = [self.note] if self.note else []
        if not np.all(rows):
            kinds = ", ".join(sorted(set(self.status[~rows])))
            notes.append(f"{int(np.sum(~rows))} of {rows.size} rows passed through without a "
                         f"prediction: correct did not solve them (status {kinds})")  # fmt: skip
        flags = {"outside the measured envelope": table["extrapolated"] == "true",
                 "outside the instrument's field": table["in_field"] == "false"}  # fmt: skip
        notes += [f"{int(hit.sum())} of {n} poses {what} (see the 'extrapolated' and "
                  "'in_field' columns)" for what, hit in flags.items() if hit.any()]  # fmt: skip
        if not np.any(table["extrapolated"][rows] != ""):
            notes.append("the model records no measured envelope: 'extrapolated' is empty")
        if self.model.statistics.get("covariance_note"):  # a .mod file: no correlations
            notes.append(self.model.statistics["covariance_note"])
        return notes

    def summary(self, out: Path | None = None) -> dict:
        rows, table = self.predicted, self.table
        n = int(np.sum(rows))
        worst = float(np.max(np.hypot(table["error_az_arcsec"], table["error_el_arcsec"])[rows]))
        bands = ("error_az_lo95", "error_az_hi95", "error_el_lo95", "error_el_hi95")
        edges = np.abs([table[name][rows] for name in bands])
        widest = float(np.max(edges)) if np.all(np.isfinite(edges)) else None
        stats = [
            {"label": "poses", "value": n, "unit": ""},
            {"label": "largest |predicted error|", "value": worst, "unit": "arcsec"},
            {"label": "largest |edge of the 95% band|", "value": widest, "unit": "arcsec"},
        ]
        headline = (f"{self.model.kind} model {self.model_name} predicted at {n} poses "
                    f"({self.grid})")  # fmt: skip
        return table_summary("predict", headline, stats, out, notes=self.notes())

    def warnings(self, out: Path | None = None) -> list[str]:
        return [f"isp-jax predict: {self.note}"] if self.note else []


def run(model, *, grid, method: str = "auto", latitude_deg: float | None = None) -> PredictResult:
    """Predict ``model`` (``model.json``, a ``.mod`` file or a loaded model) at the poses
    of ``grid`` (a grid spec ``AZ0:AZ1:STEP,EL0:EL1:STEP`` or ``paper``, or a CSV with
    ``<command>_deg`` columns); bands by ``method`` (:data:`METHODS`); ``latitude_deg``
    the site of an equatorial ``.mod`` file.

    Raises:
        InputError: a model or table that cannot be read, no row to predict at, an option
            out of bounds.
    """
    check_option("latitude_deg", latitude_deg, command="predict", name="--latitude-deg")
    if method not in METHODS:
        raise InputError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    name = str(model) if isinstance(model, str | os.PathLike) else "(in memory)"
    if isinstance(model, str | os.PathLike):
        model = load_model(model, latitude_deg=latitude_deg)
    poses = pose_table(model, grid)
    rows = poses.predicted
    if not np.any(rows):
        raise InputError(f"no row has solved commands to predict at (every status is one of "
                         f"correct's unsolved: {', '.join(sorted(set(poses.status)))})",
                         path=grid)  # fmt: skip
    commands = {k: v[rows] for k, v in poses.commands.items()}
    table, note = prediction_table(model, commands, method=method)
    table = {k: np.ravel(v) for k, v in with_passed_rows(table, poses).items()}
    return PredictResult(model, table, rows, poses.status, note, name, str(grid))
