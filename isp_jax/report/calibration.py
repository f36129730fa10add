"""The calibration outputs of a fit: ``model.json``, ``residuals.csv``, the envelope figure.

:func:`calibration_outputs` writes into a (staging) folder the saved model
(:class:`isp_jax.apply.CalibrationModel`, ``model.json``), the residual list
(:func:`isp_jax.apply.residuals.write_residuals`, ``residuals.csv``) and, when the
model has bands, the envelope figure (``envelope.svg``, :mod:`isp_jax.report.envelope`);
it returns the figure files and the report lines. What it writes is computed before
(:func:`isp_jax.workflows.fit_json.fit_numbers`: the model, the residual table, the
envelope): this module renders it.
"""

from __future__ import annotations

from pathlib import Path

from isp_jax.apply.residuals import write_residuals
from isp_jax.report.envelope import envelope_section, render_envelope

__all__ = ["calibration_outputs"]


def calibration_outputs(numbers, out_dir) -> tuple[dict[str, str], list[str]]:
    """``model.json``, ``residuals.csv`` and the envelope figure of a fit's ``numbers``
    (:class:`isp_jax.workflows.fit_json.FitNumbers`) into ``out_dir``.

    The figure is an SVG drawn here (:func:`isp_jax.report.envelope.render_envelope`).
    """
    out_dir, model, env = Path(out_dir), numbers.model, numbers.envelope
    model.save(out_dir / "model.json")
    write_residuals(out_dir / "residuals.csv", numbers.residual_table)
    saved = ["The calibration is saved as `model.json` (`isp-jax predict`, `correct`, "
             "`apply`); the residual of every pose is listed in `residuals.csv`.", ""]  # fmt: skip
    if env is None:
        note = ("No envelope figure: the fit did not determine the covariance of its free "
                "terms, so the predicted error has no band.")  # fmt: skip
        return {}, ["## Envelope after compensation", "", note, "", *saved]
    setup = model.setup.name if model.setup is not None else None
    render_envelope(env, out_dir / "envelope.svg", measured=numbers.measured, setup=setup)
    files = {"Predicted error after compensation over the envelope: 95 % half-width, arcsec":
             "envelope.svg"}  # fmt: skip
    return files, [*envelope_section(env), *saved]
