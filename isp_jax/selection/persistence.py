"""Do a carried sky model's harmonics persist? Their scale refitted on the new night.

A sky model carried to the next night (``fit NIGHT --from MODEL``) brings many harmonics
fitted on one night; on the runs here they persisted only in part
(``experiments/sky_model_carry_table.py``). What persists or not is what the sky model
adds to the standard terms: its harmonics' summed correction at the new night's stars
``h = Z c`` (``c`` the carried coefficients) **and** the shift ``delta`` of the standard
terms that came with them (the model's standard terms less their least-squares values on
the same stars without the harmonics, ``model.json``'s
``statistics.standard_terms_without_harmonics``; zero where the model does not say).
That field ``g = h + X delta`` becomes one more linear column with coefficient ``rho``,
its **persistence**: 1, the sky model as carried; 0, the standard terms fitted without
the harmonics (exactly the standard terms' model where the sky model clipped no star), so
the scale blends the two as ``--terms auto``'s weight does on the first night. It is
solved with the refresh's other terms in the one linear solve
(:func:`isp_jax.fitting.linear.solve_linear`):

    y - X_held t_held - X_c t_c - h  ≈  X_refit a + X_c (t - t_c) + g (rho - 1),

the refitted terms free, the model's constrained terms (the prior refresh of
:mod:`isp_jax.pointing.refresh`) under its covariance ``C`` as a Gaussian prior centred
on their values ``t_c``, the others held. The stars are weighted by the refresh's noise
``sigma`` (the model's; none given: 1 arcsec) and the carried covariance with them, as the
refresh of the standard terms weighs them; the night's own scatter ``s`` about the fit
with ``rho`` free (``s^2 = rss / dof``) then scales both, so ``rho``'s standard error is
the night's, not the model's (the model's noise made it several times too small on nights
whose terms had moved: MMT 2023-07-02 from 2021-08-21, -0.70 ± 0.13).

``rho``'s prior is ``N(PRIOR_MEAN, PRIOR_WIDTH²)``: the persistence the repository's
consecutive nights showed, a random-effects (DerSimonian-Laird) mean of the stars-alone
``rho`` of the five pairs of ``experiments/sky_model_carry_table.py`` (three AuxTel, two
MMT pairs; no heterogeneity between them: Q = 2.8 on 4 degrees of freedom) and its
predictive standard deviation. Left out of the pair it scores (leave-one-pair-out, in that
table) it carries the sky model at least as well as the standard terms on four pairs of
five, 0.1 % worse on the fifth, where a prior at 1 lost three (by up to 4 %). Re-estimated
the same way under the integrated refresh (rho fitted under ``k C``,
``experiments/results/sky_model_integrated.json``'s ``"persistence_prior"``) it is
N(0.18, 0.15²), the pairs now heterogeneous (Q = 7.1 on 4): the 2022-04-06 pair's rho,
0.04 ± 0.02, against 0.18 to 0.50 on the others. Left out of the pair it scores it is
worse than this prior where it matters (auto on 6 and 12 stars of 2022-04-06, 9 % and 6 %)
and within 0.8 % elsewhere, so this prior stays. Harmonics of
a model that does not record its standard terms without them (a TPOINT ``.mod``, whose
harmonics a selection chose unshrunk; an older ``model.json``) get the neutral prior
``N(1, 1)`` (:data:`NEUTRAL_PRIOR`: the size of the question, kept or gone): the estimate
above is of a sky model's whole difference from the standard terms. Where the new stars
cannot tell (``g`` small or aligned with the other columns) ``rho`` is the prior's. The
refresh's other terms refitted with the harmonics held at ``rho`` times their values (and
the standard terms moved by ``(rho - 1) delta``) are this joint fit's (the joint
posterior mode, conditioned on its ``rho``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from isp_jax.fitting.linear import solve_linear
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.selection.selection import design

__all__ = ["PRIOR_MEAN", "PRIOR_WIDTH", "NEUTRAL_PRIOR", "harmonic_persistence",
           "persistence_fit", "persistence_system", "standard_shift"]  # fmt: skip

#: the prior's mean and standard deviation of ``rho`` for a sky model that records its
#: standard terms without its harmonics (module docstring;
#: ``experiments/results/sky_model_carry_table.json``'s ``"persistence_prior"``)
PRIOR_MEAN = 0.22
PRIOR_WIDTH = 0.10
#: ``rho``'s prior (mean, standard deviation) for harmonics without that record
NEUTRAL_PRIOR = (1.0, 1.0)


def standard_shift(terms: Mapping[str, float], without: Mapping[str, float] | None,
                   mount: str = "altaz") -> dict:  # fmt: skip
    """``delta`` (module docstring): each standard term of ``terms`` less its value
    ``without`` the harmonics; empty without them."""
    if not without:
        return {}
    upper = {k.upper(): float(v) for k, v in without.items()}
    return {n: float(v) - upper[n] for n, v in terms.items()
            if n in upper and harmonic_term(n, mount) is None}  # fmt: skip


def persistence_system(run, terms: Mapping[str, float], refit: Sequence[str],
                       constrained: Sequence[str] = (), shift=None):  # fmt: skip
    """``(A, y, harmonics, shift)`` of the persistence fit on ``run``'s fitted stars:
    columns the ``refit`` terms, the ``constrained`` ones and the field ``g`` (last: the
    held harmonics' field plus the standard terms' ``shift`` ``delta``, those refitted
    left out: their free columns take it); the target less the held terms, the
    constrained ones at their values and the harmonics' field (arcsec, rows all azimuths
    then elevations); ``harmonics`` the held harmonics' names, ``shift`` the ``delta``
    used. None without held harmonics."""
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
    moved = {n: float(v) for n, v in (shift or {}).items()
             if n in terms and n not in free[: len(refit)] and n not in harmonics}  # fmt: skip
    column = field
    if moved:
        column = field + design(run, list(moved))[0] @ np.array(list(moved.values()))
    return np.concatenate([columns, column[:, None]], axis=1), target - field, harmonics, moved


def persistence_fit(matrix, target, n_refit: int, *, covariance=None, sigma_arcsec=None,
                    mean: float = PRIOR_MEAN, width: float = PRIOR_WIDTH,
                    mask=None) -> dict | None:  # fmt: skip
    """``rho`` of :func:`persistence_system`'s ``(matrix, target)`` (module docstring), on
    the rows ``mask`` (default all): the first ``n_refit`` columns free, the next ones
    under ``covariance`` (arcsec², the constrained terms'), the stars weighted by
    ``sigma_arcsec`` (None: 1 arcsec) and both scaled by the night's scatter about the fit
    with ``rho`` free. None when the stars leave no degree of freedom to tell that scatter
    (``rho`` is then the prior's)."""
    k = matrix.shape[1]
    precision = np.zeros((k, k))
    if covariance is not None and k - 1 > n_refit:
        inverse = np.linalg.inv(np.asarray(covariance, dtype=np.float64))
        precision[n_refit:-1, n_refit:-1] = (inverse + inverse.T) / 2  # symmetric to rounding
    sigma = 1.0 if sigma_arcsec is None else float(sigma_arcsec)
    a, y = matrix / sigma, target / sigma  # whitened: the priors in the stars' units
    data = solve_linear(a, y, prior_precision=precision, mask=mask)
    if data.dof < 0.5:
        return None
    night = data.rss / data.dof  # the night's scatter over sigma, squared: it scales both
    precision[-1, -1] = night / float(width) ** 2  # rho's prior, in the night's units
    fit = solve_linear(a, y - (mean - 1.0) * a[:, -1], prior_precision=precision, mask=mask)
    determined = data.rank == k
    return {
        "rho": float(mean) + float(fit.coef[-1]),
        "rho_se": float(np.sqrt(night * fit.covariance[-1, -1])),
        "rho_data": 1.0 + float(data.coef[-1]) if determined else None,
        "rho_data_se": float(np.sqrt(night * data.covariance[-1, -1])) if determined else None,
        "prior_mean": float(mean),
        "prior_width": float(width),
        "sigma_arcsec": sigma * float(np.sqrt(night)),
    }


def harmonic_persistence(run, terms: Mapping[str, float], refit: Sequence[str], *,
                         constrained: Sequence[str] = (), covariance=None,
                         sigma_arcsec: float | None = None, without=None,
                         mean: float | None = None,
                         width: float | None = None) -> dict | None:  # fmt: skip
    """The held harmonics' persistence on ``run`` (module docstring), or None without
    them: ``rho`` and ``rho_se`` (with its prior), ``rho_data`` and ``rho_data_se`` (its
    prior left out; None where the stars cannot determine it), ``prior_mean``,
    ``prior_width``, the night's scatter ``sigma_arcsec`` (per coordinate), the
    ``harmonics`` scaled and ``standard_shift_arcsec``, the standard terms' ``delta``
    moved by ``rho - 1`` with them. ``constrained``, ``covariance``, ``sigma_arcsec``:
    the prior refresh's terms under the model's covariance and its noise; ``without``: the
    standard terms' values without the harmonics (their shift, :func:`standard_shift`).
    ``mean``, ``width``: rho's prior (default :data:`PRIOR_MEAN` ± :data:`PRIOR_WIDTH` with
    ``without``, else :data:`NEUTRAL_PRIOR`). Too few stars to tell their scatter: ``rho``
    is the prior's."""
    shift = standard_shift(terms, without, getattr(run, "mount", "altaz"))
    default = (PRIOR_MEAN, PRIOR_WIDTH) if shift else NEUTRAL_PRIOR
    mean = default[0] if mean is None else float(mean)
    width = default[1] if width is None else float(width)
    system = persistence_system(run, terms, refit, constrained, shift)
    if system is None:
        return None
    matrix, target, harmonics, moved = system
    found = persistence_fit(matrix, target, len(refit), covariance=covariance,
                            sigma_arcsec=sigma_arcsec, mean=mean, width=width)  # fmt: skip
    if found is None:
        found = {"rho": float(mean), "rho_se": float(width), "rho_data": None,
                 "rho_data_se": None, "prior_mean": float(mean), "prior_width": float(width),
                 "sigma_arcsec": None}  # fmt: skip
    return found | {"harmonics": harmonics, "standard_shift_arcsec": moved}
