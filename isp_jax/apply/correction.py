"""The inverse of a calibration: the commands that make the calibrated gimbal read a target.

Given the commands of every joint but the last two and a target readout
``(A*, E*)`` (radians), :func:`correct` solves the last two joints' commands
``(c1, c2)`` of ``model.readout(theta, commands) = (A*, E*)`` by Newton's method
(``optimistix.root_find`` with ``optimistix.Newton``, ``jax.vmap``-ed over the
targets; the Jacobian by forward-mode autodiff). For the paper setup these are the
platform's commands given the turntable's; for an alt-az mount both axes.

Unknowns and residuals are in arcsec: ``y = (c - c_start) / ARCSEC`` and
``f(y) = (wrap(A(y) - A*), E(y) - E*) / ARCSEC``. The solved commands' uncertainty is
the free terms' covariance ``C`` propagated through the implicit function theorem:
``dy/dtheta = -(df/dy)^-1 df/dtheta`` at the solution, ``var = diag(S C Sᵀ)`` (arcsec;
a posterior's covariance for a sampled model). The start is each solved joint's
``default`` from the given commands (paper: ``-turntable_*``), else the target
itself (a telescope's raw axes are close to where it points).

Every target gets a status, never a silent failure (:data:`STATUSES`):

- ``ok``: solved, the calibrated readout reaches the target within
  :data:`TOLERANCE_ARCSEC` in both channels, commands within the joints' ranges, the
  pose inside the measured envelope and the target inside the instrument's field
  (:mod:`isp_jax.apply.extent`);
- ``extrapolated``: solved and in range, but the pose leaves the envelope the
  calibration was measured over, or the target the instrument's field: the model is
  not known there (a model without a recorded envelope is not judged on it). A warning,
  not a failure: the target is reached. The envelope is judged in the space the poses
  were measured in, the *nominal* commands: the given ones and, for each solved joint,
  the command an ideal gimbal would take (the start below: its default from the given
  commands, the paper platform's ``-turntable_*``; else the target), against the
  measured box widened by :data:`isp_jax.apply.extent.MARGIN_DEG` (0.5°) on each side.
  The solved commands themselves differ from the nominal ones by the correction (up to
  a degree for the README's example grid), which is what the model was fitted to
  describe, so they are not judged against the box;
- ``out_of_range``: solved, but a command lies outside its joint's ``range_deg``;
- ``no_solution``: Newton did not converge to the target (singular Jacobian, e.g.
  at the zenith, or a direction the joints cannot reach);
- ``invalid_target``: the target is not finite or its elevation not within ±90°.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax._float64 import float64
from isp_jax.apply import extent
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.forward import readout_fn
from isp_jax.errors import InputError
from isp_jax.information.covariance import propagate
from isp_jax.runtime.buckets import bucket, pad_rows
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.units import ARCSEC, wrap_angle

__all__ = ["Correction", "correct", "STATUSES", "TOLERANCE_ARCSEC"]

STATUSES = ("ok", "extrapolated", "out_of_range", "no_solution", "invalid_target")
#: the largest miss (arcsec, each channel) of a solved target
TOLERANCE_ARCSEC = 1e-7
MAX_STEPS = 64


@dataclass(frozen=True)
class Correction:
    """The outcome of :func:`correct`; arrays of shape ``(n,)``.

    Attributes:
        commands: every command (radians), the solved ones NaN where the target was not
            reached (``no_solution``, ``invalid_target``).
        status: one of :data:`STATUSES` per target.
        miss_az, miss_el: calibrated readout minus target at the solution (arcsec).
        solved: the names of the solved commands.
        sd: solved command -> standard deviation (arcsec) from the covariance, or None
            when the model has none.
        extrapolated: True where the pose leaves the measured envelope; None when the
            model records none.
        in_field: True where the target lies in the instrument's field.
    """

    commands: dict[str, np.ndarray]
    status: np.ndarray
    miss_az: np.ndarray
    miss_el: np.ndarray
    solved: tuple[str, ...]
    sd: dict[str, np.ndarray] | None = None
    extrapolated: np.ndarray | None = None
    in_field: np.ndarray | None = None

    @property
    def ok(self) -> np.ndarray:
        return self.status == "ok"


def _given(model: Calibration, given: dict, shape) -> dict[str, np.ndarray]:
    wanted = [c for c in model.commands if c not in model.solved_commands]
    unknown = sorted(set(given) - set(wanted))
    missing = [c for c in wanted if c not in given]
    if unknown or missing:
        raise InputError(
            f"correct needs the commands {wanted} (it solves {list(model.solved_commands)}); "
            f"missing {missing}, not expected {unknown}"
        )
    return {k: np.broadcast_to(np.asarray(v, dtype=np.float64), shape) for k, v in given.items()}


def _start(model: Calibration, given, target_az, target_el) -> np.ndarray:
    """``(n, 2)``: each solved joint's default from ``given``, else the target."""
    out = []
    for k, name in enumerate(model.solved_commands):
        fallback = target_az if k == 0 else target_el
        joint = model.setup.joint_of(name) if model.setup is not None else None
        if joint is not None and joint.default is not None:
            try:
                value = model.setup.complete_commands(given | {
                    c: fallback for c in model.solved_commands if c != name
                })[name]  # fmt: skip
            except InputError:
                value = fallback
        else:
            value = fallback
        out.append(np.asarray(value, dtype=np.float64))
    return np.stack(np.broadcast_arrays(*out), axis=-1)


def _solver(model: Calibration):
    fixed = tuple(model.fixed.items())
    key = (model.kind, model.setup, model.names, fixed, model.mount, model.latitude_rad)
    return _compiled_solver(key, model.solved_commands)


@bounded_cache(64)
def _compiled_solver(key: tuple, names: tuple[str, str]):
    """The jitted, vmapped Newton solve of one model structure (cached: one compile)."""
    import optimistix as optx

    forward = readout_fn(*key)
    solver = optx.Newton(rtol=1e-13, atol=1e-9)

    def residual(y, args):
        theta, given, start, target = args
        cmd = given | {names[0]: start[0] + y[0] * ARCSEC, names[1]: start[1] + y[1] * ARCSEC}
        az, el = forward(theta, cmd)
        return jnp.stack([wrap_angle(az - target[0]) / ARCSEC, (el - target[1]) / ARCSEC])

    def one(theta, given, start, target):
        args = (theta, given, start, target)
        sol = optx.root_find(residual, solver, jnp.zeros(2), args, max_steps=MAX_STEPS,
                             throw=False)  # fmt: skip
        y = sol.value
        # implicit function theorem: dy/dtheta = -(df/dy)^-1 df/dtheta (arcsec per arcsec)
        d_y = jax.jacfwd(residual)(y, args)
        d_theta = jax.jacfwd(lambda t: residual(y, (t, given, start, target)))(theta)
        sens = -jnp.linalg.solve(d_y, d_theta.reshape(2, -1))
        return y, sol.result == optx.RESULTS.successful, residual(y, args), sens

    return small_program_jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def _in_range(model: Calibration, name: str, value: np.ndarray) -> np.ndarray:
    if model.setup is None:
        lo, hi = (-360.0, 360.0) if name in ("az", "ha") else (-90.0, 90.0)
    else:
        lo, hi = model.setup.joint_of(name).range_deg
    deg = np.degrees(value)
    return (deg >= lo) & (deg <= hi)


@float64
def correct(model: Calibration, target_az, target_el, given=None) -> Correction:
    """The commands of the last two joints that make ``model`` read ``(target_az, target_el)``.

    Args:
        model: a calibration (kinematic, paper or TPOINT).
        target_az, target_el: the readout the calibrated instrument should give (radians),
            broadcast together with ``given``.
        given: the commands of every other joint (radians); none for an alt-az mount.

    Returns:
        A :class:`Correction` with a status per target (module docstring).
    """
    if model.model_kind.not_invertible:
        raise InputError(model.model_kind.not_invertible)
    raw = getattr(given, "commands", given) or {}
    if not hasattr(raw, "items"):
        raise InputError(f"given: a mapping of command name -> radians, not {type(raw).__name__}")
    raw = dict(raw)
    try:
        t_az, t_el = np.asarray(target_az, dtype=float), np.asarray(target_el, dtype=float)
        shapes = [np.shape(v) for v in raw.values()]
        shape = np.broadcast_shapes(t_az.shape, t_el.shape, *shapes)
    except (TypeError, ValueError):
        raise InputError("target_az, target_el and given: angles (radians) of shapes that "
                         "broadcast together") from None  # fmt: skip
    given = _given(model, raw, shape)
    t_az, t_el = (np.broadcast_to(t, shape).reshape(-1) for t in (t_az, t_el))
    flat = {k: np.broadcast_to(v, shape).reshape(-1) for k, v in given.items()}
    valid = np.isfinite(t_az) & np.isfinite(t_el) & (np.abs(t_el) <= np.pi / 2)
    valid &= np.all([np.isfinite(v) for v in flat.values()], axis=0) if flat else True
    safe_az, safe_el = np.where(valid, t_az, 0.0), np.where(valid, t_el, 0.0)
    start = _start(model, flat, safe_az, safe_el)
    # each target is solved on its own: padded to a bucket, any number of targets up to it
    # reuses one compiled solve (the padding is dropped)
    n, size = t_az.size, bucket(t_az.size)
    y, converged, miss, sens = (np.asarray(a)[:n] for a in _solver(model)(
        jnp.asarray(model.values), {k: jnp.asarray(pad_rows(v, size)) for k, v in flat.items()},
        jnp.asarray(pad_rows(start, size)),
        jnp.asarray(pad_rows(np.stack([safe_az, safe_el], axis=-1), size)),
    ))  # fmt: skip
    solution = start + y * ARCSEC
    reached = converged & np.all(np.abs(miss) <= TOLERANCE_ARCSEC, axis=-1) & valid
    names = model.solved_commands
    in_range = np.all([_in_range(model, n, solution[:, k]) for k, n in enumerate(names)], axis=0)
    solved = {n: np.where(reached, solution[:, k], np.nan) for k, n in enumerate(names)}
    every = flat | solved
    # the envelope in the space the poses were measured in: the nominal commands (module
    # docstring), not the solved ones, which differ from them by the correction itself
    outside = extent.extrapolated(model, flat | {n: start[:, k] for k, n in enumerate(names)})
    field = extent.in_field(model, safe_az, safe_el) & valid
    doubtful = ~field | (False if outside is None else outside)
    status = np.where(~valid, "invalid_target", np.where(
        ~reached, "no_solution", np.where(~in_range, "out_of_range", np.where(
            doubtful, "extrapolated", "ok"))))  # fmt: skip
    sd = None
    if model.covariance is not None and len(model.names):
        var = propagate(sens, model.covariance)  # (n, 2)
        sd = {n: np.where(reached, np.sqrt(np.maximum(var[:, k], 0.0)), np.nan).reshape(shape)
              for k, n in enumerate(names)}  # fmt: skip
    return Correction(
        commands={c: every[c].reshape(shape) for c in model.commands},
        status=status.astype(str).reshape(shape),
        miss_az=np.where(valid, miss[:, 0], np.nan).reshape(shape),
        miss_el=np.where(valid, miss[:, 1], np.nan).reshape(shape),
        solved=names,
        sd=sd,
        extrapolated=None if outside is None else outside.reshape(shape),
        in_field=field.reshape(shape),
    )
