"""The calibration outputs of a fit or a posterior: ``model.json``, ``residuals.csv``, envelope.

:func:`calibration_outputs` writes into a (staging) folder the saved model
(:class:`isp_jax.apply.CalibrationModel`, ``model.json``), the residual list
(:func:`isp_jax.apply.residuals.residual_table`, ``residuals.csv``) and, when the
model has bands, the envelope figure (``envelope.png``,
:mod:`isp_jax.report.envelope`); it returns the figure files, the report lines and
the ``fit.json`` additions (``model_file``, ``residuals_file``, ``envelope``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.apply.envelope import around, envelope_map
from isp_jax.apply.model import CalibrationModel
from isp_jax.apply.residuals import residual_table, write_residuals
from isp_jax.data import Grid
from isp_jax.report.envelope import envelope_section, render_envelope

__all__ = ["calibration_outputs", "model_outputs"]


def _measured(model, source):
    if isinstance(source, Grid):
        names = model.setup.envelope if model.setup is not None else ()
        if all(n in source.commands for n in names) and names:
            return tuple(np.degrees(source.commands[n]) for n in names)
        return None
    return np.degrees(np.mod(source.raw_az, 2 * np.pi)), np.degrees(source.raw_el)


def model_outputs(model, source, out_dir) -> tuple[dict[str, str], list[str], dict]:
    """``model.json`` and the envelope figure of ``model`` into ``out_dir``.

    The figure goes through :func:`isp_jax.report.figure_worker.render`: with a figure
    worker running it exists after :func:`isp_jax.report.figure_worker.wait_rendered`, which
    :func:`isp_jax.report.write_fit_outputs` calls before its folder is moved into place.
    """
    out_dir = Path(out_dir)
    model.save(out_dir / "model.json")
    extra = {"model_file": "model.json"}
    if model.covariance is None and model.draws is None:
        note = ("No envelope figure: the fit did not determine the covariance of its free "
                "terms, so the predicted error has no band.")  # fmt: skip
        return {}, ["## Envelope after compensation", "", note, ""], extra
    measured = _measured(model, source)
    grid = isinstance(source, Grid) and measured is not None
    env = envelope_map(model, limits=around(model, *measured) if grid else None)
    setup = model.setup.name if model.setup is not None else None
    render_envelope(env, out_dir / "envelope.png", measured=measured, setup=setup)  # waited for
    files = {"Predicted error after compensation over the envelope: 95 % half-width, arcsec":
             "envelope.png"}  # fmt: skip
    return files, envelope_section(env), extra | {"envelope": env.to_json()}


def calibration_outputs(result, source, out_dir) -> tuple[dict[str, str], list[str], dict]:
    """``model.json``, ``residuals.csv`` and the envelope figure of a fit (module docstring)."""
    model = CalibrationModel.from_fit(result)
    table = residual_table(result.problem, result.value, source, weights=result.weights,
                           residuals=result.residuals)  # fmt: skip
    write_residuals(Path(out_dir) / "residuals.csv", table)
    files, lines, extra = model_outputs(model, source, out_dir)
    lines += ["The calibration is saved as `model.json` (`isp-jax predict`, `correct`, "
              "`apply`); the residual of every pose is listed in `residuals.csv`.", ""]  # fmt: skip
    return files, lines, extra | {"residuals_file": "residuals.csv"}
