"""The ``isp-jax apply`` workflow: a saved calibration checked on new data, without refitting.

:func:`run` loads the model and the data (paths, or a loaded model and a Grid or
PointingRun), evaluates the model on the data (:func:`isp_jax.apply.residuals.evaluate`),
checks the night against the model's forecast (:func:`isp_jax.apply.forecast.forecast_check`)
and, with a baseline, the drift of every term (:func:`isp_jax.apply.drift.compare`). The
:class:`ApplyResult` holds all of it; its folder is
:func:`isp_jax.report.apply_report.render_apply`'s. NOT TRUSTED (exit 3) when the check says
recalibrate or the drift verdict is not ``holds``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from isp_jax._arguments import check_option
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.drift import Drift, compare
from isp_jax.apply.forecast import ALPHA, forecast_check
from isp_jax.apply.model import load_model
from isp_jax.apply.residuals import Evaluation, evaluate
from isp_jax.data import load_input
from isp_jax.errors import InputError, NotTrustedError
from isp_jax.pointing.offsets import offset_warning
from isp_jax.report.apply_report import apply_json, render_apply
from isp_jax.report.summary import apply_summary
from isp_jax.workflows.result import WorkflowResult

__all__ = ["ApplyResult", "run", "check_alpha"]

#: the name a model or data set given as an object goes by in ``apply.json``
IN_MEMORY = "(in memory)"


@dataclass(frozen=True)
class ApplyResult(WorkflowResult):
    """A saved model on data: the evaluation, the forecast check, the drift (or None).

    Attributes:
        header: ``apply.json``'s first fields (model, kind, source, n_free, baseline).
        check: the forecast check (:func:`isp_jax.apply.forecast.forecast_check`).
    """

    command: ClassVar[str] = "apply"
    model: Calibration
    source: object
    evaluation: Evaluation
    header: dict
    check: dict
    drift: Drift | None = None

    def to_json(self) -> dict:
        """``apply.json``."""
        return apply_json(self)

    def render(self, folder: Path) -> None:
        render_apply(self, folder)

    def summary(self, out: Path | None = None) -> dict:
        return apply_summary(self.to_json(), out)

    def remarks(self, out: Path | None = None) -> list[str]:
        lines = [f"check: {self.check['verdict']} ({self.check['reason']})"]
        note = self.model.statistics.get("covariance_note")
        lines += [f"note: {note}"] if note else []
        if self.drift is not None:
            lines.append(f"drift against {self.header['baseline']}: {self.drift.verdict} "
                         f"({self.drift.reason})")  # fmt: skip
        return lines

    def warnings(self, out: Path | None = None) -> list[str]:
        offset = self.evaluation.statistics.get("constant_offset")
        warning = offset_warning(offset) if offset is not None else None
        return [warning] if warning else []

    def failure(self, out: Path | None = None) -> Exception | None:
        failed = []
        if self.check["verdict"] == "recalibrate":
            failed.append(f"check recalibrate, {self.check['reason']}")
        if self.drift is not None and self.drift.verdict != "holds":
            failed.append(f"drift {self.drift.verdict}")
        if not failed:
            return None
        see = f"; see {out}/report.md" if out is not None else ""
        return NotTrustedError(f"the calibration does not hold: {'; '.join(failed)}{see}")


def check_alpha(alpha: float | None) -> float:
    """``alpha``: a false-alarm rate strictly between 0 and 1 (default
    :data:`isp_jax.apply.forecast.ALPHA`)."""
    if alpha is None:
        return ALPHA
    return float(check_option("alpha", alpha, command="apply", name="--alpha"))


def _is_path(value) -> bool:
    return isinstance(value, str | os.PathLike)


def _name(value) -> str:
    return str(value) if _is_path(value) else IN_MEMORY


def _run_latitude(model, data, format) -> float | None:
    """The site latitude of a TPOINT run (what an equatorial ``.mod`` model needs); None
    for a model.json (it stores its own), a loaded model or a grid."""
    if not _is_path(model) or Path(model).suffix.lower() == ".json":
        return None
    if not _is_path(data):
        return None if data.source_kind == "grid" else data.site.get("latitude_deg")
    try:
        source = load_input(data, format)
    except InputError:
        return None  # read again below with the model's setup, and reported there
    return None if source.source_kind == "grid" else source.site.get("latitude_deg")


def _model(value, latitude_deg=None) -> Calibration:
    return load_model(value, latitude_deg=latitude_deg) if _is_path(value) else value


def run(model, data, *, format: str | None = None, baseline=None,
        alpha: float | None = None) -> ApplyResult:  # fmt: skip
    """Check the saved ``model`` (``model.json``, a ``.mod`` file or a loaded model) on
    ``data`` (a grid or TPOINT run file, or a Grid/PointingRun), read as ``format``
    (detected when None); ``baseline`` an earlier calibration for the drift; ``alpha``
    the check's false-alarm rate (default 0.01).

    Raises:
        InputError: a file that cannot be read, an option out of bounds.
    """
    level = check_alpha(alpha)
    saved = _model(model, _run_latitude(model, data, format))
    earlier = None if baseline is None else _model(baseline)
    setup = saved.setup if saved.setup is not None else "paper"
    source = load_input(data, format, setup=setup) if _is_path(data) else data
    evaluation = evaluate(saved, source)
    drift = None if earlier is None else compare(earlier, saved)
    header = {"model": _name(model), "kind": saved.kind, "source": _name(data),
              "n_free": len(saved.names)}  # fmt: skip
    if earlier is not None:
        header["baseline"] = _name(baseline)
    check = forecast_check(saved, evaluation.problem, evaluation.residuals, alpha=level)
    return ApplyResult(saved, source, evaluation, header, check, drift)
