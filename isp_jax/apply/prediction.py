"""Prediction with uncertainty at any poses, and the error's sensitivity to the free terms.

The predicted error at a pose is the model's readout minus the readout of the same
setup without errors (:func:`isp_jax.apply.forward.ideal_readout`), in arcsec, for both
channels (azimuth wrapped into [-180°, 180°)). Its bands:

- ``method="linear"``: linear propagation of the free terms' covariance ``C`` through the
  sensitivity ``S = d error / d theta`` at the calibrated values,
  ``var = diag(S C Sᵀ)`` (:func:`isp_jax.information.covariance.propagate`); the 68 % and
  95 % bands are ``error ± z sd`` with the normal quantiles :data:`Z68`, :data:`Z95`;
- ``method="draws"``: the error evaluated at every posterior draw; the bands are the
  draws' 16/84 % and 2.5/97.5 % percentiles (no Gaussian assumption), which need at
  least :data:`MIN_BAND_DRAWS` draws (fewer is an InputError, not a zero-width band);
- ``"auto"``: draws when the model has at least :data:`MIN_BAND_DRAWS` of them (or no
  covariance), else linear.

A model linear in its terms (a TPOINT model) is predicted with numpy and no JAX: the same
readout and error functions, evaluated in numpy, its sensitivity by central differences
of 0.25 and 0.5 arcsec extrapolated to zero step (Richardson). The error is linear in the
terms but for the corrections' shift of the position they are evaluated at (some 1e-3 of
a term's effect per arcsec), so the differences miss the derivative by the step's fourth
power of that: below 1e-10 of the sensitivity on the test runs' envelopes.

These bands are those of the calibration's error (how well the correction is
known), not of a new measurement: add the readout noise for the latter.

:func:`error_sensitivity` is the documented entry for designs of measurements (the
G-optimal criterion of :mod:`isp_jax.design` propagates a candidate design's
covariance through it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from isp_jax._float64 import float64
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.forward import ideal_readout, plain_readout_fn, readout_fn
from isp_jax.errors import InputError
from isp_jax.information.covariance import propagate
from isp_jax.runtime.after_import import array_namespace, is_traced
from isp_jax.runtime.kept import kept_program
from isp_jax.units import ARCSEC, wrap_angle

__all__ = ["Prediction", "predict", "error_fn", "error_sensitivity", "Z68", "Z95", "METHODS"]

#: the standard normal quantiles of a central 68.27 % and 95 % interval
Z68, Z95 = 1.0, 1.959963984540054
METHODS = ("auto", "linear", "draws")
#: the fewest posterior draws whose 2.5 / 97.5 % percentiles make a band
MIN_BAND_DRAWS = 40
BANDS = {"lo68": (15.865525393145708, -Z68), "hi68": (84.1344746068543, Z68),
         "lo95": (2.5, -Z95), "hi95": (97.5, Z95)}  # fmt: skip


@dataclass(frozen=True)
class Prediction:
    """The outcome of :func:`predict`. Readouts radians, errors arcsec, shape ``(n,)``.

    Attributes:
        commands: every command of the model at each pose (radians).
        readout_az, readout_el: the predicted readout (or pointing); None when not asked
            for (``readouts=False``).
        error_az, error_el: predicted readout minus the ideal readout (arcsec).
        sd_az, sd_el: the errors' standard deviations (arcsec), or None.
        bands: ``{"az": {"lo68", "hi68", "lo95", "hi95"}, "el": {...}}`` (arcsec), or None.
        method: ``"linear"``, ``"draws"`` or None (no bands asked for).
    """

    commands: dict[str, np.ndarray]
    readout_az: np.ndarray | None
    readout_el: np.ndarray | None
    error_az: np.ndarray
    error_el: np.ndarray
    sd_az: np.ndarray | None = None
    sd_el: np.ndarray | None = None
    bands: dict[str, dict[str, np.ndarray]] | None = None
    method: str | None = None


def _as_model(model_or_problem, theta=None) -> Calibration:
    if isinstance(model_or_problem, Calibration):
        return model_or_problem
    return Calibration.from_problem(model_or_problem, theta)


def _key(model: Calibration) -> tuple:
    fixed = tuple(model.fixed.items())
    return model.kind, model.setup, model.names, fixed, model.mount, model.latitude_rad


@kept_program("prediction")
def _compiled(key: tuple, what: str):
    """The jitted error function (``what``: ``"value"``, ``"jacobian"``, ``"draws"``,
    ``"value_and_jacobian"``) of one model structure, made once so repeated predictions
    reuse one compile, and kept across processes where programs are kept (same numbers)."""
    import jax

    errors = _errors(key, readout_fn(*key))
    if what == "jacobian":
        return jax.jacfwd(errors)
    if what == "value_and_jacobian":  # one program for the linear bands: (errors, jac)
        jac = jax.jacfwd(lambda t, c: (errors(t, c),) * 2, has_aux=True)
        return lambda t, c: jac(t, c)[::-1]
    return jax.vmap(errors, in_axes=(0, None)) if what == "draws" else errors


def _errors(key: tuple, readout):
    """``errors(theta, commands) -> (2, ...)`` of ``readout`` less the ideal readout
    (arcsec), in the array namespace of its inputs."""
    kind, setup, mount = key[0], key[1], key[4]

    def errors(theta, commands):
        xp = array_namespace(theta, *commands.values())
        az, el = readout(theta, commands)
        az0, el0 = ideal_readout(kind, setup, commands, mount)
        return xp.stack([wrap_angle(az - az0) / ARCSEC, (el - el0) / ARCSEC])

    return errors


#: the finer step of the numpy sensitivity's central differences, arcsec (module docstring)
PLAIN_STEP_ARCSEC = 0.25


def _plain(model: Calibration):
    """A linear kind's errors in numpy (``errors``, ``sensitivity``), or None (JAX's)."""
    if not getattr(model.model_kind, "linear", False):
        return None
    errors = _errors(_key(model), plain_readout_fn(*_key(model)))

    def central(theta, commands, h):
        steps = h * np.eye(theta.size)
        return np.stack([(errors(theta + d, commands) - errors(theta - d, commands)) / (2 * h)
                         for d in steps], axis=-1)  # fmt: skip

    def sensitivity(theta, commands):  # (2, *poses, n_free), as jacfwd gives it
        # Richardson's extrapolation of two central differences: error of order h⁴
        fine = central(theta, commands, PLAIN_STEP_ARCSEC)
        return (4.0 * fine - central(theta, commands, 2.0 * PLAIN_STEP_ARCSEC)) / 3.0

    return errors, sensitivity


def error_fn(model: Calibration):
    """``errors(theta, commands) -> (2, ...)``: the predicted error (arcsec) of both channels.

    Pure and jitted; ``theta`` the free terms (arcsec), ``commands`` every command
    of the model (radians, broadcast together).
    """
    return _compiled(_key(model), "value")


def _commands_in(model, commands):
    def array(v):  # numpy stays numpy: jnp.asarray would compile an eager program per shape
        if is_traced(v):
            import jax.numpy as jnp

            return jnp.asarray(v, jnp.float64)
        return np.asarray(v, np.float64)

    if not hasattr(commands, "items") and not hasattr(commands, "commands"):
        raise InputError(f"commands: a mapping of command name -> radians (or a Grid), "
                         f"not a {type(commands).__name__}")  # fmt: skip
    out = {k: array(v) for k, v in model.complete(commands).items()}
    concrete = {k: v for k, v in out.items() if isinstance(v, np.ndarray)}
    for name, value in concrete.items():
        if not np.all(np.isfinite(value)):
            raise InputError(f"commands: {name!r} holds NaN or infinite angles")
    try:
        np.broadcast_shapes(*(v.shape for v in concrete.values()))
    except ValueError:
        shapes = ", ".join(f"{k} {v.shape}" for k, v in concrete.items())
        raise InputError(f"commands: the angles have shapes that do not match ({shapes})") from None
    return out


def _moved(jac) -> np.ndarray:
    """``(2, *poses, n_free) -> (*poses, 2, n_free)`` in numpy (no eager JAX program)."""
    return np.moveaxis(np.asarray(jac), 0, -2)


@float64
def error_sensitivity(model_or_problem, commands, theta=None):
    """``d error / d theta`` at ``commands``: shape ``(*poses, 2, n_free)``, arcsec per arcsec.

    Args:
        model_or_problem: a :class:`Calibration`, or a :class:`~isp_jax.problem.Problem`
            (then at ``theta``, default ``problem.theta0``: at zero errors the sensitivity
            of a linear model is its design matrix).
        commands: command name -> radians, shape ``(n_poses,)`` (a Grid works too);
            commands with a setup default may be left out.
        theta: the free terms' values (arcsec) for a Problem; ignored for a model.

    Channel order ``(az, el)``; the predicted error's variance for a covariance ``C``
    of the free terms is ``propagate(S, C)`` (:func:`isp_jax.information.covariance.propagate`),
    shape ``(n_poses, 2)``. A numpy array (a JAX array under a trace).
    """
    model = _as_model(model_or_problem, theta)
    cmd = _commands_in(model, commands)
    jac = _compiled(_key(model), "jacobian")(np.asarray(model.values, np.float64), cmd)
    if is_traced(jac):
        import jax.numpy as jnp

        return jnp.moveaxis(jac, 0, -2)
    return _moved(jac)


def _check_covariance(model) -> None:
    if model.covariance is None:
        raise InputError(
            "the model has no covariance of its free terms (the fit did not identify them): "
            "no bands can be given"
        )


def _linear_bands(model, error, sens):
    """The linear bands from the error ``(2, *poses)`` and its sensitivity (numpy)."""
    sd = np.sqrt(np.maximum(propagate(sens, model.covariance), 0.0))  # (n, 2)
    sd = np.moveaxis(sd, -1, 0)  # (2, *poses), as the draws give it
    bands = {
        ch: {k: error[c] + z * sd[c] for k, (_, z) in BANDS.items()}
        for c, ch in enumerate(("az", "el"))
    }
    return sd, bands


def _draw_bands(model, cmd):
    fn = _compiled(_key(model), "draws")
    draws = np.asarray(fn(np.asarray(model.draws, np.float64), cmd))  # (k, 2, n)
    sd = np.std(draws, axis=0)
    bands = {
        ch: {k: np.percentile(draws[:, c], p, axis=0) for k, (p, _) in BANDS.items()}
        for c, ch in enumerate(("az", "el"))
    }
    return sd, bands


@float64
def predict(
    model: Calibration, commands, *, uncertainty=False, method="auto", readouts=True
) -> Prediction:
    """The predicted readout and error of ``model`` at ``commands`` (module docstring).

    ``commands``: command name -> radians (any shape, broadcast together; a Grid
    works too). ``uncertainty=True`` adds the standard deviations and the 68 % /
    95 % bands by ``method`` (``"auto"``, ``"linear"`` or ``"draws"``).
    ``readouts=False`` leaves out the readouts (errors and bands only: one compiled
    program fewer, e.g. for an envelope map).
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {list(METHODS)}, got {method!r}")
    cmd = _commands_in(model, commands)
    theta = np.asarray(model.values, np.float64)
    plain = None if is_traced(*cmd.values()) else _plain(model)
    az = el = None
    if readouts:
        readout = model.readout_fn() if plain is None else plain_readout_fn(*_key(model))
        az, el = (np.asarray(r) for r in readout(theta, cmd))
    out = {k: np.asarray(v) for k, v in cmd.items()}
    errors = error_fn(model) if plain is None else plain[0]
    if not uncertainty:
        error = np.asarray(errors(theta, cmd))
        return Prediction(out, az, el, error[0], error[1])
    if method == "auto":
        enough = model.draws is not None and len(model.draws) >= MIN_BAND_DRAWS
        method = "draws" if enough or model.covariance is None else "linear"
    if method == "draws" and model.draws is None:
        raise InputError("method='draws' needs a model with posterior draws (isp-jax sample)")
    if method == "draws" and len(model.draws) < MIN_BAND_DRAWS:
        raise InputError(
            f"method='draws': the model has {len(model.draws)} posterior draws; a 95 % band "
            f"needs at least {MIN_BAND_DRAWS} (its 2.5 % percentile): sample longer or use "
            "method='linear'"
        )
    if method == "linear":
        _check_covariance(model)
        if plain is None:  # the error and its sensitivity from one program (one to load)
            error, jac = _compiled(_key(model), "value_and_jacobian")(theta, cmd)
        else:
            error, jac = plain[0](theta, cmd), plain[1](theta, cmd)
        error = np.asarray(error)
        sd, bands = _linear_bands(model, error, _moved(jac))
    else:
        error = np.asarray(errors(theta, cmd))
        sd, bands = _draw_bands(model, cmd)
    return Prediction(out, az, el, error[0], error[1], sd[0], sd[1], bands, method)
