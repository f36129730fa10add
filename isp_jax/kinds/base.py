"""The interface of a model kind (:class:`ModelKind`), its mounts, and what every kind
derives from its one forward model.

A kind writes its forward model once, for one structure (the free and the held terms),
as a :class:`Forward`::

    position = base(theta, held, commands) + offset(theta, held, at) * ARCSEC

``base`` is what the commands alone give (the kinematic chain, eq. 34's η plus the
gimbal terms, or TPOINT's raw encoder position), ``offset`` (arcsec, or None) the terms
that are evaluated at the pointed position ``at``, as TPOINT evaluates them. From it,
here and nowhere else:

- the residuals of a grid, observed minus ``base`` (:meth:`ModelKind.grid_residual_fn`);
- the residuals of a pointing run on the sky, ``(obs - base)/ARCSEC - offset(obs)``,
  azimuth-like times ``cos`` of the elevation-like coordinate
  (:meth:`ModelKind.run_residual_fn`);
- the readouts of a saved calibration, the fixed point ``p = base + offset(p)``
  (:meth:`ModelKind.readout_fn`), which predictions and corrections use.

Fits, posteriors and designs use the residual functions of the kind's problems.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.source import is_source
from isp_jax.models.setups import load_setup
from isp_jax.runtime.after_import import array_namespace
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.units import ARCSEC, wrap_angle

__all__ = ["FIXED_POINT_STEPS", "Term", "UNIT", "Forward", "Mount", "MOUNTS", "mount_of",
           "ModelKind", "joined"]  # fmt: skip

#: the display unit of every term's value
UNIT = "arcsec"

#: iterations of the fixed points ``p = base + offset(p)``; each gains about three digits
#: (the offsets' derivatives are a few 1e-3 at most), so eight reach float64 precision
FIXED_POINT_STEPS = 8


@dataclass(frozen=True)
class Term:
    """One error term.

    Attributes:
        name: the catalog name (e.g. ``"platform_el_tilt_y"``, ``"az_zero"``, ``"NPAE"``).
        unit: display unit of its value (``"arcsec"``).
        meaning: one line.
        equation: its formula (paper, tpoint) or kinematic role (first-order
            effect on the readouts ``(δA, δE)``).
        models: the model kinds it belongs to.
    """

    name: str
    unit: str
    meaning: str
    equation: str
    models: tuple[str, ...]


@dataclass(frozen=True)
class Mount:
    """A telescope mount of pointing runs.

    Attributes:
        name: ``"altaz"`` or ``"equat"`` (the ``mount`` of a ``PointingRun``).
        commands: the names of its two coordinates (the commands of its models).
        labels: the coordinates in words (figure axes).
        equatorial: hour angle and declination (no horizon, no sky quiver map).
        azimuth_convention, residuals: the mount's conventions, for reports.
    """

    name: str
    commands: tuple[str, str]
    labels: tuple[str, str]
    equatorial: bool
    azimuth_convention: str
    residuals: str


MOUNTS: dict[str, Mount] = {
    m.name: m
    for m in (
        Mount("altaz", ("az", "el"), ("azimuth (N = 0, E = 90)", "elevation"), False,
              "North=0, East=90 (A_N = 180 - A_S, TPOINT: South=0, East=90)",
              "on sky: dA cos E, dE"),
        Mount("equat", ("ha", "dec"), ("hour angle", "declination"), True,
              "hour angle, positive West (H = LST - RA)", "on sky: dH cos D, dD"),
    )
}  # fmt: skip


def mount_of(source) -> Mount:
    """The :class:`Mount` of a pointing run (its ``mount``) or of a mount name."""
    name = source if isinstance(source, str) else getattr(source, "mount", "altaz")
    if name not in MOUNTS:
        raise InputError(f"mount {name!r} is not one of {', '.join(MOUNTS)}")
    return MOUNTS[name]


@dataclass(frozen=True)
class Forward:
    """The forward model of one structure of a kind (module docstring).

    Attributes:
        base: ``(theta, held, commands) -> (x, y)`` radians; ``theta`` the free terms and
            ``held`` the held ones, arcsec, in the structure's order.
        offset: ``(theta, held, x, y, latitude) -> (dx, dy)`` arcsec at the position
            ``(x, y)``, or None when no term depends on the position.
    """

    base: Callable
    offset: Callable | None = None


def joined(parts):
    """``jnp.concatenate(parts)`` written as slice updates of a zero vector.

    Same values; but XLA's CPU backend fuses a concatenation with the whole chain behind
    it, which is slow under vmap + jvp (a batched Jacobian); the updates keep them apart.
    """
    import jax.numpy as jnp

    out = jnp.zeros((sum(p.shape[0] for p in parts),), dtype=jnp.result_type(*parts))
    start = 0
    for p in parts:
        out = out.at[start : start + p.shape[0]].set(p)
        start += p.shape[0]
    return out


def _numpy_fixed_point(step, x, y) -> np.ndarray:
    """``p = step(x, y, p)`` from ``p = (x, y)``, :data:`FIXED_POINT_STEPS` times, in numpy:
    ``(2, *poses)``. A step acts pose by pose, so at a pose the last step left unchanged it
    would return its input again: each step is evaluated only at the poses the previous one
    moved, the same values bit for bit (most poses reach float64 precision in four or five
    steps, the last steps move a few ulps at a few poses)."""
    shape = np.broadcast_shapes(np.shape(x), np.shape(y))
    x, y = (np.broadcast_to(v, shape).ravel() for v in (x, y))
    p = np.stack([x, y])
    moving = None  # every pose, while every pose moves
    for _ in range(FIXED_POINT_STEPS):
        if moving is None:
            new = step(x, y, p)
            moved = np.any(new != p, axis=0)
            p = new
            moving = None if moved.all() else np.flatnonzero(moved)
        else:
            new = step(x[moving], y[moving], p[:, moving])
            moved = np.any(new != p[:, moving], axis=0)
            p[:, moving] = new
            moving = moving[moved]
        if moving is not None and not moving.size:
            break
    return p.reshape(2, *shape)


def as_float(value) -> float:
    """A ``sigma_arcsec`` value as a float; InputError for text, a bool or a non-number."""
    if isinstance(value, str | bytes | bool):  # float("2") would read a string: not a number
        raise InputError(f"sigma_arcsec must be a number (arcsec), got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"sigma_arcsec={value!r} is not a number (arcsec)") from None


def _python_loop(lower: int, upper: int, body, value):
    """``lax.fori_loop``'s meaning, in Python (the numpy readouts)."""
    for i in range(lower, upper):
        value = body(i, value)
    return value


class ModelKind(abc.ABC):
    """A model kind: its terms, its one forward model, its problems and its defaults.

    A kind subclasses this, sets the class attributes, writes :meth:`catalog` and
    :meth:`forward` and, for what it does, the methods marked *kind* below (the others
    say that the kind does not do it); the derived functions (residuals, readouts) come
    with the base class. One instance per kind is registered in
    :data:`isp_jax.kinds.KINDS`.
    """

    #: the name: ``build_problem(model=...)``, ``--model``, model.json ``"kind"``
    name: str = ""
    #: one line for the command line's help
    help: str = ""
    #: the sources it fits: ``"grid"`` (a measured grid), ``"run"`` (a pointing run)
    sources: tuple[str, ...] = ()
    #: a calibration of the kind carries a ``Setup`` (else only a mount)
    needs_setup: bool = True
    #: its terms are TPOINT's names (``--terms``, ``model.mod`` written as fitted)
    tpoint_names: bool = False
    #: why :func:`isp_jax.apply.correct` cannot invert it (None: it can)
    not_invertible: str | None = None
    #: the setups whose grids it fits (None: every setup)
    grid_setups: tuple[str, ...] | None = None
    #: the setup of its designs when none is given
    default_setup: str = "paper"
    #: jit the grid residual function (one traced program shared by every trace of a solve)
    jit_residuals: bool = False
    #: its residuals are linear in the free terms (TPOINT's terms): a fit is one linear
    #: solve (:func:`isp_jax.fitting.linear.solve_linear`) instead of an iterative one
    linear: bool = False

    # ------------------------------------------------------------------ kind

    @abc.abstractmethod
    def catalog(self, setup=None) -> tuple:
        """The :class:`Term` entries of the kind on ``setup``, in display order."""

    def commands(self, setup, mount: str = "altaz") -> tuple[str, ...]:
        """*kind*: the commands its readouts read, chain order."""
        return tuple(setup.commands)

    @abc.abstractmethod
    def forward(self, setup, free: tuple, held: tuple, mount: str = "altaz") -> Forward:
        """The forward model of the structure (``free``, ``held`` names; module docstring)."""

    def default_free(self, source, setup=None, fixed=None, sigma_arcsec=None) -> tuple:
        """*kind*: the default free set of ``source`` (a Grid or a PointingRun)."""
        raise InputError(f"model {self.name!r} has no default free set for this source")

    def default_free_choice(self, source, setup=None, fixed=None, sigma_arcsec=None):
        """``(free, dropped)``: the default free set and the candidates the source cannot
        separate (:class:`isp_jax.information.identifiability.DroppedTerm`; none by default)."""
        return self.default_free(source, setup, fixed, sigma_arcsec), ()

    def grid_problem(self, grid, setup, free, fixed, sigma_arcsec):
        """*kind*: the Problem of a measured grid (:mod:`isp_jax.kinds.grid`)."""
        raise InputError(f"model {self.name!r} is not for a grid")

    #: whether terms of a pointing run's model can be held at given values (``fixed=``)
    holds_run_terms: bool = False

    def run_problem(self, run, setup, free, sigma_arcsec: float, fixed=None):
        """*kind*: the Problem of a pointing run (:func:`isp_jax.kinds.run.run_problem`);
        ``fixed`` (name -> arcsec) only where :attr:`holds_run_terms`."""
        raise InputError(f"model {self.name!r} is not for a pointing run")

    def calibration_problem(self, calibration, source):
        """*kind*: the Problem of ``source`` with a saved calibration's free and fixed terms."""
        raise InputError(f"model {self.name!r} cannot be evaluated on data")

    def design_setup(self, setup):
        """*kind*: the ``Setup`` its designs use for ``setup`` (None: :attr:`default_setup`)."""

        return load_setup(self.default_setup if setup is None else setup)

    def design_template(self, setup, free, noise_arcsec: float, first, second):
        """*kind*: the Problem of candidate poses ``(first, second)`` (radians)."""
        raise InputError(f"model {self.name!r} has no designs")

    def design_data(self, problem, setup, channels, first, second) -> dict:
        """*kind*: ``problem.data`` at other poses ``(first, second)``, readouts at zero."""
        raise InputError(f"model {self.name!r} has no designs")

    def tpoint_mapping(self, setup):
        """*kind*: the module mapping its terms to TPOINT's names (``TPOINT_FROM_CHAIN``,
        ``to_tpoint``) for ``setup``, or None."""
        return None

    # ------------------------------------------------------------------ derived

    def problem(self, source, setup=None, free=None, fixed=None, sigma_arcsec=None):
        """The least-squares Problem of ``source`` (a ``Grid`` or a ``PointingRun``).

        What :func:`isp_jax.build.build_problem` returns for ``model=self.name``.
        """
        if not is_source(source):
            raise InputError(f"source must be a Grid or a PointingRun, got {type(source).__name__}")
        if source.source_kind == "grid":
            problem = self.grid_problem(source, setup, free, fixed, sigma_arcsec)
        else:
            if fixed and not self.holds_run_terms:
                raise InputError(
                    f"fixed= is not supported for a pointing run's {self.name} model (a model "
                    "of TPOINT terms holds them); leave the term out of free"
                )
            if isinstance(sigma_arcsec, Mapping):
                raise InputError(
                    "sigma_arcsec for a pointing run is one number (arcsec on the sky)"
                )
            sigma = 1.0 if sigma_arcsec is None else as_float(sigma_arcsec)
            mount = mount_of(source).name
            name = getattr(setup, "name", setup)
            if name not in (None, "paper", mount):  # "paper" is the default: not given
                raise InputError(
                    f"setup: a pointing run is read through its own {mount} mount; setup "
                    f"{name!r} does not apply (give setup={mount!r} or leave it out)"
                )
            problem = self.run_problem(source, setup, free, sigma, fixed=fixed or None)
        # the plausibility verdict checks a stated sigma only (an argument or a grid's σ column)
        return problem.with_info(sigma_stated=sigma_arcsec is not None
                                 or problem.info.sigma_from_grid)  # fmt: skip

    def term_names(self, setup=None) -> tuple[str, ...]:
        """The names of :meth:`catalog`'s terms."""
        return tuple(t.name for t in self.catalog(setup))

    def unknown_terms(self, names, setup=None, mount: str = "altaz") -> tuple[list, tuple]:
        """``(unknown, valid)``: the ``names`` that are not this kind's terms (a saved model's
        check), and the valid names."""
        valid = self.term_names(setup)
        return [n for n in names if n not in valid], valid

    def accepts(self, what: str) -> bool:
        """True when the kind fits a ``"grid"`` or a ``"run"``."""
        return what in self.sources

    def complete(self, setup, mount: str, given: Mapping) -> dict:
        """All the commands the readouts read (radians) from ``given`` (defaults filled in)."""
        return dict(setup.complete_commands(given))

    def ideal(self, setup, commands, mount: str = "altaz"):
        """The readout of the same setup without errors (radians)."""
        return self.readout_fn(setup, (), (), mount)(np.zeros(0), commands)

    @bounded_cache(256)  # kinds are registered singletons: self is one key part
    def readout_fn(self, setup, free: tuple, fixed: tuple, mount="altaz", latitude_rad=0.0):
        """The jitted ``readout(theta, commands) -> (x, y)`` radians of one structure (cached).

        ``fixed``: ``(name, arcsec)`` pairs, baked in. The fixed point of the forward model
        (:meth:`plain_readout_fn`, its loop one ``lax.fori_loop``).
        """
        import jax

        fn = self.plain_readout_fn(setup, free, fixed, mount, latitude_rad, jax.lax.fori_loop)
        return small_program_jit(fn)

    def plain_readout_fn(self, setup, free: tuple, fixed: tuple, mount="altaz",
                         latitude_rad=0.0, loop=None):  # fmt: skip
        """:meth:`readout_fn` uncompiled, in the array namespace of its inputs: numpy for
        numpy (a linear kind's forward model is then numpy throughout, no JAX). ``loop``:
        ``loop(lower, upper, body, init)`` (default: numpy's :func:`_numpy_fixed_point`,
        else a Python loop)."""
        forward = self.forward(setup, tuple(free), tuple(n for n, _ in fixed), mount)
        values = [v for _, v in fixed]

        def fn(theta, commands):
            xp = array_namespace(theta, *commands.values())
            held = xp.asarray(values, dtype=xp.result_type(float))
            x, y = forward.base(theta, held, commands)
            if forward.offset is None:
                return x, y

            def step(base_x, base_y, p):
                d_x, d_y = forward.offset(theta, held, p[0], p[1], latitude_rad)
                return xp.stack([base_x + d_x * ARCSEC, base_y + d_y * ARCSEC])

            if loop is None and xp is np:
                p = _numpy_fixed_point(step, x, y)
            else:
                start = xp.stack(xp.broadcast_arrays(x, y))
                p = (loop or _python_loop)(0, FIXED_POINT_STEPS, lambda _, q: step(x, y, q), start)
            return p[0], p[1]

        return fn

    @bounded_cache(256)
    def grid_residual_fn(self, setup, free: tuple, held: tuple, channels: tuple):
        """``residual_fn(theta, data)`` of a grid (cached: equal arguments share compiles).

        ``[wrap(readout_az - az) ..., readout_el - el ...]`` arcsec, the ``channels`` given;
        the held terms' values are ``data["held"]`` (arcsec).
        """

        forward = self.forward  # a bound method: the residuals' key names the kind

        def residual_fn(theta, data):
            az, el = forward(setup, free, held).base(theta, data["held"], data["commands"])
            parts = {
                "az": lambda: wrap_angle(data["readout_az"] - az) / ARCSEC,
                "el": lambda: (data["readout_el"] - el) / ARCSEC,
            }
            return joined([parts[c]() for c in channels])

        # jit: every trace inside a solve (value, JVP, vmap) reuses one traced jaxpr.
        return small_program_jit(residual_fn) if self.jit_residuals else residual_fn

    @bounded_cache(256)
    def run_residual_fn(self, setup, free: tuple, held: tuple, mount: str):
        """``residual_fn(theta, data)`` of a pointing run, on the sky, arcsec (cached)::

            [wrap(X_obs - X) cos Y_obs - dX cos Y_obs ..., Y_obs - Y - dY ...]

        ``(X, Y)`` the forward model's base at the raw angles, ``(dX, dY)`` its offset at
        the observed position; held values in ``data["held"]`` (arcsec).
        """
        forward = self.forward
        first, second = mount_of(mount).commands

        def residual_fn(theta, data):
            xp = array_namespace(theta, *data.values())  # numpy for numpy: no JAX
            model = forward(setup, free, held, mount)
            values = data["held"] if held else xp.zeros(0)
            raw = {first: data["raw_az"], second: data["raw_el"]}
            x, y = model.base(theta, values, raw)
            r_x = wrap_angle(data["obs_az"] - x) / ARCSEC
            r_y = (data["obs_el"] - y) / ARCSEC
            if model.offset is not None:
                at = data["obs_az"], data["obs_el"]
                d_x, d_y = model.offset(theta, values, *at, data["latitude"])
                r_x, r_y = r_x - d_x, r_y - d_y
            return xp.concatenate([r_x * xp.cos(data["obs_el"]), r_y], axis=-1)

        return residual_fn

    def __repr__(self) -> str:
        return f"<model kind {self.name!r}>"
