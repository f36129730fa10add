"""Many nights of one telescope: a pooled model, and leave-one-night-out validation.

TPOINT's terms are linear in their coefficients (:mod:`isp_jax.selection.selection`:
``X theta = y`` per night, rows the on-sky offsets ``dA cos E`` then ``dE``, arcsec).

**Pooled model** (:func:`fit_pooled`): the terms are shared by every night except the
``per_night`` ones (default IA, IE), which get one coefficient per night: the design is
the nights' shared columns stacked, beside their per-night columns block-diagonally.
Least squares; covariance ``s^2 (X^T X)^-1`` with ``s^2 = RSS / (N - m)`` over the
N residuals of all nights.

**Leave-one-night-out validation** (:func:`validate_nights`): each night in turn is held
out. A model made without it (each other night's own fit, or the pooled fit of all the
others) is carried to it: its per-night terms are refitted on the held-out night's first
``refresh`` stars (in file order), every other term held at the model's value, and the
model then predicts the night's remaining stars. Reported per held-out night and model:
the on-sky RMS of those stars, ``sqrt(mean(r_A^2 + r_E^2))``, and the fraction of their
residuals (both coordinates) inside the predicted 68 % and 95 % bands. A residual's
predicted variance is the **night's own** noise ``s^2``, estimated from the refresh stars'
residuals (``RSS`` with ``nu = 2K - r`` degrees of freedom, r the refreshed terms: it holds
whatever the carried terms miss on this night), plus, propagated linearly, the refreshed
terms' uncertainty from the few stars and the carried terms' covariance:
``var r_B = s^2 (1 + diag(X_Br (X_Ar^T X_Ar)^-1 X_Br^T)) + diag(D C D^T)``,
``D = X_Bo - X_Br (X_Ar^T X_Ar)^-1 X_Ar^T X_Ao`` (A the refresh stars, B the others, o the
carried terms, C their covariance). The noise's uncertainty is integrated over: ``s^2 =
RSS / chi^2_nu`` (flat prior on ``log s``) at 256 quantiles, so that the bands are
Student-t's with ``nu`` degrees of freedom (exactly, when ``C = 0``). With ``nu = 0`` the
model's own noise is used (``noise_from: "model"``). No population prior is put on this
noise: a carried model's scatter on a new night is mostly its terms' change between nights,
which the nights' own noise (the population the hierarchical model learns) does not measure.

The single-night model validation carries is chosen **on the training nights only**
(:func:`choose_single`: the training night whose model, carried in the same way to each
other training night, has the least mean RMS). :func:`summarise` averages each model's
rows over the held-out nights, leaving out (and naming) rows whose chain did not converge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from isp_jax._progress import progress
from isp_jax.errors import InputError
from isp_jax.fitting.verdict import REPLICA_FACTOR, run_replication
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.drift import pooled_centres, term_unit
from isp_jax.models.tpoint.terms import parse_terms
from isp_jax.selection.hierarchical import DEFAULT_NOISE, predict_night
from isp_jax.selection.selection import design

__all__ = ["PooledFit", "fit_pooled", "fit_night", "validate_nights", "pooled_json",
           "summarise", "carry", "choose_single", "DEFAULT_PER_NIGHT"]  # fmt: skip

DEFAULT_PER_NIGHT = ("IA", "IE")
#: the hierarchical model's chain per held-out night: its first length (50 autocorrelation
#: times of the MMT and AuxTel nights' chains after a quarter burned) and the bound it is
#: lengthened to while its diagnostics fail
HIERARCHICAL_STEPS = 2000
HIERARCHICAL_MAX_STEPS = 32000


@dataclass(frozen=True)
class PooledFit:
    """A model of several nights: shared terms, per-night terms, their covariance.

    Attributes:
        shared: names of the shared terms; ``shared_values`` their values (arcsec).
        per_night: names of the per-night terms; ``night_values[k]`` night k's values.
        covariance: of the shared terms (arcsec^2), the per-night ones marginalised.
        night_stderr: the standard errors of ``night_values`` (arcsec).
        sigma_arcsec: the per-coordinate residual scatter ``s``.
        sky_rms_arcsec: in-sample on-sky RMS over every star of every night.
        n_stars: stars fitted per night.
        centres: the centres of the per-night covariates its drift terms follow (the mean
            over the nights' stars, :func:`isp_jax.models.tpoint.drift.pooled_centres`).
    """

    shared: tuple[str, ...]
    shared_values: np.ndarray
    per_night: tuple[str, ...]
    night_values: np.ndarray
    covariance: np.ndarray
    sigma_arcsec: float
    sky_rms_arcsec: float
    n_stars: tuple[int, ...]
    night_stderr: np.ndarray | None = None
    centres: dict = field(default_factory=dict)
    #: the covariance of every term, shared first then each night's block (arcsec^2)
    full_covariance: np.ndarray | None = None

    def night_covariance(self, night: int) -> np.ndarray | None:
        """The covariance of :meth:`terms` of ``night`` (shared, then the night's own)."""
        if self.full_covariance is None:
            return None
        n, p = len(self.shared), len(self.per_night)
        index = np.r_[np.arange(n), n + night * p + np.arange(p)]
        return self.full_covariance[np.ix_(index, index)]

    def terms(self, night: int = 0) -> dict[str, float]:
        """Every term's value (arcsec) as seen from night ``night``."""
        out = dict(zip(self.shared, map(float, self.shared_values), strict=True))
        return out | dict(zip(self.per_night, map(float, self.night_values[night]), strict=True))


def _names(runs, terms, per_night):
    mount = getattr(runs[0], "mount", "altaz")
    if any(getattr(r, "mount", "altaz") != mount for r in runs):
        raise InputError("the nights must all be of one mount (alt-az or equatorial)")
    terms = parse_terms(terms, mount)
    per_night = parse_terms(per_night, mount)
    return tuple(t for t in terms if t not in per_night), tuple(per_night)


def fit_pooled(runs: Sequence[PointingRun], terms=None, per_night=DEFAULT_PER_NIGHT) -> PooledFit:
    """The pooled least-squares model of ``runs`` (module docstring); ``terms`` default the
    mount's standard terms, ``per_night`` (default IA, IE) fitted per night."""
    if not runs:
        raise InputError("no nights given")
    shared, own = _names(runs, terms, per_night)
    centres = pooled_centres([getattr(r, "covariates", {}) for r in runs], (*shared, *own))
    blocks, targets = [], []
    for run in runs:
        xs, y = design(run, shared, centres)
        xo, _ = design(run, own, centres)
        blocks.append((xs, xo))
        targets.append(y)
    k, p = len(runs), len(own)
    rows = sum(y.size for y in targets)
    matrix = np.zeros((rows, len(shared) + k * p))
    start = 0
    for night, (xs, xo) in enumerate(blocks):
        stop = start + xs.shape[0]
        matrix[start:stop, : len(shared)] = xs
        matrix[start:stop, len(shared) + night * p : len(shared) + (night + 1) * p] = xo
        start = stop
    target = np.concatenate(targets)
    theta, *_ = np.linalg.lstsq(matrix, target, rcond=None)
    residual = target - matrix @ theta
    dof = rows - matrix.shape[1]
    if dof <= 0 or np.linalg.matrix_rank(matrix) < matrix.shape[1]:
        raise InputError("the pooled terms are not determined by these nights")
    s2 = float(residual @ residual / dof)
    cov = s2 * np.linalg.inv(matrix.T @ matrix)
    n_stars = tuple(int(y.size // 2) for y in targets)
    return PooledFit(
        shared=shared, shared_values=theta[: len(shared)], per_night=own,
        night_values=theta[len(shared):].reshape(k, p),
        covariance=cov[: len(shared), : len(shared)], sigma_arcsec=float(np.sqrt(s2)),
        sky_rms_arcsec=float(np.sqrt(np.sum(residual**2) / sum(n_stars))), n_stars=n_stars,
        night_stderr=np.sqrt(np.diag(cov)[len(shared):]).reshape(k, p), centres=centres,
        full_covariance=cov,
    )  # fmt: skip


def fit_night(run: PointingRun, terms=None, per_night=DEFAULT_PER_NIGHT) -> PooledFit:
    """One night's own model, in the pooled layout (one night)."""
    return fit_pooled([run], terms, per_night)


def _split(run: PointingRun, refresh: int) -> tuple[PointingRun, PointingRun]:
    """The run's first ``refresh`` fitted stars, and the others, as two masked runs."""
    import dataclasses

    used = np.flatnonzero(~np.asarray(run.masked, bool))
    if refresh < 1 or refresh >= used.size:
        raise InputError(f"--refresh {refresh}: a night of {used.size} stars needs 1 to "
                         f"{used.size - 1} refresh stars")  # fmt: skip
    first = np.ones(run.n_obs, bool)
    first[used[:refresh]] = False
    rest = np.asarray(run.masked, bool) | ~first
    return dataclasses.replace(run, masked=first), dataclasses.replace(run, masked=rest)


#: quantiles of the noise's chi-square at which the predictive mixture is evaluated
NOISE_QUANTILES = (np.arange(256) + 0.5) / 256


def night_noise(residual: np.ndarray, dof: int) -> np.ndarray | None:
    """Draws (at fixed quantiles) of a night's noise variance from its refresh stars'
    residuals: ``s^2 = RSS / chi^2_dof`` (the posterior under a flat prior on ``log s``,
    so that the predictive is Student-t with ``dof`` degrees of freedom); None without a
    degree of freedom."""
    from scipy.stats import chi2

    if dof < 1:
        return None
    return float(residual @ residual) / chi2.ppf(NOISE_QUANTILES, dof)


def band_fractions(residual: np.ndarray, var: np.ndarray) -> dict:
    """The fraction of ``residual`` inside the central 68 % and 95 % bands of the mixture
    over rows of ``N(0, var)`` (``var (n_draws, n)``, or ``(n,)`` for one Gaussian): a
    residual is inside when its mixture CDF is within 0.34 (0.475) of one half."""
    from scipy.special import ndtr

    var = np.atleast_2d(var)
    pit = np.mean(ndtr(residual[None, :] / np.sqrt(var)), axis=0)
    return {"inside_68": float(np.mean(np.abs(pit - 0.5) <= 0.34)),
            "inside_95": float(np.mean(np.abs(pit - 0.5) <= 0.475))}  # fmt: skip


def carry(model: PooledFit, run: PointingRun, refresh: int) -> dict:
    """``model`` carried to ``run``: refreshed on its first ``refresh`` stars, scored on the
    others (module docstring): ``{"rms_arcsec", "inside_68", "inside_95", "n_stars",
    "noise_arcsec", "noise_dof", "noise_from"}``. The bands use the night's own noise,
    estimated from the refresh stars' residuals (``noise_dof`` = their residuals less the
    refreshed terms) and integrated over its uncertainty (Student-t); with no degree of
    freedom left, the model's own noise (``noise_from``: ``"model"``)."""
    head, tail = _split(run, refresh)
    xa_o, ya = design(head, model.shared, model.centres)
    xa_r, _ = design(head, model.per_night, model.centres)
    xb_o, yb = design(tail, model.shared, model.centres)
    xb_r, _ = design(tail, model.per_night, model.centres)
    theta_o = np.asarray(model.shared_values)
    gram_inv = np.linalg.pinv(xa_r.T @ xa_r)
    theta_r = gram_inv @ xa_r.T @ (ya - xa_o @ theta_o)
    residual = yb - xb_o @ theta_o - xb_r @ theta_r
    dof = int(ya.size - np.linalg.matrix_rank(xa_r))
    s2 = night_noise(ya - xa_o @ theta_o - xa_r @ theta_r, dof)
    noise_from = "refresh stars"
    if s2 is None:
        s2, noise_from = np.array([model.sigma_arcsec**2]), "model"
    d = xb_o - xb_r @ gram_inv @ xa_r.T @ xa_o
    leverage = np.einsum("ij,jk,ik->i", xb_r, gram_inv, xb_r)
    carried = np.einsum("ij,jk,ik->i", d, model.covariance, d)
    var = s2[:, None] * (1.0 + leverage[None, :]) + carried[None, :]
    n = residual.size // 2
    return {
        "rms_arcsec": float(np.sqrt(np.sum(residual**2) / n)),
        **band_fractions(residual, var),
        "n_stars": int(n),
        "noise_arcsec": float(np.sqrt(np.median(s2))),
        "noise_dof": dof if noise_from != "model" else None,
        "noise_from": noise_from,
    }


def choose_single(own: Sequence[PooledFit], train: Sequence[PointingRun], refresh: int) -> int:
    """The training night whose own model, carried to each other training night (refreshed
    on its first ``refresh`` stars), has the least mean RMS: the single-night model
    validation carries, chosen without the held-out night; with one training night, it."""
    if len(train) < 2:
        return 0
    score = [np.mean([carry(model, run, refresh)["rms_arcsec"]
                      for k, run in enumerate(train) if k != i])
             for i, model in enumerate(own)]  # fmt: skip
    return int(np.argmin(score))


def validate_nights(
    runs: Sequence[PointingRun],
    refresh: int = 5,
    terms=None,
    per_night=DEFAULT_PER_NIGHT,
    labels: Sequence[str] | None = None,
    hierarchical: bool = False,
    seed: int = 0,
    noise: str | None = None,
    max_steps: int | None = None,
    spread_prior: str | None = None,
    population: str | None = None,
    student_df: float | None = None,
) -> list[dict]:
    """Leave-one-night-out validation (module docstring): one row per held-out night and
    model (``"model"``: ``"night <label>"`` for each other night's own fit carried,
    ``"chosen single night"`` the one of them chosen on the training nights alone
    (:func:`choose_single`, its label in ``"chosen"``), ``"pooled"``, and with
    ``hierarchical`` ``"hierarchical"``: :func:`isp_jax.selection.hierarchical.predict_night`
    with ``noise``, ``max_steps``, ``spread_prior``, ``population`` and ``student_df``, its chain's
    ``"converged"`` beside), with
    :func:`carry`'s figures."""
    if len(runs) < 2:
        raise InputError("leave-one-night-out validation needs at least two nights")
    labels = [str(k) for k in range(len(runs))] if labels is None else list(labels)
    own = [fit_night(r, terms, per_night) for r in runs]
    rows = []
    for j, held in enumerate(progress(runs, desc="nights held out", unit="night")):
        others = [i for i in range(len(runs)) if i != j]
        carried = {}
        for i in others:
            carried[i] = {"held_out": labels[j], "model": f"night {labels[i]}",
                          **carry(own[i], held, refresh)}  # fmt: skip
            rows.append(carried[i])
        pick = others[choose_single([own[i] for i in others], [runs[i] for i in others],
                                    refresh)]  # fmt: skip
        rows.append(carried[pick] | {"model": "chosen single night", "chosen": labels[pick]})
        if len(others) > 1:
            pooled = fit_pooled([runs[i] for i in others], terms, per_night)
            rows.append({"held_out": labels[j], "model": "pooled", **carry(pooled, held, refresh)})
        if hierarchical:
            rows.append(_hierarchical_row(runs, j, refresh, terms, per_night, labels[j], seed,
                                          noise, max_steps, spread_prior,
                                          population, student_df))  # fmt: skip
    return rows


def _hierarchical_row(runs, j, refresh, terms, per_night, label, seed, noise, max_steps,
                      spread_prior=None, population=None, student_df=None) -> dict:  # fmt: skip
    others = [r for i, r in enumerate(runs) if i != j]
    max_steps = HIERARCHICAL_MAX_STEPS if max_steps is None else max_steps
    prior = {} if spread_prior is None else {"spread_prior": spread_prior}
    if population is not None:
        prior["population"] = population
    if student_df is not None:
        prior["student_df"] = student_df
    post, got = predict_night(others, *_split(runs[j], refresh), terms=terms,
                              per_night=per_night, seed=seed, steps=HIERARCHICAL_STEPS,
                              noise=noise or DEFAULT_NOISE, max_steps=max_steps,
                              **prior)  # fmt: skip
    keep = ("rms_arcsec", "inside_68", "inside_95", "n_stars", "noise_arcsec")
    row = {"held_out": label, "model": "hierarchical", **{k: got[k] for k in keep},
           "noise_from": "the nights' noise population" if post.noise == "per-night"
           else "shared by the nights", "noise_model": post.noise,
           "converged": bool(post.diagnostics.converged),
           "steps": int(post.meta["steps"])}  # fmt: skip
    choice = post.meta.get("noise_choice")
    if choice is not None:  # noise="auto": chosen on the training nights (their evidence)
        row["noise_log_bayes_factor"] = choice["log_bayes_factor"]
    return row


#: the summary's figures, averaged over held-out nights
FIGURES = ("rms_arcsec", "inside_68", "inside_95")


def summarise(rows: Sequence[dict]) -> list[dict]:
    """Per model, the mean of :data:`FIGURES` over the held-out nights, without the rows
    whose chain did not converge (named in ``"excluded"``); the single nights carried are
    averaged per held-out night first (``"single night carried (mean)"``)."""
    out = []
    by_night: dict[str, list[dict]] = {}
    for r in rows:
        if r["model"].startswith("night "):
            by_night.setdefault(r["held_out"], []).append(r)
    if by_night:
        means = [{k: float(np.mean([r[k] for r in rs])) for k in FIGURES}
                 for rs in by_night.values()]  # fmt: skip
        out.append({"model": "single night carried (mean)", "n_nights": len(means),
                    **{k: float(np.mean([m[k] for m in means])) for k in FIGURES},
                    "excluded": []})  # fmt: skip
    for model in dict.fromkeys(r["model"] for r in rows if not r["model"].startswith("night ")):
        mine = [r for r in rows if r["model"] == model]
        good = [r for r in mine if r.get("converged", True)]
        bad = [r["held_out"] for r in mine if not r.get("converged", True)]
        out.append({"model": model, "n_nights": len(good),
                    **{k: float(np.mean([r[k] for r in good])) if good else None
                       for k in FIGURES}, "excluded": bad})  # fmt: skip
    return out


def pooled_json(pooled: PooledFit, sources: Sequence[str], *, require_arcsec: float = 60.0,
                runs: Sequence | None = None) -> dict:  # fmt: skip
    """The ``fit.json`` of a many-night fit (``isp-jax fit A.dat B.dat ...``): the shared
    terms, each night's per-night terms, the statistics and a verdict (not trusted when a
    term's standard error exceeds ``require_arcsec`` or is not finite, or when a night's
    stars repeat each other beyond the single-night rule,
    :func:`isp_jax.fitting.verdict.replication`, checked on ``runs`` when given)."""
    shared_err = np.sqrt(np.diag(pooled.covariance))
    shared = {
        n: {"value": float(v), "stderr": float(e), "unit": term_unit(n)}
        for n, v, e in zip(pooled.shared, pooled.shared_values, shared_err, strict=True)
    }
    nights = []
    for k, source in enumerate(sources):
        terms = {
            n: {
                "value": float(pooled.night_values[k, j]),
                "stderr": float(pooled.night_stderr[k, j]),
                "unit": term_unit(n),
            }
            for j, n in enumerate(pooled.per_night)
        }
        nights.append({"source": str(source), "n_stars": pooled.n_stars[k], "terms": terms})
    errors = {**{n: t["stderr"] for n, t in shared.items()},
              **{f"{n} (night {k + 1})": t["stderr"] for k, night in enumerate(nights)
                 for n, t in night["terms"].items()}}  # fmt: skip
    bad = [n for n, e in errors.items() if not (np.isfinite(e) and e <= require_arcsec)]
    reasons = [f"terms not determined (standard error above {require_arcsec:g} arcsec):"
               f" {', '.join(bad)}"] if bad else []  # fmt: skip
    notes = []
    for source, run in zip(sources, runs or (), strict=False):
        repeated = run_replication(run)
        if repeated is not None:
            (reasons if repeated.factor > REPLICA_FACTOR else notes).append(
                f"{source}: {repeated.text()}"
            )
    return {
        "kind": "tpoint_nights", "sources": [str(s) for s in sources],
        "shared_terms": shared, "per_night_terms": list(pooled.per_night), "nights": nights,
        "sigma_arcsec": pooled.sigma_arcsec, "sky_rms_arcsec": pooled.sky_rms_arcsec,
        "n_stars": int(sum(pooled.n_stars)),
        **({"covariate_centres": dict(pooled.centres)} if pooled.centres else {}),
        "verdict": {"trusted": not reasons, "reasons": reasons, "notes": notes},
    }  # fmt: skip
