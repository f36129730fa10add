"""The ``isp-jax export`` workflow: a saved calibration as a controller loads it.

:func:`run` loads the model (a path or a loaded model), lays out the grid of the setup's two
envelope commands (:func:`isp_jax.export.table.grid_axes`) and solves the correction at every
node (:func:`isp_jax.export.table.correction_table`). The :class:`ExportResult`'s folder is
:func:`isp_jax.export.table.write_export`'s; exit 3 when a node is not ``ok``.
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
from isp_jax.errors import NotConvergedError
from isp_jax.export.table import (
    DEFAULT_STEP_DEG,
    ExportTable,
    coefficients,
    correction_table,
    grid_axes,
    write_export,
)
from isp_jax.report.summary import table_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["ExportResult", "run"]


@dataclass(frozen=True)
class ExportResult(WorkflowResult):
    """A model and its correction table on the grid."""

    command: ClassVar[str] = "export"
    model: Calibration
    table: ExportTable

    def to_json(self) -> dict:
        """``coefficients.json``."""
        return coefficients(self.model, self.table)

    def render(self, folder: Path) -> None:
        write_export(folder, self.model, self.table)

    def _not_ok(self) -> int:
        return int(np.sum(self.table.status != "ok"))

    def summary(self, out: Path | None = None) -> dict:
        table, bad = self.table, self._not_ok()
        n = table.status.size
        (a, b) = table.axes_deg
        headline = (f"exported {n} nodes ({table.names[0]} {a[0]:g}:{a[-1]:g}:{a[1] - a[0]:g}, "
                    f"{table.names[1]} {b[0]:g}:{b[-1]:g}:{b[1] - b[0]:g} deg)")  # fmt: skip
        worst = max(table.interpolation_error.values())
        stats = [{"label": "nodes", "value": int(n), "unit": ""},
                 {"label": "nodes not ok", "value": bad, "unit": ""},
                 {"label": "largest interpolation error", "value": float(worst),
                  "unit": "arcsec"}]  # fmt: skip
        kinds = ", ".join(f"{int(np.sum(table.status == s))} {s}"
                          for s in np.unique(table.status) if s != "ok")  # fmt: skip
        notes = [f"{bad} of {n} nodes not ok ({kinds}); see 'status'"] if bad else []
        return table_summary("export", headline, stats, out, notes=notes)

    def failure(self, out: Path | None = None) -> Exception | None:
        bad = self._not_ok()
        if not bad:
            return None
        where = f"; folder written to {out}" if out is not None else ""
        return NotConvergedError(f"{bad} nodes not ok{where}")


def run(model, *, grid: str | None = None, step_deg: float = DEFAULT_STEP_DEG,
        latitude_deg: float = 0.0) -> ExportResult:  # fmt: skip
    """Export ``model`` (``model.json``, a ``.mod`` file or a loaded model) on ``grid``
    (``"A0:A1:STEP,B0:B1:STEP"`` in degrees; default the measured envelope at ``step_deg``);
    ``latitude_deg`` the site of an equatorial ``.mod`` file.

    Raises:
        InputError: a model that cannot be read, a bad grid, an option out of bounds.
    """
    check_option("latitude_deg", latitude_deg, command="export", name="--latitude-deg")
    if isinstance(model, str | os.PathLike):
        model = load_model(model, latitude_deg=latitude_deg)
    table = correction_table(model, grid_axes(model, grid, step_deg))
    return ExportResult(model, table)
