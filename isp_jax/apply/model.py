"""The :class:`CalibrationModel`: a saved calibration with its verbs, and :func:`load_model`.

:class:`CalibrationModel` is the data of :class:`isp_jax.apply.calibration.Calibration`
(kind, setup, every term in arcsec, the free terms' covariance, posterior draws,
provenance) with :meth:`~CalibrationModel.predict` (:mod:`isp_jax.apply.prediction`),
:meth:`~CalibrationModel.correct` (:mod:`isp_jax.apply.correction`) and
:meth:`~CalibrationModel.save` (``model.json``, :mod:`isp_jax.apply.modelfile`).
:func:`load_model` reads ``model.json`` or a TPOINT ``.mod`` file.
"""

from __future__ import annotations

import os

from isp_jax._arguments import check_path
from isp_jax.apply import modelfile, prediction
from isp_jax.apply.calibration import Calibration

__all__ = ["CalibrationModel", "load_model"]


class CalibrationModel(Calibration):
    """A calibration that predicts, corrects and saves itself (module docstring).

    Build one with :meth:`from_fit`, :meth:`from_posterior` or :meth:`from_problem`,
    or read one with :func:`load_model`.
    """

    def predict(self, commands, *, uncertainty: bool = False, method: str = "auto"):
        """The readout and error at ``commands`` (:func:`isp_jax.apply.prediction.predict`)."""
        return prediction.predict(self, commands, uncertainty=uncertainty, method=method)

    def correct(self, target_az, target_el, given=None):
        """The commands that read the targets (:func:`isp_jax.apply.correction.correct`)."""
        from isp_jax.apply import correction  # a root finder (JAX): loaded by a correction

        return correction.correct(self, target_az, target_el, given)

    def save(self, path: str | os.PathLike):
        """Write ``model.json`` (:func:`isp_jax.apply.modelfile.write_model`); the path."""
        return modelfile.write_model(path, self)


def load_model(path: str | os.PathLike, *, latitude_deg: float | None = None) -> CalibrationModel:
    """A saved calibration from ``model.json`` or a TPOINT ``.mod`` file (by content).

    ``latitude_deg`` is used by equatorial ``.mod`` files only (``model.json`` stores it);
    they need it (InputError without it).
    """

    check_path("path", path)
    return CalibrationModel(**modelfile.read_model_fields(path, latitude_deg=latitude_deg))
