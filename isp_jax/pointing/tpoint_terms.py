"""TPOINT's standard linear alt-az pointing terms and the ``tpoint`` Problem.

TPOINT writes the terms (``shared/data/pointing/README.md``; arcsec, the
correction takes the raw position to the true one, ``true = raw + d``) with
the azimuth ``A_S`` counted from South::

    dA = -IA - AN sin A_S tan E - AW cos A_S tan E - CA sec E - NPAE tan E
    dE = +IE - AN cos A_S + AW sin A_S - TF cos E - TX cot E

This library counts azimuth from North (``A = A_S + pi``, so
``sin A_S = -sin A`` and ``cos A_S = -cos A``), which turns them into::

    dA = -IA + AN sin A tan E + AW cos A tan E - CA sec E - NPAE tan E
    dE = +IE + AN cos A - AW sin A - TF cos E - TX cot E

and these are the equations coded below. They are fitted on the sky: the
azimuth residual is multiplied by ``cos E`` (a great-circle offset), so the
``tan E`` and ``sec E`` factors become ``sin E`` and 1 and stay finite at the
zenith. The terms are evaluated at the observed (true) position. On the MMT
run (``mmt_k_and_e_20210821.dat``) this choice reproduces the published
eight-term coefficients to 0.004 arcsec (0.003 of their standard errors);
evaluating the terms at the raw position moves them by up to 0.06 arcsec
(AN), and fitting the azimuth coordinate instead of the sky by up to 0.9.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from isp_jax.data import require_enough
from isp_jax.errors import InputError
from isp_jax.pointing.tpoint_file import PointingRun
from isp_jax.problem import Problem

__all__ = [
    "TpointTerm",
    "TPOINT_TERMS",
    "DEFAULT_TERMS",
    "parse_terms",
    "corrections",
    "tpoint_problem",
    "run_problem",
    "ARCSEC",
]

ARCSEC = np.pi / 648000.0
#: the lowest elevation at which cot E (TX) is evaluated
MIN_TX_ELEVATION_RAD = np.deg2rad(1.0)


@dataclass(frozen=True)
class TpointTerm:
    """One TPOINT term: its name, meaning, and ``(dA, dE)`` per arcsec at ``(A, E)``.

    ``basis(az_rad, el_rad)`` returns the azimuth and elevation corrections
    (arcsec, azimuth along the azimuth coordinate, not yet times ``cos E``)
    of a term of value 1 arcsec; azimuth counted from North.
    """

    name: str
    meaning: str
    equation: str
    basis: Callable


def _zero(el):
    return jnp.zeros_like(el)


TPOINT_TERMS: dict[str, TpointTerm] = {
    t.name: t
    for t in (
        TpointTerm("IA", "azimuth index (encoder zero) error", "dA = -IA",
                   lambda a, e: (-jnp.ones_like(e), _zero(e))),
        TpointTerm("IE", "elevation index (encoder zero) error", "dE = +IE",
                   lambda a, e: (_zero(e), jnp.ones_like(e))),
        TpointTerm("CA", "left-right collimation error (line of sight vs elevation axis)",
                   "dA = -CA sec E", lambda a, e: (-1.0 / jnp.cos(e), _zero(e))),
        TpointTerm("NPAE", "non-perpendicularity of the azimuth and elevation axes",
                   "dA = -NPAE tan E", lambda a, e: (-jnp.tan(e), _zero(e))),
        TpointTerm("AN", "azimuth axis tilt towards North (misalignment N-S)",
                   "dA = +AN sin A tan E, dE = +AN cos A (A from North)",
                   lambda a, e: (jnp.sin(a) * jnp.tan(e), jnp.cos(a))),
        TpointTerm("AW", "azimuth axis tilt towards West (misalignment E-W)",
                   "dA = +AW cos A tan E, dE = -AW sin A (A from North)",
                   lambda a, e: (jnp.cos(a) * jnp.tan(e), -jnp.sin(a))),
        TpointTerm("TF", "tube flexure (Hooke's law, proportional to cos E)",
                   "dE = -TF cos E", lambda a, e: (_zero(e), -jnp.cos(e))),
        TpointTerm("TX", "tube flexure proportional to cot E", "dE = -TX cot E",
                   lambda a, e: (_zero(e), -1.0 / jnp.tan(e))),
    )
}  # fmt: skip
DEFAULT_TERMS = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")


def parse_terms(terms: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"IA,IE,..."`` or a sequence of names (case-insensitive) -> validated names."""
    if terms is None:
        return DEFAULT_TERMS
    words = terms.split(",") if isinstance(terms, str) else list(terms)
    names = tuple(w.strip().upper() for w in words if w.strip())
    unknown = [n for n in names if n not in TPOINT_TERMS]
    if unknown:
        raise InputError(
            f"unknown TPOINT term(s) {', '.join(unknown)}; the terms are {', '.join(TPOINT_TERMS)}"
        )
    if len(set(names)) != len(names) or not names:
        raise InputError(f"terms must be distinct and at least one; got {terms!r}")
    return names


def corrections(values_arcsec, names: Sequence[str], az_rad, el_rad):
    """The model's ``(dA, dE)`` in arcsec (``true = raw + d``) at azimuth (from North), elevation.

    ``values_arcsec[k]`` is the value of term ``names[k]``. ``dA`` is along
    the azimuth coordinate (multiply by ``cos E`` for the offset on the sky).
    """
    d_az = jnp.zeros_like(jnp.asarray(el_rad, dtype=jnp.float64))
    d_el = d_az
    for k, name in enumerate(names):
        basis_az, basis_el = TPOINT_TERMS[name].basis(az_rad, el_rad)
        d_az = d_az + values_arcsec[k] * basis_az
        d_el = d_el + values_arcsec[k] * basis_el
    return d_az, d_el


def _wrap(angle_rad):
    """Angle difference wrapped to [-pi, pi)."""
    return jnp.mod(angle_rad + jnp.pi, 2.0 * jnp.pi) - jnp.pi


@functools.lru_cache(maxsize=64)
def _residual_fn(names: tuple[str, ...]):
    """One residual function per term tuple, so compiled fits are reused across runs."""

    def residual_fn(theta, data):
        """On-sky residuals, arcsec: ``[(dA_obs - dA) cos E ..., (dE_obs - dE) ...]``."""
        d_az, d_el = corrections(theta, names, data["obs_az"], data["obs_el"])
        seen_az = _wrap(data["obs_az"] - data["raw_az"]) / ARCSEC
        seen_el = (data["obs_el"] - data["raw_el"]) / ARCSEC
        r_az = (seen_az - d_az) * jnp.cos(data["obs_el"])
        return jnp.concatenate([r_az, seen_el - d_el], axis=-1)

    return residual_fn


def run_data(run: PointingRun, sigma_arcsec: float = 1.0) -> dict:
    """The ``data`` dict of a run: angles (radians), ``sigma`` and ``mask`` for both channels."""
    if not (np.isfinite(sigma_arcsec) and sigma_arcsec > 0):
        raise InputError(f"sigma_arcsec must be a positive number, got {sigma_arcsec!r}")
    used = (~run.masked).astype(np.float64)
    return {
        "obs_az": jnp.asarray(run.obs_az),
        "obs_el": jnp.asarray(run.obs_el),
        "raw_az": jnp.asarray(run.raw_az),
        "raw_el": jnp.asarray(run.raw_el),
        "sigma": jnp.full(2 * run.n_obs, float(sigma_arcsec)),
        "mask": jnp.asarray(np.concatenate([used, used])),
    }


def check_tx_elevation(run: PointingRun, names) -> None:
    low = np.abs(run.obs_el[~run.masked]) < MIN_TX_ELEVATION_RAD
    if "TX" in names and np.any(low):
        line = int(run.lines[~run.masked][np.argmax(low)])
        raise InputError(
            "TX (cot E) is infinite at the horizon: mask the observations below 1 deg",
            path=run.source,
            line=line,
        )


def tpoint_problem(
    run: PointingRun, terms: str | Sequence[str] | None = None, *, sigma_arcsec: float = 1.0
) -> Problem:
    """The ``tpoint`` :class:`Problem` of ``run``: theta = term values (arcsec, ``names`` order).

    Residuals (arcsec) are the on-sky azimuth offsets ``(A_obs - A_raw - dA) cos E``
    for every observation, then the elevation offsets ``E_obs - E_raw - dE``;
    masked observations have mask 0 in both channels. ``sigma_arcsec`` is
    the per-coordinate noise assumed for both (the fit scales standard
    errors by the residual variance, so its value sets only the weights).
    """
    names = parse_terms(terms)
    return run_problem(run, names, _residual_fn(names), model="tpoint", sigma_arcsec=sigma_arcsec)


def run_problem(run, names, residual_fn, *, model: str, sigma_arcsec=1.0, meta=None) -> Problem:
    """The :class:`Problem` of a pointing run for any model of its on-sky residuals.

    Shared by the TPOINT terms and the exact alt-az chain: the same data, mask,
    channel layout (azimuth offsets of every observation, then elevation) and
    provenance; only the free names and the residual function differ.
    """
    check_tx_elevation(run, names)
    require_enough(2 * run.n_used, len(names), run.source)
    return Problem(
        names=names,
        units=("arcsec",) * len(names),
        residual_fn=residual_fn,
        data=run_data(run, sigma_arcsec),
        channels=np.array(["az"] * run.n_obs + ["el"] * run.n_obs),
        theta0=jnp.zeros(len(names)),
        model=model,
        meta={
            "source": run.source,
            "caption": run.caption,
            "setup": "altaz",
            "azimuth_convention": "North=0, East=90 (converted from TPOINT's South=0)",
            "n_obs": run.n_obs,
            "n_masked": int(np.sum(run.masked)),
            "residuals": "on sky: dA cos E, dE",
            **(meta or {}),
        },
    )
