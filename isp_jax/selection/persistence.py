"""Do a carried sky model's harmonics persist? Their scale refitted on the new night.

A sky model carried to the next night (``fit NIGHT --from MODEL``) brings many harmonics
fitted on one night; on the runs here they persisted only in part
(``experiments/sky_model_carry_table.py``). Their summed correction at the new night's
stars, the field ``h = Z c`` (``c`` the carried coefficients), becomes one more linear
column with coefficient ``rho``, its **persistence** (1: they persist as fitted, 0: they
are gone), solved with the refresh's other terms in the one linear solve
(:func:`isp_jax.fitting.linear.solve_linear`):

    y - X_held t_held - X_c t_c - h  ≈  X_refit a + X_c (t - t_c) + h (rho - 1),

the refitted terms free, the model's constrained terms (the prior refresh of
:mod:`isp_jax.pointing.refresh`) under its covariance ``C`` as a Gaussian prior centred
on their values ``t_c``, the others held, and ``rho ~ N(1, PRIOR_WIDTH²)``: where the
new stars cannot tell (``h`` small or aligned with the other columns) ``rho`` stays at 1
and the refresh is the carried model. The width is fixed a priori, one unit, the size
of the question (kept or gone); it is not tuned to the nights here. The stars are
weighted by the refresh's noise ``sigma`` (the model's; in the held refresh the scatter
of the fit with ``rho`` free, ``rss / dof`` per coordinate), so both priors weigh against
the stars in the posterior's own units. The refresh's other terms refitted with the
harmonics held at ``rho`` times their values are this joint fit's (the joint posterior
mode, conditioned on its ``rho``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from isp_jax.fitting.linear import solve_linear
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.selection.selection import design

__all__ = ["PRIOR_WIDTH", "harmonic_persistence", "persistence_fit", "persistence_system"]

#: the prior's standard deviation of ``rho`` about 1 (module docstring)
PRIOR_WIDTH = 1.0


def persistence_system(run, terms: Mapping[str, float], refit: Sequence[str],
                       constrained: Sequence[str] = ()):  # fmt: skip
    """``(A, y, harmonics)`` of the persistence fit on ``run``'s fitted stars: columns the
    ``refit`` terms, the ``constrained`` ones and the harmonics' field ``h`` (last); the
    target less the held terms, the constrained ones at their values and ``h`` (arcsec,
    rows all azimuths then elevations); ``harmonics`` the held harmonics' names. None
    without held harmonics."""
    mount = getattr(run, "mount", "altaz")
    free = [n.upper() for n in (*refit, *constrained)]
    harmonics = [n for n in terms if harmonic_term(n, mount) is not None and n not in free]
    if not harmonics:
        return None
    # held terms and constrained ones at the model's values; the refitted from 0
    at_model = [n for n in terms if n not in harmonics and n not in free[: len(refit)]]
    columns, target = design(run, free)
    if at_model:
        target = target - design(run, at_model)[0] @ np.array([terms[n] for n in at_model])
    field = design(run, harmonics)[0] @ np.array([terms[n] for n in harmonics])
    return np.concatenate([columns, field[:, None]], axis=1), target - field, harmonics


def persistence_fit(matrix, target, n_refit: int, *, covariance=None, sigma_arcsec=None,
                    width: float = PRIOR_WIDTH, mask=None) -> dict | None:  # fmt: skip
    """``rho`` of :func:`persistence_system`'s ``(matrix, target)`` (module docstring), on
    the rows ``mask`` (default all): the first ``n_refit`` columns free, the next ones
    under ``covariance`` (arcsec², the constrained terms'), the stars' noise
    ``sigma_arcsec`` (None: the scatter of the fit with ``rho`` free). None when the stars
    leave no degree of freedom to tell that scatter (``rho`` is then the prior's)."""
    k = matrix.shape[1]
    precision = np.zeros((k, k))
    if covariance is not None and k - 1 > n_refit:
        inverse = np.linalg.inv(np.asarray(covariance, dtype=np.float64))
        precision[n_refit:-1, n_refit:-1] = (inverse + inverse.T) / 2  # symmetric to rounding
    sigma = sigma_arcsec
    if sigma is None:
        free = solve_linear(matrix, target, prior_precision=precision, mask=mask)
        if free.dof < 0.5:
            return None
        sigma = float(np.sqrt(free.rss / free.dof))
    a, y = matrix / sigma, target / sigma  # whitened: the priors in the stars' units
    data = solve_linear(a, y, prior_precision=precision, mask=mask)
    precision[-1, -1] = 1.0 / float(width) ** 2
    fit = solve_linear(a, y, prior_precision=precision, mask=mask)
    determined = data.rank == k
    return {
        "rho": 1.0 + float(fit.coef[-1]),
        "rho_se": float(np.sqrt(fit.covariance[-1, -1])),
        "rho_data": 1.0 + float(data.coef[-1]) if determined else None,
        "rho_data_se": float(np.sqrt(data.covariance[-1, -1])) if determined else None,
        "prior_width": float(width),
        "sigma_arcsec": float(sigma),
    }


def harmonic_persistence(run, terms: Mapping[str, float], refit: Sequence[str], *,
                         constrained: Sequence[str] = (), covariance=None,
                         sigma_arcsec: float | None = None,
                         width: float = PRIOR_WIDTH) -> dict | None:  # fmt: skip
    """The held harmonics' persistence on ``run`` (module docstring), or None without
    them: ``rho`` and ``rho_se`` (with its prior), ``rho_data`` and ``rho_data_se`` (its
    prior left out; None where the stars cannot determine it), ``prior_width``, the
    stars' ``sigma_arcsec`` and the ``harmonics`` scaled. ``constrained``, ``covariance``,
    ``sigma_arcsec``: the prior refresh's terms under the model's covariance and its
    noise. Too few stars to tell their scatter: ``rho`` is the prior's, 1 ± ``width``."""
    system = persistence_system(run, terms, refit, constrained)
    if system is None:
        return None
    matrix, target, harmonics = system
    found = persistence_fit(matrix, target, len(refit), covariance=covariance,
                            sigma_arcsec=sigma_arcsec, width=width)  # fmt: skip
    if found is None:
        found = {"rho": 1.0, "rho_se": float(width), "rho_data": None, "rho_data_se": None,
                 "prior_width": float(width), "sigma_arcsec": None}  # fmt: skip
    return found | {"harmonics": harmonics}
