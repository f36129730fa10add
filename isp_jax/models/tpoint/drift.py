"""Drift terms: a TPOINT term whose coefficient varies linearly with a per-star covariate.

``NAME:COVARIATE`` (``IA:time``, ``IE:temperature``; case-insensitive, written upper case
in results like every term name: ``IA:TIME``) is the rate of change of the term
``NAME`` with the covariate, about the run's mean of it. Its correction at star ``i`` is
the term's own correction per arcsec times the centred covariate::

    (dX_i, dY_i) = rate * basis_NAME(X_i, Y_i) * (c_i - mean(c))

with ``mean(c)`` over every observation of the run (masked ones too, so that masking
stars does not move it). So ``IA:time`` is d(IA)/d(hour) in arcsec per hour, and ``IA``
beside it is the index at the run's mean time. The design column of a drift term is the
term's on-sky column (``dA cos E``, ``dE``) times the centred covariate. At bare
positions (``predict``, ``correct``, ``export``) a model is taken at the run's mean
covariate: its drift terms add nothing there.

The covariates (:data:`COVARIATES`) and their units: ``time`` in hours since the run's
first star (solar hours; the MMT logs give the sidereal time of each star, unwrapped
over 24 h and divided by 1.0027379), ``temperature`` (deg C) and ``pressure`` (mbar).
A run holds them in ``covariates``, one value per observation, where its file gives them
(``docs/formats/tpoint.md``). Temperature and pressure come from the site record, one
value per run (:data:`PER_RUN`): within one run they do not vary, and a drift with them
is fitted over several nights, centred on the mean over the nights' stars
(:func:`pooled_centres`) instead of each run's own mean.
"""

from __future__ import annotations

import numpy as np

from isp_jax.errors import InputError
from isp_jax.models.tpoint.term_base import TpointTerm, namespace

__all__ = ["COVARIATES", "SEPARATOR", "split_drift", "drift_term", "centred_covariate",
           "term_unit", "SIDEREAL_PER_SOLAR", "hours_from_sidereal", "PER_RUN",
           "pooled_centres"]  # fmt: skip

#: the covariates a drift term may follow, and the unit of each
COVARIATES = {"time": "hour", "temperature": "deg C", "pressure": "mbar"}
#: the covariates of one value per run (its site record): centred over several nights
PER_RUN = ("temperature", "pressure")
#: between a term's name and its covariate's: ``IA:time``
SEPARATOR = ":"
#: sidereal hours per solar hour (a star's sidereal time advances this much faster)
SIDEREAL_PER_SOLAR = 1.002737909350795


def split_drift(name: str) -> tuple[str, str] | None:
    """``"IA:time"`` -> ``("IA", "time")``; None for a name without ``:``.

    InputError when the covariate is not one of :data:`COVARIATES`.
    """
    term, sep, covariate = name.strip().partition(SEPARATOR)
    if not sep:
        return None
    covariate = covariate.strip().lower()
    if covariate not in COVARIATES or not term.strip():
        raise InputError(
            f"drift term {name!r}: write NAME{SEPARATOR}COVARIATE with a covariate of "
            f"{', '.join(COVARIATES)} (e.g. IA{SEPARATOR}time, arcsec per hour)"
        )
    return term.strip().upper(), covariate


def drift_term(name: str, term: TpointTerm) -> TpointTerm:
    """The drift of ``term`` with the covariate of ``name`` (module docstring).

    Its ``basis`` at bare positions (``predict``, ``correct``, ``export``, the envelope of
    a fit) is zero: there a model is taken at the run's mean covariate, where a drift
    contributes nothing. On a run, :func:`isp_jax.kinds.run.term_columns` and the
    ``tpoint`` problem evaluate it with the run's covariates.
    """
    base, covariate = split_drift(name)
    unit = COVARIATES[covariate]

    def basis(x, y, latitude=0.0, xp=None):
        xp = namespace(x, y) if xp is None else xp
        zero = xp.zeros_like(xp.asarray(y, dtype=xp.float64))
        return zero, zero

    return TpointTerm(
        f"{base}{SEPARATOR}{covariate.upper()}",
        f"rate of change of {base} with {covariate} (arcsec per {unit}): {term.meaning}",
        f"({term.equation}) x ({covariate} - run mean), per {unit}",
        basis,
        term.mount,
    )


def term_unit(name: str) -> str:
    """``"arcsec/hour"`` (etc.) for a drift term, ``"arcsec"`` for any other name."""
    _, sep, covariate = name.partition(SEPARATOR)
    unit = COVARIATES.get(covariate.strip().lower()) if sep else None
    return "arcsec" if unit is None else f"arcsec/{unit}"


def centred_covariate(covariates: dict, name: str, *, source: str = "<memory>",
                      centre: float | None = None) -> np.ndarray:  # fmt: skip
    """The covariate of drift term ``name`` minus ``centre`` (default its mean over the run;
    module docstring).

    InputError when the run has no such covariate, or, without ``centre``, when it does not
    vary over the run (the drift would then be the term itself, or nothing).
    """
    base, covariate = split_drift(name)
    values = (covariates or {}).get(covariate)
    if values is None:
        given = ", ".join(covariates or {}) or "none"
        raise InputError(
            f"{base}{SEPARATOR}{covariate}: the run {source} gives no per-star {covariate}"
            f" (its covariates: {given}); leave {base}{SEPARATOR}{covariate} out"
        )
    values = np.asarray(values, dtype=np.float64)
    if centre is not None:
        return values - float(centre)
    centred = values - values.mean()
    if not np.any(np.abs(centred) > 1e-12 * max(1.0, float(np.abs(values).max()))):
        several = (
            " (one value per run, from its site record: a drift with it needs several nights,"
            " isp-jax fit A.dat B.dat ...)"
            if covariate in PER_RUN
            else ""
        )
        raise InputError(
            f"{base}{SEPARATOR}{covariate}: the {covariate} does not vary over the run"
            f" {source}{several}; a drift with it is not determined"
        )
    return centred


def pooled_centres(covariates: list[dict], names) -> dict[str, float]:
    """The centres of the per-run covariates (:data:`PER_RUN`) that ``names`` drift with,
    over several nights: the mean over every star of every night (``covariates`` one dict
    per night). Per-star covariates (``time``) stay centred on each night's own mean.

    InputError when such a covariate does not vary between the nights.
    """
    centres = {}
    for name in names:
        found = split_drift(name)
        if found is None or found[1] not in PER_RUN or found[1] in centres:
            continue
        covariate = found[1]
        if any(covariate not in (c or {}) for c in covariates):
            raise InputError(f"{name}: not every night gives its {covariate} (site record)")
        values = np.concatenate([np.asarray(c[covariate], np.float64) for c in covariates])
        if np.ptp(values) <= 1e-12 * max(1.0, float(np.abs(values).max())):
            raise InputError(f"{name}: the {covariate} (one value per night, from its site"
                             " record) does not vary between the nights given; a drift with it"
                             " needs nights of different " + covariate)  # fmt: skip
        centres[covariate] = float(values.mean())
    return centres


def hours_from_sidereal(sidereal_hours) -> np.ndarray:
    """Solar hours since the first star from each star's sidereal time (hours, in file order).

    Each step between consecutive stars is taken modulo 24 h into [-12, 12) h (the wrap of
    sidereal time at 24 h; stars of a run are less than 12 h apart), and sidereal hours are
    turned into solar ones (:data:`SIDEREAL_PER_SOLAR`).
    """
    st = np.asarray(sidereal_hours, dtype=np.float64)
    steps = np.mod(np.diff(st) + 12.0, 24.0) - 12.0
    return np.concatenate([[0.0], np.cumsum(steps)]) / SIDEREAL_PER_SOLAR
