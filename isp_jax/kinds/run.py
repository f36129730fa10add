"""The :class:`~isp_jax.problem.Problem` layout of a pointing run, shared by the kinds.

:func:`run_problem` lays out any model of a run's on-sky residuals (azimuth
offsets ``dA cos E`` of every observation, then elevation offsets, arcsec)
with its data, mask and provenance; the ``tpoint`` kind
(:func:`isp_jax.kinds.tpoint.tpoint_problem`) uses it for TPOINT's linear terms,
the ``kinematic`` kind (:mod:`isp_jax.kinds.kinematic`) for a mount's chain.
"""

from __future__ import annotations

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.kinds.base import mount_of
from isp_jax.models.tpoint.drift import centred_covariate, split_drift, term_unit
from isp_jax.models.tpoint.terms import lookup
from isp_jax.problem import Problem, ProblemInfo

__all__ = ["run_problem", "run_data", "term_columns", "MIN_TX_ELEVATION_RAD"]

#: the lowest elevation at which cot E (TX) is evaluated
MIN_TX_ELEVATION_RAD = np.deg2rad(1.0)


def run_data(run: PointingRun, sigma_arcsec: float = 1.0) -> dict:
    """The ``data`` dict of a run: angles (radians), ``sigma`` and ``mask`` for both channels."""
    if not (np.isfinite(sigma_arcsec) and sigma_arcsec > 0):
        raise InputError(f"sigma_arcsec must be a positive number, got {sigma_arcsec!r}")
    used = (~run.masked).astype(np.float64)
    # numpy: a linear model is solved with numpy and never imports JAX; the compiled
    # programs take numpy arguments as they are
    return {
        "obs_az": np.asarray(run.obs_az, np.float64),
        "obs_el": np.asarray(run.obs_el, np.float64),
        "raw_az": np.asarray(run.raw_az, np.float64),
        "raw_el": np.asarray(run.raw_el, np.float64),
        "latitude": np.asarray(run.latitude_rad, np.float64),
        "sigma": np.full(2 * run.n_obs, float(sigma_arcsec)),
        "mask": np.concatenate([used, used]),
    }


def term_columns(run: PointingRun, names, used=None, centres=None) -> np.ndarray:
    """The on-sky columns ``(dX cos Y, dY)`` per arcsec of each term at the ``used`` stars
    (default: the fitted ones), shape ``(2 n, len(names))``: all first coordinates, then
    the second ones. A drift term ``NAME:COVARIATE`` (:mod:`isp_jax.models.tpoint.drift`)
    has the column of ``NAME`` times the run's covariate less its centre (``centres`` by
    covariate, default the run's mean; InputError when the run lacks it)."""
    used = ~np.asarray(run.masked, bool) if used is None else np.asarray(used, bool)
    x, y, phi = run.obs_az[used], run.obs_el[used], run.latitude_rad
    mount = getattr(run, "mount", "altaz")
    cols = []
    for name in names:
        drift = split_drift(name)
        bx, by = lookup(drift[0] if drift else name, mount).basis(x, y, phi)
        column = np.concatenate([np.asarray(bx) * np.cos(y), np.asarray(by) * np.ones_like(y)])
        if drift:
            factor = centred_covariate(getattr(run, "covariates", {}), name, source=run.source,
                                       centre=(centres or {}).get(drift[1]))  # fmt: skip
            column = column * np.tile(factor[used], 2)
        cols.append(column)
    return np.stack(cols, axis=1) if cols else np.zeros((2 * int(used.sum()), 0))


def check_tx_elevation(run: PointingRun, names) -> None:
    """InputError naming the line when TX (cot E) is fitted on a star below 1 degree."""
    low = np.abs(run.obs_el[~run.masked]) < MIN_TX_ELEVATION_RAD
    bases = {found[0] if (found := split_drift(n)) else n for n in names}
    if {"TX", "TX10"} & bases and np.any(low):
        used = np.flatnonzero(~run.masked)[np.argmax(low)]
        line = int(run.lines[used]) if len(run.lines) == run.n_obs else None
        raise InputError(
            "TX (cot E) is infinite at the horizon: mask the observations below 1 deg",
            path=run.source,
            line=line,
        )


def check_finite(run: PointingRun, names) -> None:
    """InputError naming the term and line where a term is infinite at a fitted star."""
    mount = mount_of(run).name
    used = ~run.masked
    for name in names:
        drift = split_drift(name)
        term = lookup(drift[0] if drift else name, mount)
        bx, by = term.basis(run.obs_az, run.obs_el, run.latitude_rad)
        bad = ~(np.isfinite(np.asarray(bx)) & np.isfinite(np.asarray(by))) & used
        if np.any(bad):
            raise InputError(
                f"term {name} is infinite at this observation: mask it or leave {name} out",
                path=run.source,
                line=int(run.lines[np.argmax(bad)]),
            )


def check_enough(run: PointingRun, n_terms: int) -> None:
    """InputError unless the fitted stars give at least as many residuals as terms."""
    if 2 * run.n_used < n_terms:
        raise InputError(
            f"{2 * run.n_used} usable residuals ({run.n_used} stars) for {n_terms} terms:"
            " observe more stars or fit fewer terms",
            path=run.source,
        )


def run_problem(
    run,
    names,
    residual_fn,
    *,
    model: str,
    sigma_arcsec=1.0,
    info=None,
    check_terms=False,
    prior_rows: int = 0,
    array_api: bool = False,
) -> Problem:
    """The :class:`Problem` of a pointing run for any model of its on-sky residuals.

    Shared by the TPOINT terms and the exact chains: the same data, mask,
    channel layout (azimuth offsets of every observation, then elevation) and
    provenance; only the free names and the residual function differ.
    ``check_terms``: every name is a TPOINT term, checked finite at the fitted stars.
    ``prior_rows``: the terms a Gaussian prior will constrain (a refresh's), which the
    stars need not determine. ``array_api``: the residual function runs on numpy as on
    ``jax.numpy`` (:attr:`isp_jax.problem.Problem.array_api`).
    """
    mount = mount_of(run)
    if not mount.equatorial:
        check_tx_elevation(run, names)
    if check_terms:
        check_finite(run, names)
    check_enough(run, len(names) - prior_rows)
    return Problem(
        names=names,
        units=tuple(term_unit(n) for n in names),
        residual_fn=residual_fn,
        data=run_data(run, sigma_arcsec),
        channels=np.array(["az"] * run.n_obs + ["el"] * run.n_obs),
        theta0=np.zeros(len(names)),
        model=model,
        array_api=array_api,
        info=ProblemInfo(
            **{"source": run.source, "setup": mount.name, "mount": mount.name, **(info or {})}
        ),  # fmt: skip
    )
