"""Automatic TPOINT term selection, scored out of sample (``--terms auto``).

TPOINT's terms are linear in their coefficients, so a model of a run is the
least-squares solution of ``X theta = y`` with ``y`` the on-sky offsets
``[(A_obs - A_raw) cos E ..., E_obs - E_raw ...]`` of the n fitted stars and
``X`` the terms' on-sky corrections per arcsec (``dA cos E``, ``dE``).

**Leave-one-star-out RMS.** A star gives two residuals, and leaving the star
out removes both. With ``H = X (X^T X)^-1 X^T`` and ``B_i`` its 2x2 block on
star i's two rows, the residuals of star i predicted by the fit to the
other n - 1 stars are exactly ``(I - B_i)^-1 e_i`` (``e_i`` the star's residuals
in the fit to all stars; the block form of ``r_i / (1 - h_ii)``). The score is
``sqrt(mean_i |(I - B_i)^-1 e_i|^2)``, an on-sky RMS comparable to the sky RMS.
**BIC** (``score="bic"``) is ``N ln(RSS / N) + m ln N`` over the ``N = 2n``
residuals.

**Candidates** (:func:`candidate_terms`, defaults ``order=8``, ``products=True``):
the standard terms of the mount; the single-factor harmonics ``H<r><S|C><c><k>``
for results r = A, E, S on coordinates c = A, E (equatorial: H, D, X on H, D),
k = 1..order; and the two-factor products ``H<r><S|C>A<k><S|C>E<j>`` (equatorial
``...H<k>...D<j>``), k, j = 1..order, as TPOINT's own automatic models use them
(``HSCA5CE8``; FAUTO's model of the AuxTel run of 2020-03-14 reaches multiple 8).
``HS<f>A<k>CE`` is left out: ``dA cos E = f cos E`` is ``HA<f>A<k>``. At order 8 that
is 12 + 96 + 752 = 860 alt-az candidates.

**Search.** Forward selection with backward elimination (stepwise): from the base
set, add the best-scoring candidate that passes the stopping rule, then remove any
non-base term whose removal lowers the score, and repeat, up to a third of the stars
in terms (``max_terms``). Stopping rule (``score="loo"``): an addition is kept only when
it lowers the mean squared leave-one-out error ``mean_i |l_i|^2`` by more than a
threshold in standard errors of the per-star paired difference ``|l_i|^2 - |l'_i|^2``.
For the standard terms the threshold is ``threshold_se`` (default 1; the
one-standard-error rule of cross-validation, Hastie, Tibshirani & Friedman, *Elements of
Statistical Learning*, 7.10). For a harmonic it accounts for the selection itself: the
best of K harmonics lowers the LOO by chance, so the threshold is the Bonferroni
quantile ``Phi^-1(1 - 0.05 / K)`` (3.85 for the 848 harmonic candidates at order 8,
:func:`harmonic_threshold`), a false addition at a step having probability <= 0.05.
``score="bic"`` keeps any decrease.

Measured by nested leave-one-out (below) on the real runs in ``tests/data``, arcsec,
this rule against the previous one (one standard error for every candidate, a cap of a
third of the residuals) and the eight standard terms' (exact) LOO: AuxTel 2020-02-19 (18
stars) 32.4 against 55.3 (12 terms at the cap) and 28.6; 2020-01-25 (17) 20.4 against
37.8 and 20.6; 2020-03-14 (44) 15.6 against 17.2 and 20.2; 2022-04-06 (54) 3.36 against
2.82 and 3.34; MMT 2021-08-21 (80) 0.98 against 0.95 and 0.99.
The scores of all candidates of a step come from one rank-one update of the current
fit (the new column orthogonalised against the model's Q), so a step costs O(N K)
for K candidates. Candidates that make ``X`` rank deficient (a harmonic equal to a
standard term, such as ``HECE`` and ``ECEC``) are skipped. Every step is recorded in
:attr:`Selection.path`.

The selected model's own LOO is optimistic, because the search minimised it over
the candidates; :func:`nested_loo_rms` scores the whole procedure (the selection
redone without each star, which then predicts that star), and :func:`out_of_sample`
puts it beside the standard terms' LOO (``--terms auto`` reports both, and its verdict
is not trusted when the selection predicts worse than the standard terms).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from isp_jax._progress import progress
from isp_jax.errors import InputError
from isp_jax.fitting.registry import SCORES
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.kinds.run import term_columns
from isp_jax.models.tpoint.harmonics import harmonic_names, harmonic_term
from isp_jax.models.tpoint.terms import STANDARD_TERMS, lookup, parse_terms
from isp_jax.outputs import json_number
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit
from isp_jax.units import ARCSEC

__all__ = [
    "Selection", "design", "loo_rms", "bic", "select_terms", "candidate_terms",
    "product_harmonic_names", "nested_loo_rms", "nested_loo_errors", "out_of_sample",
    "loo_errors", "paired_comparison", "WORSE_ALPHA", "harmonic_threshold",
]  # fmt: skip

#: the default harmonic order and threshold of ``--terms auto`` (module docstring)
DEFAULT_ORDER = 8
DEFAULT_THRESHOLD_SE = 1.0


@dataclass(frozen=True)
class Selection:
    """The result of :func:`select_terms`.

    Attributes:
        names: the selected terms (base first, then in order of addition).
        score: ``"loo"`` or ``"bic"``.
        loo_rms_arcsec: leave-one-star-out RMS of the selected model.
        sky_rms_arcsec: in-sample sky RMS of the selected model.
        path: one dict per step: ``{"step", "action" ("base"/"add"/"remove"), "term",
            "n_terms", "score", "loo_rms_arcsec", "sky_rms_arcsec"}``.
        base: the forced base set.
        order: the highest harmonic multiple among the candidates.
        products: whether two-factor product harmonics were candidates.
        threshold_se: the stopping rule's threshold (module docstring).
        n_candidates: the size of the candidate pool.
    """

    names: tuple[str, ...]
    score: str
    loo_rms_arcsec: float
    sky_rms_arcsec: float
    path: list[dict] = field(default_factory=list)
    base: tuple[str, ...] = ()
    order: int = DEFAULT_ORDER
    products: bool = True
    threshold_se: float = DEFAULT_THRESHOLD_SE
    n_candidates: int = 0
    harmonic_threshold_se: float = float("nan")
    nested_loo_rms_arcsec: float = float("nan")
    standard_loo_rms_arcsec: float = float("nan")
    standard_terms: tuple[str, ...] = ()
    #: each star's squared out-of-sample error (arcsec^2): the nested LOO's, the standard
    #: terms' exact LOO (:func:`out_of_sample`)
    nested_loo_errors: tuple[float, ...] = ()
    standard_loo_errors: tuple[float, ...] = ()

    def paired(self) -> dict | None:
        """:func:`paired_comparison` of the nested LOO against the standard terms, or None."""
        if not self.nested_loo_errors:
            return None
        return paired_comparison(self.nested_loo_errors, self.standard_loo_errors)

    def to_json(self) -> dict:
        paired = self.paired()
        return {
            "selected_terms": list(self.names),
            "selection_score": self.score,
            "selection_base": list(self.base),
            "selection_harmonic_order": self.order,
            "selection_harmonic_products": self.products,
            "selection_threshold_se": self.threshold_se,
            "selection_harmonic_threshold_se": self.harmonic_threshold_se,
            "selection_n_candidates": self.n_candidates,
            "selection_path": self.path,
            "nested_loo_rms_arcsec": json_number(self.nested_loo_rms_arcsec),
            "standard_loo_rms_arcsec": json_number(self.standard_loo_rms_arcsec),
        } | ({} if paired is None else {
            **{k: json_number(v) for k, v in paired.items()},
            "nested_loo_errors_arcsec2": [json_number(e) for e in self.nested_loo_errors],
            "standard_loo_errors_arcsec2": [json_number(e) for e in self.standard_loo_errors],
        })  # fmt: skip


def design(run: PointingRun, names: Sequence[str], centres: dict | None = None
           ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """``(X, y)`` of the fitted stars (module docstring): rows all azimuths, then elevations.

    A drift term ``NAME:COVARIATE`` (:mod:`isp_jax.models.tpoint.drift`) has the column of
    ``NAME`` times the run's covariate less its centre (``centres``, default the run's mean;
    InputError when the run lacks it).
    """
    used = ~np.asarray(run.masked, bool)
    y = run.obs_el[used]
    matrix = term_columns(run, names, used, centres)
    seen_x = np.mod(run.obs_az[used] - run.raw_az[used] + np.pi, 2 * np.pi) - np.pi
    target = np.concatenate([seen_x * np.cos(y), run.obs_el[used] - run.raw_el[used]]) / ARCSEC
    return matrix, target


def _solve(matrix, target):
    """Residuals and the orthonormal basis Q of the column space; None if rank deficient."""
    q, r = np.linalg.qr(matrix)
    diag = np.abs(np.diag(r))
    if diag.size and diag.min() <= 1e-9 * max(diag.max(), 1.0):
        return None
    residual = target - q @ (q.T @ target)
    return residual, q


def _loo_errors(q, e, u=None, xp=np):
    """Per-star squared LOO errors ``|(I - B_i)^-1 e_i|^2`` (module docstring).

    With ``u`` (2n x K, orthonormal to ``q``, unit columns) the errors of each of the K
    models ``[Q, u_k]``: their blocks are ``B_i + u_ki u_ki^T``, their residuals
    ``e - u_k (u_k . e)``; one column per model.
    """
    n = e.size // 2
    qa, qe = q[:n], q[n:]
    b11, b22, b12 = xp.sum(qa * qa, 1), xp.sum(qe * qe, 1), xp.sum(qa * qe, 1)
    if u is not None:
        e = e[:, None] - u * (u.T @ e)[None, :]
        ua, ue = u[:n], u[n:]
        b11, b22, b12 = b11[:, None] + ua**2, b22[:, None] + ue**2, b12[:, None] + ua * ue
    a11, a22, a12 = 1.0 - b11, 1.0 - b22, -b12
    det = a11 * a22 - a12 * a12
    ea, ee = e[:n], e[n:]
    la = (a22 * ea - a12 * ee) / det
    le = (-a12 * ea + a11 * ee) / det
    return la**2 + le**2


def loo_errors(matrix: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Each star's exact squared leave-one-out on-sky error, arcsec^2 (module docstring);
    infinite when ``matrix`` is rank deficient."""
    solved = _solve(matrix, target)
    if solved is None:
        return np.full(target.size // 2, np.inf)
    return _loo_errors(solved[1], solved[0])


def loo_rms(matrix: np.ndarray, target: np.ndarray) -> float:
    """Exact leave-one-star-out on-sky RMS (module docstring); rows: n azimuths, n elevations."""
    return float(np.sqrt(np.mean(loo_errors(matrix, target))))


#: the one-sided level of :func:`paired_comparison`: a procedure is called worse than the
#: standard terms out of sample only beyond this
WORSE_ALPHA = 0.05


def paired_comparison(errors, standard_errors) -> dict:
    """A procedure's out-of-sample squared errors against the standard terms' on the same
    stars: a one-sided paired t test of "the procedure predicts worse".

    With ``d_i`` the difference of star i's squared errors (arcsec^2), ``mean`` and its
    standard error ``se = sd(d) / sqrt(n)``, ``t = mean / se`` against Student's t with
    ``n - 1`` degrees of freedom: ``worse`` when ``p = P(T > t) < WORSE_ALPHA``. Paired,
    because the stars' own noise is common to both errors and cancels in ``d``; Student's
    t, not the normal, because the SD is estimated from as few as 10 stars. Squared errors
    are right-skewed; that makes the t statistic's upper tail lighter (mean and SD rise
    together), so the test errs toward "not worse" (a false alarm rate of at most about
    ``WORSE_ALPHA`` on runs without structure, tests/test_sky_model_paired.py). A
    difference inside its noise is not evidence that the procedure is worse.
    """
    from scipy.stats import t as student_t  # scipy costs import time; only a scored run needs it

    d = np.asarray(errors, float) - np.asarray(standard_errors, float)
    n = d.size
    with np.errstate(invalid="ignore"):  # an infinite error: no spread to speak of
        mean = float(d.mean())
    finite = bool(np.all(np.isfinite(d))) and n > 1
    se = float(d.std(ddof=1) / np.sqrt(n)) if finite else float("inf")
    if np.isfinite(mean) and se > 0:
        stat = mean / se
        p = float(student_t.sf(stat, n - 1))
    else:  # an infinite error (a rank-deficient fit), or no spread to judge the mean by
        stat, p = float(np.sign(mean) * np.inf) if mean else 0.0, 0.0 if mean > 0 else 1.0
    return {"paired_difference_arcsec2": mean, "paired_difference_se_arcsec2": se,
            "paired_t": float(stat), "paired_p_value": float(p), "paired_stars": n,
            "worse_beyond_noise": bool(p < WORSE_ALPHA)}  # fmt: skip


def sky_rms(matrix: np.ndarray, target: np.ndarray) -> float:
    """In-sample sky RMS ``sqrt(sum(r_A^2 + r_E^2) / n)`` of the least-squares fit."""
    solved = _solve(matrix, target)
    return float("inf") if solved is None else float(np.sqrt(2.0 * np.mean(solved[0] ** 2)))


def bic(matrix: np.ndarray, target: np.ndarray) -> float:
    """``N ln(RSS / N) + m ln N`` over the ``N`` residuals (inf when rank deficient)."""
    solved = _solve(matrix, target)
    if solved is None:
        return float("inf")
    n_res, m = target.size, matrix.shape[1]
    return float(n_res * np.log(np.sum(solved[0] ** 2) / n_res) + m * np.log(n_res))


#: each mount's results, coordinates and sideways result of the two-factor harmonics
_PRODUCT_LETTERS = {"altaz": ("AES", "AE", "S"), "equat": ("HDX", "HD", "X")}


def product_harmonic_names(mount: str = "altaz", *, order: int = DEFAULT_ORDER) -> tuple[str, ...]:
    """Two-factor harmonics ``H<r><S|C>A<k><S|C>E<j>``, k, j = 1..``order`` (module docstring).

    Equatorial: ``H<r><S|C>H<k><S|C>D<j>``. ``HS<f>A<k>CE`` (``HX<f>H<k>CD``) is left out,
    being ``HA<f>A<k>`` (``HH<f>H<k>``).
    """
    results, (c1, c2), side = _PRODUCT_LETTERS[mount]

    def mult(k):
        return "" if k == 1 else str(k)

    return tuple(
        f"H{r}{f1}{c1}{mult(k)}{f2}{c2}{mult(j)}"
        for r in results
        for f1 in "SC"
        for k in range(1, order + 1)
        for f2 in "SC"
        for j in range(1, order + 1)
        if not (r == side and f2 == "C" and j == 1)
    )


def candidate_terms(
    mount: str = "altaz", order: int = DEFAULT_ORDER, *, products: bool = True
) -> tuple[str, ...]:
    """The standard terms of ``mount``, single-factor harmonics to multiple ``order`` and,
    with ``products``, the two-factor ones (:func:`product_harmonic_names`)."""
    standard = tuple(STANDARD_TERMS[mount])
    pairs = product_harmonic_names(mount, order=order) if products else ()
    return standard + harmonic_names(mount, order=order) + pairs


def _score_fn(score: str):
    if score not in SCORES:
        raise InputError(f"score must be one of {SCORES}, got {score!r}")
    return loo_rms if score == "loo" else bic


def _record(path, action, term, names, matrix, target, value):
    solved = _solve(matrix, target)  # loo_rms and sky_rms of one factorisation
    loo = float("inf") if solved is None else float(np.sqrt(np.mean(_loo_errors(*solved[::-1]))))
    sky = float("inf") if solved is None else float(np.sqrt(2.0 * np.mean(solved[0] ** 2)))
    path.append({
        "step": len(path), "action": action, "term": term, "n_terms": len(names),
        "score": value, "loo_rms_arcsec": loo, "sky_rms_arcsec": sky,
    })  # fmt: skip


def _directions(q, pool_matrix, xp=np):
    """Each pool column orthogonalised against the model's ``Q`` and normalised, and
    whether it is independent of the model (a rank-one update per candidate)."""
    u = pool_matrix - q @ (q.T @ pool_matrix)
    size, scale = xp.linalg.norm(u, axis=0), xp.linalg.norm(pool_matrix, axis=0)
    independent = size > 1e-9 * xp.maximum(scale, 1.0)
    return u / xp.where(independent, size, 1.0), independent


def _loo_trials(q, e, pool_matrix, thresholds, xp=np):
    """The LOO scores of the current model plus each pool column, and whether each
    passes the stopping rule's prefilter (:func:`_gains_may_be_real`): one pass over the
    pool (written once for numpy and ``jax.numpy``; :func:`_loo_trial_program`)."""
    u, independent = _directions(q, pool_matrix, xp)
    errors = _loo_errors(q, e, u, xp)
    values = xp.sqrt(xp.mean(errors, axis=0))
    passes = _gains_may_be_real(_loo_errors(q, e, None, xp), errors, thresholds, xp)
    return xp.where(independent & xp.isfinite(values), values, xp.inf), passes


#: model sizes padded to a multiple of this share one compiled trial program
_Q_BUCKET = 8


@bounded_cache(1)
def _loo_trial_program():
    """:func:`_loo_trials` as one compiled program (the runtime layer's
    :func:`~isp_jax.runtime.compile_options.small_program_jit`): the pool's few dozen
    elementwise passes fused into one, once per model size."""
    import jax.numpy as jnp

    return small_program_jit(lambda q, e, pool, thr: _loo_trials(q, e, pool, thr, jnp))


def _trial_scores(q, e, pool_matrix, score, thresholds=None):
    """The score of the current model plus each pool column, in one rank-one update, and
    (``"loo"`` with ``thresholds``) whether each may pass the stopping rule."""
    if score == "loo":
        thr = np.zeros(pool_matrix.shape[1]) if thresholds is None else thresholds
        # Q padded with zero columns to a multiple of _Q_BUCKET (the same projections and
        # blocks): one compiled program per bucket, not one per model size
        padded = np.zeros((q.shape[0], -(-q.shape[1] // _Q_BUCKET) * _Q_BUCKET))
        padded[:, : q.shape[1]] = q
        values, passes = _loo_trial_program()(padded, e, pool_matrix, np.asarray(thr, float))
        return np.array(values), np.asarray(passes)
    u, independent = _directions(q, pool_matrix)
    n_res, m = e.size, q.shape[1] + 1
    rss = np.maximum(e @ e - (u.T @ e) ** 2, np.finfo(float).tiny)
    values = n_res * np.log(rss / n_res) + m * np.log(n_res)
    return np.where(independent & np.isfinite(values), values, np.inf), None


def _gain_is_real(old, new, threshold_se):
    """The LOO stopping rule: mean squared LOO error lowered by > threshold_se paired SEs."""
    diff = _loo_errors(*old[::-1]) - _loo_errors(*new[::-1])
    return diff.mean() > threshold_se * diff.std(ddof=1) / np.sqrt(diff.size)


#: the stopping rule is first applied to every candidate at once with the rank-one errors
#: and this slack, then exactly to the few that pass (the two differ by rounding only)
_PREFILTER_SLACK = 1e-6


def _gains_may_be_real(old_errors, errors, thresholds, xp=np):
    """:func:`_gain_is_real` of every candidate at once (rank-one errors), with a slack."""
    diff = old_errors[:, None] - errors
    se = xp.std(diff, axis=0, ddof=1) / np.sqrt(diff.shape[0])
    slack = _PREFILTER_SLACK * (se + xp.mean(xp.abs(diff), axis=0))
    return xp.mean(diff, axis=0) > thresholds * se - slack


class _Search:
    """The columns of a run's candidates and the scores of term lists (module docstring).

    The columns are stacked once into one matrix; a term list is a selection of its
    columns, and the pool's matrix is built once per search.
    """

    def __init__(self, columns, target, score, pool=()):
        names = list(columns)
        stacked = np.stack([columns[n] for n in names], axis=1)
        self._set(names, stacked, target, score, pool)

    def _set(self, names, stacked, target, score, pool):
        self.names = {n: k for k, n in enumerate(names)}
        self.stacked = stacked
        self.target, self.score, self.fn = target, score, _score_fn(score)
        self.pool = list(pool)
        self.pool_matrix = self.matrix(self.pool) if self.pool else None

    def rows(self, keep) -> _Search:
        """The same search on the rows ``keep`` (a star left out)."""
        other = object.__new__(_Search)
        other._set(list(self.names), self.stacked[keep], self.target[keep], self.score,
                   self.pool)  # fmt: skip
        return other

    def matrix(self, names):
        return self.stacked[:, [self.names[n] for n in names]]

    def value(self, names):
        return self.fn(self.matrix(names), self.target)

    def solved(self, names):
        return _solve(self.matrix(names), self.target)

    def value_of(self, solved, n_terms):
        """The score of a solved model (:func:`_solve`'s pair) of ``n_terms`` terms."""
        if solved is None:
            return float("inf")
        e, q = solved
        if self.score == "loo":
            return float(np.sqrt(np.mean(_loo_errors(q, e))))
        n_res = self.target.size
        return float(n_res * np.log(np.sum(e**2) / n_res) + n_terms * np.log(n_res))


def _forward(search, names, pool, thresholds):
    """The best-scoring addition to ``names`` that passes its stopping rule, or None.

    ``thresholds[k]`` is candidate k's threshold in paired standard errors (module
    docstring); candidates are tried best score first among those that lower the score.
    """
    solved = search.solved(names)
    pool_matrix = search.pool_matrix if pool == search.pool else search.matrix(pool)
    values, passes = _trial_scores(solved[1], solved[0], pool_matrix, search.score, thresholds)
    values[[k for k, c in enumerate(pool) if c in names]] = np.inf
    current = search.value_of(solved, len(names))
    passes = np.ones(len(pool), bool) if passes is None else passes
    for k in np.argsort(values, kind="stable")[:_TRIED]:
        if not values[k] < current:
            return None
        if not passes[k]:
            continue
        new = [*names, pool[k]]
        new_solved = search.solved(new)
        if new_solved is None:  # the rank test of _solve may refuse one
            continue
        value = search.value_of(new_solved, len(new))
        if not value < current:
            continue
        if search.score == "loo" and not _gain_is_real(solved, new_solved, thresholds[k]):
            continue
        return pool[k], value
    return None


#: how many of a step's best-scoring candidates are tried against their stopping rule
_TRIED = 64
#: the family-wise false-addition rate of the harmonics' stopping rule (module docstring)
HARMONIC_ALPHA = 0.05


def harmonic_threshold(n_harmonics: int, alpha: float = HARMONIC_ALPHA) -> float:
    """The harmonics' threshold in paired standard errors: the one-sided normal quantile
    of ``1 - alpha / n_harmonics`` (Bonferroni over the harmonic candidates of a step)."""
    from statistics import NormalDist

    return NormalDist().inv_cdf(1.0 - alpha / max(n_harmonics, 1))


def _backward(search, names, base, keep=()):
    """The non-base term (not in ``keep``) whose removal lowers the score most, or None."""
    current = search.value(names)
    trials = [(search.value([n for n in names if n != c]), c)
              for c in names if c not in base and c not in keep]  # fmt: skip
    best = min(trials, default=(float("inf"), None))
    return best if best[0] < current else None


def select_terms(
    run: PointingRun,
    *,
    base: Sequence[str] = ("IA", "IE"),
    candidates: Sequence[str] | None = None,
    order: int = DEFAULT_ORDER,
    products: bool = True,
    score: str = "loo",
    threshold_se: float = DEFAULT_THRESHOLD_SE,
    harmonic_threshold_se: float | None = None,
    max_terms: int | None = None,
) -> Selection:
    """Stepwise selection of TPOINT terms for ``run`` (module docstring).

    ``base`` is always kept; ``candidates`` default to :func:`candidate_terms`
    (standard terms, harmonics up to ``order``, products if ``products``).
    ``threshold_se`` is the LOO stopping rule's threshold for the standard terms,
    ``harmonic_threshold_se`` for the harmonics (default :func:`harmonic_threshold` of
    their number); ``max_terms`` caps the model size (default: a third of the stars).
    """
    base, pool, columns, target = _prepare(run, base, candidates, order, products)
    return _select(columns, target, base, pool, score=score, threshold_se=threshold_se,
                   harmonic_threshold_se=harmonic_threshold_se, max_terms=max_terms,
                   order=order, products=products)  # fmt: skip


def _prepare(run, base, candidates, order, products):
    """The base names, the candidate pool and every column, and the target of ``run``."""
    mount = getattr(run, "mount", "altaz")
    base = tuple(lookup(b, mount).name for b in base)
    if candidates is None:
        candidates = candidate_terms(mount, order, products=products)
    pool = [c for c in dict.fromkeys(candidates) if c not in base]
    columns = {n: design(run, [n])[0][:, 0] for n in (*base, *pool)}
    return base, pool, columns, design(run, [])[1]


def _thresholds(pool, threshold_se, harmonic_threshold_se):
    """Each candidate's threshold: ``threshold_se`` for a standard term, the harmonics'."""
    harmonic = np.array([harmonic_term(c) is not None for c in pool], bool)
    if harmonic_threshold_se is None:
        harmonic_threshold_se = harmonic_threshold(int(harmonic.sum()))
    return np.where(harmonic, harmonic_threshold_se, threshold_se), float(harmonic_threshold_se)


def _select(columns, target, base, pool, *, score, threshold_se, max_terms, order, products,
            harmonic_threshold_se=None, search=None, thresholds=None):  # fmt: skip
    """The stepwise search (module docstring); ``search`` and ``thresholds`` when the
    caller has them already (:func:`nested_loo_rms`: one per left-out star)."""
    search = _Search(columns, target, score, pool) if search is None else search
    if thresholds is None:
        thresholds = _thresholds(pool, threshold_se, harmonic_threshold_se)
    thresholds, harmonic_se = thresholds
    cap = max_terms or max(len(base) + 1, target.size // 6)
    names, path = list(base), []
    current = search.value(names)
    if not np.isfinite(current):
        raise InputError(f"the base terms {list(base)} are not independent on this run")
    _record(path, "base", ",".join(base), names, search.matrix(names), target, current)
    visited = {frozenset(names)}
    bar = progress(total=cap - len(names), desc="term selection (at most)", unit="term")
    while len(names) < cap and (step := _forward(search, names, pool, thresholds)):
        bar.update()
        added, current = step
        names = [*names, added]
        _record(path, "add", added, names, search.matrix(names), target, current)
        while removal := _backward(search, names, base, keep=(added,)):
            current, names = removal[0], [n for n in names if n != removal[1]]
            _record(path, "remove", removal[1], names, search.matrix(names), target, current)
        if frozenset(names) in visited:
            break
        visited.add(frozenset(names))
    bar.close()
    while removal := _backward(search, names, base):
        current, names = removal[0], [n for n in names if n != removal[1]]
        _record(path, "remove", removal[1], names, search.matrix(names), target, current)
    final = search.matrix(names)
    return Selection(
        names=tuple(names), score=score, loo_rms_arcsec=loo_rms(final, target),
        sky_rms_arcsec=sky_rms(final, target), path=path, base=base, order=order,
        products=products, threshold_se=threshold_se, n_candidates=len(pool),
        harmonic_threshold_se=harmonic_se,
    )  # fmt: skip


def nested_loo_rms(
    run: PointingRun,
    *,
    base: Sequence[str] = ("IA", "IE"),
    candidates: Sequence[str] | None = None,
    order: int = DEFAULT_ORDER,
    products: bool = True,
    score: str = "loo",
    threshold_se: float = DEFAULT_THRESHOLD_SE,
    harmonic_threshold_se: float | None = None,
    max_terms: int | None = None,
) -> float:
    """The on-sky RMS of the whole procedure out of sample: for each star, the selection
    (:func:`select_terms`, same options) redone on the other stars, whose fit then
    predicts that star. n selections: an experiment's score, not the CLI's."""
    return float(np.sqrt(np.mean(nested_loo_errors(
        run, base=base, candidates=candidates, order=order, products=products, score=score,
        threshold_se=threshold_se, harmonic_threshold_se=harmonic_threshold_se,
        max_terms=max_terms))))  # fmt: skip


def nested_loo_errors(
    run: PointingRun,
    *,
    base: Sequence[str] = ("IA", "IE"),
    candidates: Sequence[str] | None = None,
    order: int = DEFAULT_ORDER,
    products: bool = True,
    score: str = "loo",
    threshold_se: float = DEFAULT_THRESHOLD_SE,
    harmonic_threshold_se: float | None = None,
    max_terms: int | None = None,
) -> np.ndarray:
    """Each star's squared on-sky error (arcsec^2) of :func:`nested_loo_rms`."""
    base, pool, columns, target = _prepare(run, base, candidates, order, products)
    n = target.size // 2
    search = _Search(columns, target, score, pool)
    thresholds = _thresholds(pool, threshold_se, harmonic_threshold_se)
    errors = []
    for i in range(n):
        keep = np.ones(2 * n, bool)
        keep[[i, n + i]] = False
        chosen = _select(None, target[keep], base, pool, score=score,
                         threshold_se=threshold_se, max_terms=max_terms, order=order,
                         products=products, search=search.rows(keep),
                         thresholds=thresholds)  # fmt: skip
        matrix = search.matrix(chosen.names)
        theta = np.linalg.lstsq(matrix[keep], target[keep], rcond=None)[0]
        left = target[[i, n + i]] - matrix[[i, n + i]] @ theta
        errors.append(left @ left)
    return np.asarray(errors)


def out_of_sample(run: PointingRun, selection: Selection, **options) -> Selection:
    """``selection`` with its :func:`nested_loo_rms` (``options`` as given to
    :func:`select_terms`) and the exact LOO of the mount's standard terms on ``run``."""
    nested = nested_loo_errors(run, base=selection.base, order=selection.order,
                               products=selection.products, score=selection.score,
                               threshold_se=selection.threshold_se, **options)  # fmt: skip
    names = parse_terms(None, getattr(run, "mount", "altaz"))
    standard = loo_errors(*design(run, names))
    return replace(selection, nested_loo_rms_arcsec=float(np.sqrt(nested.mean())),
                   standard_terms=tuple(names), standard_loo_rms_arcsec=float(
                       np.sqrt(standard.mean())), nested_loo_errors=tuple(map(float, nested)),
                   standard_loo_errors=tuple(map(float, standard)))  # fmt: skip
