"""Choosing a pointing model among methods, and scoring the choice out of sample.

The methods (:data:`METHODS`), each a procedure from a set of training stars to a
prediction of other stars:

- ``standard``: the mount's standard terms, least squares;
- ``smooth``: the regularised sky model (:mod:`isp_jax.selection.sky_model`), REML and
  outlier clipping redone on the training stars;
- ``fdr``: the staged FDR forward selection (:mod:`isp_jax.selection.fdr`), then least
  squares;
- ``stepwise``: the stepwise LOO selection of :mod:`isp_jax.selection.selection`, then
  least squares.

**The automatic model** (:func:`fit_auto`, ``--terms auto``): the regularised sky model
where REML's test finds harmonics beyond the standard terms, else the standard terms. With
``T = 2 (log L_smooth - log L_standard)`` REML's likelihood ratio
(:func:`isp_jax.selection.sky_model.likelihood_ratio`), the test rejects "no harmonics" at
:data:`TEST_LEVEL` (10 %) where ``T`` exceeds the 90 % point of its distribution without
harmonics, simulated on the run's own design (:attr:`RunData.null_ratios`, 1000 draws;
``T`` depends on neither the noise nor the standard terms). The draws give that point only
to within their Monte Carlo error, so the sky model's weight ramps across the point's
:data:`MONTE_CARLO_CONFIDENCE` (95 %) interval (:func:`critical_interval`, order
statistics of the draws): ``w = (T - T_lo) / (T_hi - T_lo)`` clipped to [0, 1]
(:func:`weight_of`); 0 where the draws say the test does not reject (the standard terms
exactly: least squares on every star, no clipping), 1 where they say it does (the sky
model), and between the two its harmonics scaled by ``w`` and the standard terms refitted
given them on the stars it kept. A run without harmonics gets the standard terms about
88 % of the time. The ramp keeps the choice continuous in ``T``; its width is the
simulation's own uncertainty, not a second level of the test. Where the test rejects,
REML has already weighed how much harmonic structure the stars support (tau), so the sky
model is used as fitted: shrinking it again predicted worse on the runs with weak
structure (an Akaike-weighted average, and then a ramp from the 10 % to the 5 % point,
which scaled the harmonics down in the folds of MMT 2023-07-02 whose ``T`` lay between
the two: 4.2 to 4.9; ``experiments/sky_model_weight_rule.py``). The weight, like REML and
the clipping, is redone on the training stars of every fold that scores it; the null
draws come from the design of all the run's stars (positions only, not their offsets: one
simulation per run).

**Scores** of any procedure (``auto`` with its weight included): :func:`nested_loo` leaves
each star out, runs the whole procedure (weight, REML, clipping) on the others and
predicts it: no choice is made on the star it is scored on. :func:`leave_block_out` holds
out :data:`BLOCKS` contiguous blocks in observation order (sky neighbours are time
neighbours in these runs, so leave-one-out partly rewards interpolation). Both are on-sky
RMS, arcsec.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import stats

from isp_jax._progress import progress
from isp_jax.models.tpoint.harmonics import harmonic_basis, harmonic_term
from isp_jax.models.tpoint.terms import MOUNT_DEFAULT_TERMS, lookup
from isp_jax.pointing.refresh import DEFAULT_REFIT
from isp_jax.selection import sky_model
from isp_jax.selection.fdr import fdr_select, stages
from isp_jax.selection.selection import DEFAULT_ORDER, _select, candidate_terms, design

__all__ = ["RunData", "run_data", "METHODS", "fit_auto", "smooth_weight", "decomposition",
           "nested_loo", "nested_loo_errors", "leave_block_out", "BLOCKS", "weight_of",
           "critical_interval", "TEST_LEVEL", "MONTE_CARLO_CONFIDENCE"]  # fmt: skip

#: blocks of leave-block-out
BLOCKS = 10


@dataclass(frozen=True)
class RunData:
    """Every candidate column of a run: ``columns`` (the mount's default terms first, then the
    other candidates of :func:`~isp_jax.selection.selection.candidate_terms`), their
    ``names``, the harmonics among them, the on-sky offsets ``y``, the ``base`` of the
    selections."""

    names: tuple[str, ...]
    standard: tuple[str, ...]
    harmonics: tuple[str, ...]
    columns: np.ndarray
    y: np.ndarray
    base: tuple[str, ...]
    mount: str

    @property
    def n_stars(self) -> int:
        return self.y.size // 2

    def rows(self, stars) -> np.ndarray:
        stars = np.asarray(stars, int)
        return np.concatenate([stars, self.n_stars + stars])

    def matrix(self, names, stars) -> np.ndarray:
        index = {n: k for k, n in enumerate(self.names)}
        return self.columns[np.ix_(self.rows(stars), [index[n] for n in names])]

    @cached_property
    def null_ratios(self) -> np.ndarray:
        """:data:`~isp_jax.selection.sky_model.TEST_DRAWS` draws of REML's likelihood ratio
        without harmonics on the design of all the stars
        (:func:`isp_jax.selection.sky_model.null_ratios`), made once per run."""
        return sky_model.null_ratios(self.decomposition)

    @cached_property
    def decomposition(self) -> sky_model.Decomposition:
        """REML's eigendecompositions of all the stars (:func:`decomposition`), made once."""
        return _decompose(self, np.arange(self.n_stars))


def run_data(run, *, base: Sequence[str] | None = None, order: int = 8,
             exclude: Sequence[str] = ()) -> RunData:  # fmt: skip
    """The :class:`RunData` of a run's fitted stars (harmonics up to multiple ``order``;
    the terms of ``exclude``, held at 0, left out)."""
    mount = getattr(run, "mount", "altaz")
    out = {lookup(n, mount).name for n in exclude}
    standard = tuple(n for n in MOUNT_DEFAULT_TERMS[mount] if n not in out)
    others = tuple(c for c in candidate_terms(mount, order) if c not in standard and c not in out)
    harmonics = tuple(c for c in others if harmonic_term(c, mount) is not None)
    if base is None:
        base = DEFAULT_REFIT[mount]  # the index terms: IA, IE (IH, ID equatorial)
    base = tuple(lookup(b, mount).name for b in base)
    rest = tuple(c for c in others if c not in harmonics)  # the other standard terms
    names = standard + rest + harmonics
    columns, y = design(run, standard + rest)
    columns = np.concatenate([columns, _harmonic_columns(run, harmonics, mount)], axis=1)
    return RunData(names, standard, harmonics, columns, y, base, mount)


def _harmonic_columns(run, harmonics, mount) -> np.ndarray:
    """The harmonics' on-sky columns at the fitted stars (as ``design``'s), evaluated
    together (:func:`isp_jax.models.tpoint.harmonics.harmonic_basis`)."""
    used = ~np.asarray(run.masked, bool)
    x, y = run.obs_az[used], run.obs_el[used]
    if not harmonics:
        return np.zeros((2 * x.size, 0))
    b_x, b_y = harmonic_basis(harmonics, x, y, mount)
    return np.concatenate([np.asarray(b_x) * np.cos(y), np.asarray(b_y)], axis=1).T


Predictor = Callable[[np.ndarray], np.ndarray]


def _least_squares(data: RunData, names, train) -> Predictor:
    theta = np.linalg.lstsq(data.matrix(names, train), data.y[data.rows(train)], rcond=None)[0]
    return lambda test: data.matrix(names, test) @ theta


def fit_standard(data: RunData, train) -> tuple[Predictor, dict]:
    return _least_squares(data, data.standard, train), {"terms": list(data.standard)}


def fit_smooth(data: RunData, train, *, decomposition=None) -> tuple[Predictor, dict]:
    """The sky model on the ``train`` stars (``decomposition``: theirs, when made)."""
    orders = sky_model.harmonic_orders(data.harmonics)
    x, z = data.matrix(data.standard, train), data.matrix(data.harmonics, train)
    fit, kept = sky_model.fit_clipped(x, z, orders, data.y[data.rows(train)],
                                      decomposition=decomposition)  # fmt: skip

    def predict(test):
        return sky_model.predict(data.matrix(data.standard, test),
                                 data.matrix(data.harmonics, test), fit)  # fmt: skip

    return predict, {"fit": fit, "kept": kept}


def _columns(data: RunData, train) -> dict:
    sub = data.columns[data.rows(train)]
    return {n: sub[:, k] for k, n in enumerate(data.names)}


def fit_fdr(data: RunData, train) -> tuple[Predictor, dict]:
    pool = [n for n in data.names if n not in data.base]
    chosen = fdr_select(_columns(data, train), data.y[data.rows(train)], data.base,
                        stages(pool, data.mount))  # fmt: skip
    return _least_squares(data, chosen.names, train), {"selection": chosen}


def fit_stepwise(data: RunData, train) -> tuple[Predictor, dict]:
    pool = [n for n in data.names if n not in data.base]
    chosen = _select(_columns(data, train), data.y[data.rows(train)], data.base, pool,
                     score="loo", threshold_se=1.0, max_terms=None, order=DEFAULT_ORDER,
                     products=True)  # fmt: skip
    return _least_squares(data, chosen.names, train), {"selection": chosen}


#: the methods, simplest first (module docstring)
METHODS = {"standard": fit_standard, "fdr": fit_fdr, "stepwise": fit_stepwise,
           "smooth": fit_smooth}  # fmt: skip


def _errors(data: RunData, method, train, test) -> np.ndarray:
    """Squared on-sky errors of ``test`` stars predicted by ``method`` fitted on ``train``."""
    predict = method(data, train)[0]
    e = data.y[data.rows(test)] - predict(test)
    m = len(test)
    return e[:m] ** 2 + e[m:] ** 2


#: the level of REML's test at which the sky model is used, and the confidence of the Monte
#: Carlo interval of its critical value across which the sky model's weight ramps (module
#: docstring)
TEST_LEVEL = 0.10
MONTE_CARLO_CONFIDENCE = 0.95


def critical_interval(
    null: np.ndarray, level: float = TEST_LEVEL, confidence: float = MONTE_CARLO_CONFIDENCE
) -> tuple[float, float]:
    """The ``confidence`` interval of the ``1 - level`` point of the distribution ``null``
    was drawn from: the order statistics ``X_(r) <= X_(s)`` of the N draws, ``r`` and
    ``s - 1`` the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` points of
    Binomial(N, 1 - level); distribution-free, it covers the point with at least that
    probability."""
    draws = np.sort(np.asarray(null, dtype=np.float64))
    n, p = draws.size, 1.0 - level
    r = int(stats.binom.ppf((1 - confidence) / 2, n, p))
    s = int(stats.binom.ppf((1 + confidence) / 2, n, p)) + 1
    return float(draws[max(r, 1) - 1]), float(draws[min(s, n) - 1])


def weight_of(ratio: float, null: np.ndarray) -> float:
    """The sky model's weight at REML's likelihood ratio ``T``, given ``null`` draws of
    ``T`` without harmonics: 0 below :func:`critical_interval`, 1 above it, linear across
    it (module docstring)."""
    lo, hi = critical_interval(null)
    return float(np.clip((ratio - lo) / (hi - lo), 0.0, 1.0))


def decomposition(data: RunData, train) -> sky_model.Decomposition:
    """REML's eigendecompositions of the ``train`` stars
    (:func:`isp_jax.selection.sky_model.decompose`): the weight, the sky model and the
    structure test of the same stars share them."""
    train = np.asarray(train, int)
    if np.array_equal(train, np.arange(data.n_stars)):
        return data.decomposition
    return _decompose(data, train)


def _decompose(data: RunData, train) -> sky_model.Decomposition:
    return sky_model.decompose(data.matrix(data.standard, train),
                               data.matrix(data.harmonics, train),
                               sky_model.harmonic_orders(data.harmonics),
                               data.y[data.rows(train)])  # fmt: skip


def smooth_weight(data: RunData, train, *, found=None) -> tuple[float, float]:
    """The sky model's weight on the ``train`` stars (:func:`weight_of`), and REML's
    likelihood ratio ``T`` (module docstring); ``found``: their :func:`decomposition`."""
    ratio = (found or decomposition(data, train)).likelihood_ratio()
    return weight_of(ratio, data.null_ratios), ratio


def fit_auto(data: RunData, train) -> tuple[Predictor, dict]:
    """The sky model where REML's test finds harmonics, else the standard terms, ramped
    between the two (module docstring); ``info``: the sky model's ``fit`` and ``kept``
    stars, its ``weight``, the likelihood ratio, the standard terms' coefficients ``b`` and
    the harmonics' ``c``, and the ``decomposition`` of the ``train`` stars
    (:func:`decomposition`). At weight 0, the standard terms themselves (``info`` the
    weight, the ratio and the decomposition)."""
    found = decomposition(data, train)
    weight, ratio = smooth_weight(data, train, found=found)
    if weight == 0.0:
        return fit_standard(data, train)[0], {"weight": 0.0, "likelihood_ratio": ratio,
                                              "decomposition": found}  # fmt: skip
    _, info = METHODS["smooth"](data, train, decomposition=found)
    fit, kept = info["fit"], np.asarray(train, int)[info["kept"]]
    c = weight * fit.c
    x = data.matrix(data.standard, kept)
    rest = data.y[data.rows(kept)] - data.matrix(data.harmonics, kept) @ c
    b = np.linalg.lstsq(x, rest, rcond=None)[0]  # = (1 - w) b_standard + w b_smooth

    def predict(test):
        return data.matrix(data.standard, test) @ b + data.matrix(data.harmonics, test) @ c

    return predict, {**info, "weight": weight, "likelihood_ratio": ratio, "b": b, "c": c,
                     "decomposition": found}  # fmt: skip


def nested_loo(data: RunData, method, *, desc: str | None = None) -> float:
    """On-sky RMS of ``method`` predicting each star from a fit without it (module docstring)."""
    return float(np.sqrt(nested_loo_errors(data, method, desc=desc).mean()))


def nested_loo_errors(data: RunData, method, *, desc: str | None = None) -> np.ndarray:
    """Each star's squared on-sky error (arcsec^2) of :func:`nested_loo`."""
    n = data.n_stars
    errors = np.empty(n)
    bar = progress(total=n, desc=desc or "nested leave-one-out", unit="star")
    for i in range(n):
        errors[i] = _errors(data, method, np.delete(np.arange(n), i), np.array([i]))[0]
        bar.update()
    bar.close()
    return errors


def leave_block_out(data: RunData, method, blocks: int = BLOCKS) -> float:
    """On-sky RMS of ``method`` predicting each of ``blocks`` contiguous blocks of stars (in
    observation order) from a fit to the others."""
    n = data.n_stars
    edges = np.linspace(0, n, min(blocks, n) + 1).round().astype(int)
    errors = np.empty(n)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        test = np.arange(lo, hi)
        errors[lo:hi] = _errors(data, method, np.setdiff1d(np.arange(n), test), test)
    return float(np.sqrt(errors.mean()))
