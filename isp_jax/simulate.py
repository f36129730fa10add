"""Simulated measured grids from the exact forward model.

:func:`simulate_grid` commands a setup (:mod:`isp_jax.models.setups`) at poses of
its two envelope commands, the others at their defaults (the paper setup: turntable at
``(Ω, α)``, platform at ``(-Ω, -α)``, the paper's calibration), reads the target
exactly (:func:`isp_jax.models.chain.readout`) with the given error terms, and adds
independent Gaussian readout noise. With no error terms the platform is ideal
and only the geometric effect remains: η of eq. 34 in the azimuth channel
(readout ``-η`` to leading order) and the elevation coupling the paper calls
"minute".

The result is a :class:`isp_jax.data.Grid` whose ``comments`` carry the
provenance (``simulated``, setup, truth, noise, seed), so a file written with
:func:`isp_jax.data.write_grid` says what it is.

Only grids that ``isp-jax fit`` reads are made: every command within its joint's
``range_deg``, a mirror's readouts within the autocollimator's field
(``±MAX_READOUT_DEG`` = 5°, :mod:`isp_jax.data`), and truths within
``±MAX_TRUTH_ARCSEC`` = 36000 arcsec (10°, the box of the default prior of a
term: error terms are misalignments, not turns); anything else is an
:class:`~isp_jax.errors.InputError` that names the first offending pose.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from isp_jax._arguments import check_option
from isp_jax._float64 import float64
from isp_jax.data import MAX_READOUT_DEG, Grid, directions_from_history, paper_poses
from isp_jax.errors import InputError
from isp_jax.models import chain
from isp_jax.models.setups import Setup, load_setup
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.units import ARCSEC

__all__ = ["simulate_grid", "provenance_comments", "MAX_TRUTH_ARCSEC"]

#: the largest error term a simulation accepts (arcsec): the default prior's box, 10°
MAX_TRUTH_ARCSEC = 36000.0

_readout = small_program_jit(chain.readout, static_argnums=0)


def _check_truth(setup: Setup, truth_arcsec: Mapping[str, float] | None) -> dict[str, float]:
    """Truth values by name (arcsec), checked against the setup's error names."""
    if truth_arcsec is not None and not isinstance(truth_arcsec, Mapping):
        raise InputError(f"truth_arcsec must map error terms to arcsec, got "
                         f"{type(truth_arcsec).__name__}")  # fmt: skip
    truth = dict(truth_arcsec or {})
    valid = chain.error_names(setup)
    unknown = sorted(set(truth) - set(valid))
    if unknown:
        raise InputError(
            f"truth: unknown error terms {unknown} for setup {setup.name!r}; "
            f"valid: {', '.join(valid)}"
        )
    checked = {}
    for name, value in truth.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"truth: {name} must be a number of arcsec, got {value!r}")
        if not math.isfinite(value):
            raise InputError(f"truth: {name} must be finite, got {value!r}")
        if not abs(value) <= MAX_TRUTH_ARCSEC:
            raise InputError(
                f"truth: {name} = {value:.6g} arcsec is not an error term of a gimbal "
                f"(|term| <= {MAX_TRUTH_ARCSEC:g} arcsec = 10 deg): is it in arcsec?"
            )
        checked[name] = float(value)
    return checked


def _check_poses(poses) -> tuple[np.ndarray, np.ndarray]:
    if poses is None:
        return paper_poses()
    try:
        omega, alpha = (np.asarray(p, dtype=np.float64) for p in poses)
    except (TypeError, ValueError):
        raise InputError("poses: expected a pair (first_rad, second_rad) of arrays") from None
    if omega.ndim != 1 or omega.shape != alpha.shape or omega.size == 0:
        raise InputError(
            f"poses: need two 1-D arrays of one length, got {omega.shape}, {alpha.shape}"
        )
    if not (np.all(np.isfinite(omega)) and np.all(np.isfinite(alpha))):
        raise InputError("poses: angles must be finite")
    return omega, alpha


def _check_noise(noise_arcsec) -> float:
    if isinstance(noise_arcsec, bool) or not isinstance(noise_arcsec, int | float):
        raise InputError(f"noise_arcsec must be a number, got {noise_arcsec!r}")
    if not (math.isfinite(noise_arcsec) and noise_arcsec >= 0):
        raise InputError(f"noise_arcsec must be finite and >= 0, got {noise_arcsec!r}")
    return float(check_option("noise_arcsec", float(noise_arcsec)))


def _pose(setup: Setup, omega, alpha, i: int) -> str:
    first, second = setup.envelope
    return (f"pose {i + 1}: {first} {math.degrees(omega[i]):.6g}, "
            f"{second} {math.degrees(alpha[i]):.6g} deg")  # fmt: skip


def _check_reach(setup: Setup, commands, omega, alpha) -> None:
    """Every command within its joint's ``range_deg`` (as :func:`isp_jax.data.read_grid`)."""
    for joint in setup.joints:
        deg = np.degrees(np.asarray(commands[joint.command], dtype=np.float64))
        low, high = joint.range_deg
        bad = np.flatnonzero((deg < low) | (deg > high))
        if bad.size:
            raise InputError(
                f"poses: {bad.size} of {deg.size} poses command {joint.command} outside its "
                f"joint's range [{low:g}, {high:g}] deg (first {_pose(setup, omega, alpha, bad[0])}"
                f": {joint.command} = {deg[bad[0]]:.6g} deg); keep the poses within the range"
            )


def _check_field(setup: Setup, az, el, omega, alpha) -> None:
    """A mirror's readouts within the autocollimator's field (as ``read_grid`` checks)."""
    if setup.target != "mirror":
        return
    worst = np.maximum(np.abs(np.degrees(az)), np.abs(np.degrees(el)))
    bad = np.flatnonzero(~(worst <= MAX_READOUT_DEG))
    if bad.size:
        raise InputError(
            f"poses: {bad.size} of {worst.size} poses read outside the autocollimator's field "
            f"(+-{MAX_READOUT_DEG:g} deg; first {_pose(setup, omega, alpha, bad[0])}: readout "
            f"{worst[bad[0]]:.4g} deg): a grid fit cannot read; narrow the poses, or check the "
            "truth and the noise"
        )


def _pose_text(setup: Setup) -> str:
    """E.g. ``"turntable_az, turntable_el given; platform_az = -turntable_az, ..."``."""
    text = f"{', '.join(setup.envelope)} given"
    rest = [
        f"{j.command} = {j.default if j.default is not None else 0}"
        for j in setup.joints
        if j.command not in setup.envelope
    ]
    return f"{text}; {', '.join(rest)}" if rest else text


def provenance_comments(
    *, setup, truth_arcsec: Mapping[str, float], noise_arcsec: float, seed: int, n_poses: int
) -> tuple[str, ...]:
    """The ``#`` comment lines that say a grid is simulated, and how."""
    setup = load_setup(setup)
    truth = json.dumps(dict(truth_arcsec), sort_keys=True) if truth_arcsec else "{} (ideal)"
    return (
        "SIMULATED grid, not a measurement (isp_jax.simulate.simulate_grid, exact forward model)",
        f"simulated: setup={setup.name}, {n_poses} poses, {_pose_text(setup)}",
        f"simulated: truth_arcsec={truth}",
        f"simulated: noise_arcsec={noise_arcsec!r} (independent Gaussian, each readout)",
        f"simulated: seed={seed}",
    )


@float64
def simulate_grid(
    *,
    setup: Setup | str = "paper",
    truth_arcsec: Mapping[str, float] | None = None,
    noise_arcsec: float = 0.0,
    seed: int = 0,
    poses: tuple[np.ndarray, np.ndarray] | None = None,
) -> Grid:
    """A simulated measured grid: exact readouts of ``setup`` with ``truth_arcsec``, plus noise.

    Args:
        setup: a built-in setup name, a setup TOML file or a :class:`Setup`.
        truth_arcsec: error-term values by name (:func:`isp_jax.models.chain.error_names`),
            arcsec; missing terms are zero, ``None`` is the ideal platform.
        noise_arcsec: standard deviation of the Gaussian noise added to each readout.
        seed: seed of the noise (numpy ``default_rng``): the same seed gives the same grid.
        poses: ``(first_rad, second_rad)``, the setup's two ``envelope`` commands (paper:
            the turntable's ``(Ω, α)``); default the paper's 63 poses. The other commands
            take their joints' defaults (paper: the platform at ``(-Ω, -α)``), else 0.

    Returns:
        A :class:`~isp_jax.data.Grid` (float64 radians) whose comments carry the provenance.

    Raises:
        InputError: an unknown or absurd truth term, bad noise or seed, poses that are not
            two 1-D arrays of one length, a command outside its joint's
            ``range_deg`` or a readout outside the autocollimator's field (module docstring).
    """
    setup = load_setup(setup)
    truth = _check_truth(setup, truth_arcsec)
    noise = _check_noise(noise_arcsec)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    seed = check_option("seed", int(seed))  # the CLI's bound (numpy's legacy 32-bit seeds)
    omega, alpha = _check_poses(poses)
    # Every term is passed (zeros included) so one compiled readout serves every truth.
    errors_rad = {
        name: jnp.asarray(truth.get(name, 0.0) * ARCSEC, dtype=jnp.float64)
        for name in chain.error_names(setup)
    }
    commands = setup.pose_commands(jnp.asarray(omega), jnp.asarray(alpha))
    _check_reach(setup, commands, omega, alpha)
    # a joint with backlash moved to each pose from the one before (the poses' order)
    directions = {j.direction_command: directions_from_history(np.asarray(commands[j.command]))
                  for j in setup.joints if j.direction_command}  # fmt: skip
    moved = {**commands, **{k: jnp.asarray(v) for k, v in directions.items()}}
    az, el = (np.asarray(r, dtype=np.float64) for r in _readout(setup, errors_rad, moved))
    draws = np.random.default_rng(int(seed)).standard_normal((2, omega.size))
    az, el = az + noise * ARCSEC * draws[0], el + noise * ARCSEC * draws[1]
    _check_field(setup, az, el, omega, alpha)
    comments = provenance_comments(
        setup=setup, truth_arcsec=truth, noise_arcsec=noise, seed=int(seed), n_poses=omega.size
    )
    return Grid(
        {k: np.asarray(v, dtype=np.float64) for k, v in commands.items()},
        readout_az=az,
        readout_el=el,
        source="simulated",
        comments=comments,
        directions=directions,
    )
