"""The ``tpoint`` model kind: TPOINT's linear terms of a telescope mount, on pointing runs.

Its forward model is TPOINT's ``true = raw + d(true)``: the base is the raw (encoder)
position, the offset the terms' corrections (:func:`isp_jax.models.tpoint.terms.corrections`,
standard terms of the mount and generic harmonics) at the pointed position. Residuals
(arcsec) are the on-sky azimuth offsets ``(A_obs - A_raw - dA) cos E`` of every
observation, then the elevation offsets ``E_obs - E_raw - dE`` (hour angle and
declination for an equatorial run). Default free set: the mount's default terms
(:func:`isp_jax.models.tpoint.terms.parse_terms` of None).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.kinds.base import MOUNTS, UNIT, Forward, ModelKind, Term, mount_of
from isp_jax.kinds.run import run_problem, term_columns
from isp_jax.models.setups import load_setup
from isp_jax.models.tpoint.drift import split_drift
from isp_jax.models.tpoint.term_base import namespace
from isp_jax.models.tpoint.terms import MOUNT_TERMS, corrections, parse_terms, split_fixed

__all__ = ["TpointKind", "KIND", "tpoint_problem"]


class TpointKind(ModelKind):
    """TPOINT's linear terms (module docstring)."""

    name = "tpoint"
    help = "TPOINT's terms of a telescope mount (pointing runs)"
    sources = ("run",)
    needs_setup = False
    tpoint_names = True
    default_setup = "altaz"
    linear = True  # corrections linear in the terms, evaluated at the observed position

    def catalog(self, setup=None) -> tuple:
        """The standard terms of the mount named by ``setup`` (alt-az for any other)."""

        name = getattr(setup, "name", setup)
        table = MOUNT_TERMS[name if name in MOUNTS else self.default_setup]
        return tuple(
            Term(t.name, UNIT, t.meaning, t.equation, (self.name,)) for t in table.values()
        )

    def commands(self, setup, mount: str = "altaz") -> tuple[str, ...]:
        return mount_of(mount).commands

    def complete(self, setup, mount: str, given) -> dict:
        commands = self.commands(setup, mount)
        missing = [c for c in commands if c not in given]
        if missing:
            raise InputError(f"missing commands {missing} of the TPOINT model")
        return {c: given[c] for c in commands}

    def forward(self, setup, free: tuple, held: tuple, mount: str = "altaz") -> Forward:
        # numpy for numpy inputs, jax.numpy inside the compiled programs (term_base.namespace)
        names = (*free, *held)
        first, second = mount_of(mount).commands

        def base(theta, held_values, commands):
            xp = namespace(commands[first], commands[second])
            return tuple(xp.broadcast_arrays(commands[first], commands[second]))

        def offset(theta, held_values, x, y, latitude):
            xp = namespace(theta, held_values)
            values = xp.concatenate([xp.asarray(theta), xp.asarray(held_values)]) if held else theta
            return corrections(values, names, x, y, mount=mount, latitude_rad=latitude)

        return Forward(base, offset)

    def ideal(self, setup, commands, mount: str = "altaz"):
        first, second = mount_of(mount).commands
        xp = namespace(commands[first], commands[second])
        return xp.broadcast_arrays(xp.asarray(commands[first]), xp.asarray(commands[second]))

    def default_free(self, source, setup=None, fixed=None, sigma_arcsec=None) -> tuple:
        return parse_terms(None, mount_of(source).name)

    holds_run_terms = True

    def run_problem(self, run, setup, free, sigma_arcsec: float, fixed=None):
        if fixed and free is None:  # the default terms, less those held
            held = {k.strip().upper() for k in fixed}
            free = [n for n in parse_terms(None, mount_of(run).name) if n not in held]
        return tpoint_problem(run, free, sigma_arcsec=sigma_arcsec, fixed=fixed)

    def calibration_problem(self, calibration, source):
        if source.source_kind == "grid":
            raise InputError("a TPOINT model applies to pointing runs, not to grids")
        sigma = calibration.statistics.get("sigma_arcsec")
        sigma = float(sigma) if isinstance(sigma, int | float) else None
        return tpoint_problem(
            source, calibration.names, fixed=calibration.fixed, sigma_arcsec=sigma or 1.0
        )

    def design_setup(self, setup):
        found = load_setup(self.default_setup if setup in (None, "paper") else setup)
        if found.name != self.default_setup:
            raise InputError(
                f"model 'tpoint' designs an alt-az mount: use setup 'altaz', not {found.name!r}"
            )
        return found

    def design_template(self, setup, free, noise_arcsec, first, second):
        run = PointingRun(first, second, first, second, np.zeros(first.shape, dtype=bool))
        return self.problem(run, setup, free, None, noise_arcsec)

    def design_data(self, problem, setup, channels, first, second) -> dict:
        data = dict(problem.data)
        for key, value in (("obs_az", first), ("obs_el", second)):
            data[key] = value
            data[key.replace("obs", "raw")] = value
        return data

    def unknown_terms(self, names, setup=None, mount: str = "altaz") -> tuple[list, tuple]:
        parse_terms(list(names), mount)  # InputError naming the unknown ones and the valid
        return [], ()


KIND = TpointKind()


def tpoint_problem(
    run,
    terms: str | Sequence[str] | None = None,
    *,
    sigma_arcsec: float = 1.0,
    fixed: dict[str, float] | None = None,
    prior_rows: int = 0,
):
    """The ``tpoint`` Problem of ``run``: theta = term values (arcsec, ``names`` order).

    ``terms``: standard terms of the run's mount and generic harmonics
    (:mod:`isp_jax.models.tpoint.harmonics`); a name written ``=NAME`` is held
    fixed (TPOINT's notation), at ``fixed[NAME]`` arcsec or 0. ``fixed`` may
    also name fixed terms directly. Residuals as in the module docstring; masked
    observations have mask 0 in both channels. ``sigma_arcsec`` is the per-coordinate
    noise assumed for both (the fit scales standard errors by the residual variance,
    so it sets only weights). ``prior_rows``: terms a prior will constrain
    (:func:`isp_jax.kinds.run.run_problem`).
    """
    mount = mount_of(run)
    free, held = split_fixed(terms) if terms is not None else (None, ())
    names = parse_terms(free, mount.name)
    values = {k.upper(): float(v) for k, v in (fixed or {}).items()}
    held = tuple(dict.fromkeys((*held, *values)))
    if held:
        parse_terms(held, mount.name)
    if set(held) & set(names):
        raise InputError(f"terms {sorted(set(held) & set(names))} are both free and fixed")
    words = [w.lstrip("=").strip() for w in (terms.split(",") if isinstance(terms, str) else
             terms or ())]  # fmt: skip
    order = [w.upper() for w in words if w.strip()] if terms is not None else list(names)
    order += [k for k in held if k not in order]
    residual_fn, drift_data = _drift_residual_fn(run, names, held, mount.name)
    problem = run_problem(
        run, names, residual_fn, model=KIND.name,
        sigma_arcsec=sigma_arcsec, check_terms=True, prior_rows=prior_rows,
        info={"term_order": tuple(order)}, array_api=True,
    )  # fmt: skip
    if drift_data is not None:
        problem = dataclasses.replace(problem, data={**problem.data, "drift": drift_data})
    if not held:
        return problem
    fixed_values = {k: values.get(k, 0.0) for k in held}
    data = {**problem.data, "held": np.asarray(list(fixed_values.values()), np.float64)}
    return dataclasses.replace(problem, data=data, fixed=fixed_values)


def _drift_residual_fn(run, names, held, mount: str):
    """The residual function of ``names`` (free) and ``held`` on ``run``, and the drift
    terms' columns or None.

    Drift terms ``NAME:COVARIATE`` (:mod:`isp_jax.models.tpoint.drift`) are linear in their
    rates: their on-sky columns at every star (:func:`isp_jax.kinds.run.term_columns`)
    go into ``data["drift"]``, and the residuals of the other terms lose ``columns @ rates``
    (the free rates, then the held ones of ``data["held"]``).
    """

    def split(seq):
        drift = [k for k, n in enumerate(seq) if split_drift(n) is not None]
        return [k for k in range(len(seq)) if k not in drift], drift

    (free_p, free_d), (held_p, held_d) = split(names), split(held)
    if not free_d and not held_d:
        return KIND.run_residual_fn(None, names, held, mount), None
    everyone = np.ones(run.n_obs, bool)  # masked stars keep their rows (data["mask"] is 0)
    drift_names = [names[k] for k in free_d] + [held[k] for k in held_d]
    columns = term_columns(run, drift_names, everyone)
    base = KIND.run_residual_fn(None, tuple(names[k] for k in free_p),
                                tuple(held[k] for k in held_p), mount)  # fmt: skip
    free_p, free_d, held_p, held_d = (np.asarray(k, int) for k in (free_p, free_d, held_p, held_d))

    def residual_fn(theta, data):
        xp = namespace(theta, *data.values())
        theta = xp.asarray(theta)
        rates = theta[free_d]
        if held_d.size:
            rates = xp.concatenate([rates, data["held"][held_d]])
        plain = {**data, "held": data["held"][held_p]} if held_p.size else data
        return base(theta[free_p], plain) - data["drift"] @ rates

    return residual_fn, columns
