"""The ``kinematic`` model kind: the exact chain of a setup, on grids and pointing runs.

Its forward model is :func:`isp_jax.models.chain.readout` of the setup with the error
terms as small rotations (radians inside, arcsec in ``theta``). On a pointing run the
setup is the mount's (``altaz`` or ``equat``, :data:`MOUNT_MODELS`), read at the raw
encoder angles; the TPOINT terms that are no rigid rotation (``TF``, ``TX``, ...) may be
freed beside the chain terms and are added at the pointed position, as TPOINT does (the
forward model's ``offset``, :mod:`isp_jax.kinds.base`). Each mount's first-order mapping
to TPOINT's names is :mod:`isp_jax.kinds.mounts.altaz` and
:mod:`isp_jax.kinds.mounts.equat`.

Default free set of a grid: the platform's own errors and the readout zeros, in this
order of preference: ``ac_zero_az, ac_zero_el``, then the zero offset of each platform
joint, then the axis tilts of each platform joint from the outermost inwards (paper
setup: ``platform_az_zero, platform_el_zero, platform_el_tilt_y, platform_el_tilt_z,
platform_az_tilt_x, platform_az_tilt_y``). The candidates are filtered on the grid
itself: a candidate is kept when the column-scaled Jacobian at zero errors of the kept
ones has smallest/largest singular value above ``DEFAULT_SELECT_RTOL`` (1e-3), see
:func:`isp_jax.information.identifiability.select_independent`. On the paper's 63-pose grid
with both channels all eight are kept; with the azimuth channel only ``ac_zero_el`` and
``platform_el_tilt_z`` go. A candidate left out is never dropped silently:
``Problem.info.dropped_terms`` names it, the combination it cannot be separated from
and how much of it each kept term absorbs (:meth:`KinematicKind.default_free_choice`);
``fit.json``, the report and the terminal say so, and the verdict is not trusted when it
can bias a kept term (:mod:`isp_jax.fitting.verdict`). Why these: the turntable is the
reference instrument (the paper's "high-precision turntable"), and on a counter-rotated
grid the Jacobian at zero errors shows exact first-order degeneracies among the rest:
``ac_zero_az = -turntable_az_zero``, ``mount_x = turntable_el_zero``, ``mount_z =
platform_az_zero = turntable_az_zero - turntable_el_tilt_z``, ``mount_y =
platform_az_tilt_y + platform_el_tilt_y``, ``mirror_collim_x = turntable_el_zero -
platform_az_tilt_x``, ``mirror_collim_z = turntable_az_zero - turntable_el_tilt_z -
platform_el_tilt_z`` (so mount and collimation terms are not separable from the
platform's), and near-degeneracies (relative singular values 2e-5 to 7e-3) between
``ac_zero_el`` and ``platform_el_zero`` once ``turntable_az_tilt_x`` is free, and
between each turntable axis tilt and the platform tilt about the same axis. One
representative per group is kept: the platform's term. Default free set of a run: the
mount's ``DEFAULT_FREE``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from isp_jax.errors import InputError
from isp_jax.information.identifiability import DroppedTerm, dropped_terms, select_independent
from isp_jax.kinds.base import UNIT, Forward, ModelKind, Term, mount_of
from isp_jax.kinds.grid import (
    grid_commands,
    grid_data,
    grid_design_data,
    grid_directions,
    grid_problem,
    grid_template,
    sigmas,
)
from isp_jax.kinds.mounts import altaz, equat
from isp_jax.kinds.run import run_problem
from isp_jax.models.setups import load_setup
from isp_jax.models.tpoint.terms import lookup
from isp_jax.runtime.kept import kept_value
from isp_jax.units import ARCSEC

__all__ = [
    "KinematicKind",
    "KIND",
    "DEFAULT_SELECT_RTOL",
    "MOUNT_MODELS",
    "mount_model",
    "mount_problem",
    "kinematic_candidates",
    "check_free",
    "altaz_kinematic_problem",
    "equat_kinematic_problem",
]

DEFAULT_SELECT_RTOL = 1e-3
#: the mounts with a kinematic model (:func:`mount_model`)
MOUNT_MODELS = ("altaz", "equat")


def mount_model(mount: str):
    """The module of ``mount``'s kinematic model: its ``SETUP``, ``DEFAULT_FREE``,
    ``LINEAR_TERMS`` and first-order TPOINT mapping (``TPOINT_FROM_CHAIN``, ``to_tpoint``)."""
    return {"altaz": altaz, "equat": equat}[mount]


def kinematic_candidates(setup) -> tuple[str, ...]:
    """The default free candidates of a kinematic setup, in order of preference."""

    setup = load_setup(setup)
    joints = setup.joints[setup.mount_after or 0 :]
    names = ["ac_zero_az", "ac_zero_el"] if setup.target == "mirror" else []
    names += [f"{j.name}_zero" for j in joints]
    for j in reversed(joints):
        names += [f"{j.name}_tilt_{a}" for a in j.tilt_axes]
    return tuple(names)


def check_free(
    free: Sequence[str] | None, setup: str, default: tuple[str, ...], linear: tuple[str, ...]
) -> tuple[str, ...]:
    """The free set: chain error names of ``setup`` and ``linear`` term names, distinct."""

    from isp_jax.models.chain import error_names  # JAX: loaded by the chain's work only

    names = default if free is None else tuple(free)
    valid = error_names(setup) + linear
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise InputError(f"free: unknown terms {unknown} for setup {setup!r}; valid: {valid}")
    if len(set(names)) != len(names) or not names:
        raise InputError(f"free: terms must be distinct and at least one; got {names}")
    return names


def _strip_rad(meaning: str) -> str:
    # chain.py documents values in radians; at the edges they are arcseconds.
    return meaning.removesuffix(" (rad)")


def _zero_jacobian(residual_fn, n_free: int, data) -> np.ndarray:
    import jax

    from isp_jax.information.jacobian import jacobian_fn

    with jax.enable_x64(True):
        ones = np.ones(np.shape(data["mask"]), dtype=np.float64)  # numpy in: fitting.single
        return np.asarray(jacobian_fn(residual_fn)(np.zeros(n_free), data, ones))


class KinematicKind(ModelKind):
    """The exact kinematic chain (module docstring)."""

    name = "kinematic"
    help = "the exact kinematic chain of the setup (grids: any setup; TPOINT runs: the mount's)"
    sources = ("grid", "run")
    jit_residuals = True

    def catalog(self, setup=None) -> tuple:
        from isp_jax.models.chain import error_terms

        return tuple(
            Term(name, UNIT, _strip_rad(meaning), role, (self.name,))
            for name, (meaning, role) in error_terms("paper" if setup is None else setup).items()
        )

    def forward(self, setup, free: tuple, held: tuple, mount: str = "altaz") -> Forward:
        from isp_jax.models.chain import error_names, readout

        chain_names = set(error_names(setup))
        names, n_free = (*free, *held), len(free)
        rigid = [k for k, n in enumerate(names) if n in chain_names]
        linear = {k: lookup(n, mount).basis for k, n in enumerate(names) if n not in chain_names}

        def value(theta, held_values, k):
            return theta[k] if k < n_free else held_values[k - n_free]

        def base(theta, held_values, commands):
            errors = {names[k]: value(theta, held_values, k) * ARCSEC for k in rigid}
            return readout(setup, errors, commands)

        def offset(theta, held_values, x, y, latitude):
            d_x, d_y = 0.0, 0.0
            for k, basis in linear.items():
                b_x, b_y = basis(x, y, latitude)
                v = value(theta, held_values, k)
                d_x, d_y = d_x + v * b_x, d_y + v * b_y
            return d_x, d_y

        return Forward(base, offset if linear else None)

    # ------------------------------------------------------------------ grids

    def default_free(self, source, setup="paper", fixed=None, sigma_arcsec=None):
        """The default free set of a grid (module docstring; a run: its mount's)."""
        return self.default_free_choice(source, setup, fixed, sigma_arcsec)[0]

    def default_free_choice(self, source, setup="paper", fixed=None, sigma_arcsec=None):
        """``(free, dropped)``: the default free set and the candidates the grid cannot
        separate, each a :class:`isp_jax.information.identifiability.DroppedTerm` naming the
        combination and what each kept term absorbs (``Problem.info.dropped_terms``):
        the verdict judges whether they can bias the kept terms."""

        if source.source_kind == "run":
            return mount_model(mount_of(source).name).DEFAULT_FREE, ()
        grid = source
        setup = load_setup(setup)
        fixed = dict(fixed or {})
        cands = tuple(n for n in kinematic_candidates(setup) if n not in fixed)
        held = tuple(fixed)
        channels = tuple(grid.channels)
        commands = grid_commands(grid, setup.commands, f"setup {setup.name!r}")
        commands |= grid_directions(grid, setup)
        sigma = sigmas(sigma_arcsec, channels)
        data = grid_data(grid, channels, sigma, list(fixed.values()), commands)
        fn = self.grid_residual_fn(setup, cands, held, channels)

        def choose():
            jac = _zero_jacobian(fn, len(cands), data)
            kept = select_independent(jac, cands, rtol=DEFAULT_SELECT_RTOL)
            dropped = dropped_terms(jac, cands, kept, rtol=DEFAULT_SELECT_RTOL)
            return {"kept": list(kept), "dropped": [d.to_json() for d in dropped]}

        # the Jacobian at zero does not depend on the readouts: a re-measured pose plan keeps
        # its choice across command-line runs (isp_jax.runtime.kept_value)
        plan = [np.ascontiguousarray(data[k], dtype=np.float64).tobytes()
                for k in ("held", "mask", "sigma")]  # fmt: skip
        plan += [np.ascontiguousarray(commands[c], dtype=np.float64).tobytes() for c in commands]
        plan += [repr(setup.to_dict()), repr(cands), repr(held), repr(channels),
                 repr(tuple(commands))]  # fmt: skip
        choice = kept_value("default_free_choice", plan, choose)
        dropped = (DroppedTerm.from_json(d, DEFAULT_SELECT_RTOL) for d in choice["dropped"])
        return tuple(choice["kept"]), tuple(dropped)

    def grid_problem(self, grid, setup, free, fixed, sigma_arcsec):
        setup = load_setup("paper" if setup is None else setup)
        return grid_problem(
            self, grid, setup, free, fixed, sigma_arcsec,
            channels=lambda free, fixed: tuple(grid.channels),
            default_free=lambda fixed: self.default_free_choice(grid, setup, fixed, sigma_arcsec),
            what=f"setup {setup.name!r}",
        )  # fmt: skip

    # ------------------------------------------------------------------ runs

    def run_problem(self, run, setup, free, sigma_arcsec: float, fixed=None):
        if not (setup is None or setup in ("paper", *MOUNT_MODELS)):
            raise InputError(f"a pointing run uses setup 'altaz' or 'equat', not {setup!r}")
        return mount_problem(run, mount_of(run).name, free, sigma_arcsec)

    def tpoint_mapping(self, setup):
        name = getattr(setup, "name", setup)
        return mount_model(name) if name in MOUNT_MODELS else None

    def calibration_problem(self, calibration, source):
        sigma = calibration.statistics.get("sigma_arcsec")
        held = {k: v for k, v in calibration.fixed.items() if v}
        if source.source_kind == "grid":
            fixed = {k: v for k, v in held.items() if k not in calibration.names}
            return self.problem(source, calibration.setup, calibration.names, fixed, sigma)
        if held:
            raise InputError(f"terms held at non-zero values {sorted(held)} are not supported here")
        sigma = float(sigma) if isinstance(sigma, int | float) else None
        return self.problem(source, calibration.setup.name, calibration.names, None, sigma)

    # ------------------------------------------------------------------ designs

    def design_template(self, setup, free, noise_arcsec, first, second):
        return grid_template(self, setup, free, noise_arcsec, first, second)

    def design_data(self, problem, setup, channels, first, second) -> dict:
        return grid_design_data(problem, setup, channels, first, second)

    def unknown_terms(self, names, setup=None, mount: str = "altaz") -> tuple[list, tuple]:
        """The setup's chain terms, and TPOINT terms added to the chain (as pointing runs
        use them)."""
        from isp_jax.models.chain import error_names

        valid = error_names(setup)
        unknown = []
        for n in (n for n in names if n not in valid):
            try:
                lookup(n, mount)
            except InputError:
                unknown.append(n)
            if ":" in n:  # a drift term needs each star's covariate: the tpoint model's only
                unknown.append(n)
        return unknown, valid


KIND = KinematicKind()


def mount_problem(run, mount: str, free, sigma_arcsec: float = 1.0):
    """The ``kinematic`` Problem of ``run`` on the chain of ``mount`` (its setup).

    ``free``: chain error names of the mount's setup and its linear TPOINT terms;
    default the mount's ``DEFAULT_FREE``. Residuals and masks as in
    :func:`isp_jax.kinds.tpoint.tpoint_problem` (on sky, arcsec).
    """

    model = mount_model(mount)
    names = check_free(free, model.SETUP, model.DEFAULT_FREE, model.LINEAR_TERMS)
    fn = KIND.run_residual_fn(load_setup(model.SETUP), names, (), mount)
    return run_problem(
        run,
        names,
        fn,
        model=KIND.name,
        sigma_arcsec=sigma_arcsec,
        info={"setup": model.SETUP},
    )


def altaz_kinematic_problem(run, free: Sequence[str] | None = None, *, sigma_arcsec: float = 1.0):
    """The ``kinematic`` Problem (setup ``"altaz"``) of a pointing run.

    ``free``: chain error names (:func:`isp_jax.models.chain.error_names` of ``"altaz"``)
    and optionally ``"TF"``, ``"TX"``; default
    :data:`isp_jax.kinds.mounts.altaz.DEFAULT_FREE`.
    """
    return mount_problem(run, "altaz", free, sigma_arcsec)


def equat_kinematic_problem(run, free: Sequence[str] | None = None, *, sigma_arcsec: float = 1.0):
    """The ``kinematic`` Problem (setup ``"equat"``) of an equatorial pointing run.

    ``free``: chain error names of ``"equat"`` and optionally
    :data:`isp_jax.kinds.mounts.equat.LINEAR_TERMS`; default its ``DEFAULT_FREE``.
    Residuals: hour-angle offsets times ``cos D``, then declination offsets (arcsec).
    """
    if not mount_of(run).equatorial:
        raise InputError("the equatorial kinematic model needs an ': EQUAT' run", path=run.source)
    return mount_problem(run, "equat", free, sigma_arcsec)
