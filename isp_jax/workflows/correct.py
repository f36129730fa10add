"""The ``isp-jax correct`` workflow: the commands that make the calibrated gimbal read targets.

:func:`run` loads the model (a path or a loaded model) and the targets (a CSV with
``target_az_deg``, ``target_el_deg`` and the given ``<command>_deg``, or those columns as
arrays in radians), and solves the last two joints' commands
(:func:`isp_jax.apply.correction.correct`). The :class:`CorrectResult` holds the table:
the targets, the solved commands, their standard deviations, the miss and a status per
row. Exit 3 when a target could not be reached; ``extrapolated`` rows are reached, a
warning.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.model import load_model
from isp_jax.apply.residuals import write_residuals
from isp_jax.apply.tables import flag_column, read_angle_table
from isp_jax.errors import InputError, NotConvergedError
from isp_jax.outputs import strict_json
from isp_jax.report.summary import table_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["CorrectResult", "run", "REACHED"]

#: the statuses of a reached target: exit 0
REACHED = ("ok", "extrapolated")


def _rows(index) -> str:
    shown = ", ".join(str(i + 1) for i in index[:10])
    return shown + (f", ... ({len(index)} in all)" if len(index) > 10 else "")


@dataclass(frozen=True)
class CorrectResult(WorkflowResult):
    """The solved targets.

    Attributes:
        table: the CSV's columns (name -> one value per target).
        solved: the solved commands.
        status: per target (:data:`REACHED`, ``out_of_range``, ``no_solution``,
            ``invalid_target``).
        model_name, targets: the model and the targets as given (the CSV's comment line).
    """

    command: ClassVar[str] = "correct"
    output: ClassVar[str] = "file"
    model: Calibration
    table: dict
    solved: tuple[str, ...]
    status: np.ndarray
    model_name: str
    targets: str

    def to_json(self) -> dict:
        """The table's columns (NaN as null) with the model and the targets."""
        columns = {k: np.asarray(v).tolist() for k, v in self.table.items()}
        return strict_json({"model": self.model_name, "kind": self.model.kind,
                            "targets": self.targets, "solved": list(self.solved),
                            "columns": columns})  # fmt: skip

    def render_file(self, path: Path) -> None:
        comments = (
            f"isp-jax correct {self.model_name} --targets {self.targets}",
            f"solved: {', '.join(self.solved)}; status per row; sd from the covariance",
        )
        write_residuals(path, self.table, comments)

    def _failed(self) -> np.ndarray:
        return ~np.isin(self.status, REACHED)

    def summary(self, out: Path | None = None) -> dict:
        bad = int(np.sum(self._failed()))
        reached = ~self._failed()
        miss = np.hypot(self.table["miss_az_arcsec"], self.table["miss_el_arcsec"])[reached]
        stats = [{"label": "targets solved", "value": int(self.status.size - bad), "unit": ""},
                 {"label": "of which extrapolated (a warning)",
                  "value": int(np.sum(self.status == "extrapolated")), "unit": ""},
                 {"label": "targets not reached", "value": bad, "unit": ""},
                 {"label": "largest miss of a solved target",
                  "value": float(np.max(miss)) if miss.size else None,
                  "unit": "arcsec"}]  # fmt: skip
        headline = f"{self.status.size} targets, solved for {', '.join(self.solved)}"
        return table_summary("correct", headline, stats, out)

    def warnings(self, out: Path | None = None) -> list[str]:
        lines = []
        warned = np.flatnonzero(self.status == "extrapolated")
        if warned.size:
            lines.append(f"isp-jax correct: warning: {warned.size} solved targets outside the "
                         f"measured envelope or the field (rows {_rows(warned)}): the model is "
                         "not known there; see 'extrapolated' and 'in_field'")  # fmt: skip
        failed = np.flatnonzero(self._failed())
        if failed.size:
            lines.append(f"isp-jax correct: {failed.size} targets not reached (rows "
                         f"{_rows(failed)}); see 'status'")  # fmt: skip
        return lines

    def failure(self, out: Path | None = None) -> Exception | None:
        bad = int(np.sum(self._failed()))
        if not bad:
            return None
        where = f"; table written to {out}" if out is not None else ""
        return NotConvergedError(f"{bad} targets not reached{where}")


def _targets(targets) -> dict[str, np.ndarray]:
    """The targets' columns in radians (``target_az``, ``target_el``, given commands)."""
    if isinstance(targets, str | os.PathLike):
        table = read_angle_table(targets)
        path = targets
    else:
        table = {k: np.asarray(v, dtype=np.float64) for k, v in dict(targets).items()}
        path = None
    missing = [c for c in ("target_az", "target_el") if c not in table]
    if missing:
        raise InputError(f"missing column {missing[0]}_deg", path=path)
    return table


def run(model, *, targets, latitude_deg: float | None = None) -> CorrectResult:
    """Solve ``model`` (``model.json``, a ``.mod`` file or a loaded model) for ``targets``
    (a CSV path, or a mapping of ``target_az``, ``target_el`` and given commands to radians);
    ``latitude_deg`` the site of an equatorial ``.mod`` file.

    Raises:
        InputError: a model or table that cannot be read, an option out of bounds.
    """
    check_option("latitude_deg", latitude_deg, command="correct", name="--latitude-deg")
    name = str(model) if isinstance(model, str | os.PathLike) else "(in memory)"
    if isinstance(model, str | os.PathLike):
        model = load_model(model, latitude_deg=latitude_deg)
    shown = str(targets) if isinstance(targets, str | os.PathLike) else "(in memory)"
    table = _targets(targets)
    given = {k: v for k, v in table.items() if k in model.commands}
    corr = model.correct(table["target_az"], table["target_el"], given)
    out = {"target_az_deg": np.degrees(table["target_az"]),
           "target_el_deg": np.degrees(table["target_el"])}  # fmt: skip
    out |= {f"{c}_deg": np.degrees(v) for c, v in corr.commands.items()}
    shape = corr.status.shape
    for solved in corr.solved:
        out[f"{solved}_sd_arcsec"] = np.full(shape, np.nan) if corr.sd is None else corr.sd[solved]
    out |= {"miss_az_arcsec": corr.miss_az, "miss_el_arcsec": corr.miss_el,
            "extrapolated": flag_column(corr.extrapolated, shape),
            "in_field": flag_column(corr.in_field, shape), "status": corr.status}  # fmt: skip
    return CorrectResult(model, out, tuple(corr.solved), np.asarray(corr.status), name, shown)
