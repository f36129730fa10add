"""Do a night's harmonics persist to the next night? The sky model carried, diagnosed.

For each pair of consecutive nights of a telescope (``sky_model_table.NEXT_NIGHT``), the
regularised sky model and ``--terms auto`` fitted on the first night are carried to the
second, beside the standard terms (and TPOINT's own ``.mod`` where tests/data has one),
each refreshed there with IA and IE refitted and the rest held (exact leave-one-out RMS
on the second night, arcsec on the sky). The diagnosis: the carried harmonics' field
``h = Z c`` (what they add at the second night's stars) gets one more free coefficient,
its **persistence** ``rho``, fitted with IA and IE (least squares: ``rho = 1`` the
harmonics persist as fitted, 0 they are gone); the table gives ``rho``, that refresh's
LOO, and the LOO with the harmonics dropped (the sky model's standard terms only).

Then the refresh ``fit --from MODEL`` does (:mod:`isp_jax.selection.persistence`): one
scale ``rho`` of everything the sky model adds to the standard terms (its harmonics, and
its standard terms' shift from their least-squares values without the harmonics), the
stars' noise the night's scatter, under the persistence prior; with the other terms held
(``--refit-harmonics scale``, ``--refit-prior none``), and as ``fit --from`` does by
default with ``model.json``'s covariance (the standard terms' given the held harmonics,
under it as a Gaussian prior, the stars weighted by the model's noise): harmonics held,
scaled by ``rho`` (refitted in every fold), and the previous stop's rule (the harmonics
alone, ``rho ~ N(1, 1)`` against the model's noise). The persistence prior itself
(:func:`persistence_prior`): a random-effects mean of ``auto``'s stars-alone ``rho`` over
the pairs, and each pair scored with the prior of the other pairs only.

Why TPOINT's own ``.mod`` of 2020-03-14 carries to 2022-04-06 better than any of them:
beside ``fdr`` (chosen on the first night only) and each method's nested LOO on the first
night (``sky_model_table.json``), the term lists carried under their full covariance (what
``fit --from model.json`` does), under its diagonal (what a ``.mod`` carries: sigmas, no
correlations; :func:`mod_diagnosis` refits the ``.mod``'s terms on its night to carry them
both ways), and scaled by the drift ``k`` the second night's stars measure
(:func:`drift_likelihood`), beside the second night's own standard terms; the carried
harmonics' persistence by group (:func:`group_persistence`), the ``.mod``'s terms refitted
on the second night, and refreshes on a few of its stars (:func:`few_star_refresh`).

The refreshes side by side (:func:`integrated_table`): ``--refit-prior model`` (the carried
covariance as it is, ``fit --from``'s default until the integrated refresh replaced it; what
"default" means in the older tables), ``integrated`` (the covariance scaled by ``k``, ``k``
and ``s`` averaged over their posterior, now the default) and ``drift`` (maximum likelihood),
on full second nights and 6- and 12-star refreshes, with paired comparisons of ``auto``
against the standard terms and the ``.mod``; and :func:`integrated_simulation`'s pairs
without and with drift (``--integrated``, ``sky_model_integrated.json``).

Writes ``experiments/results/sky_model_carry_table.json`` and ``.md``; ``--simulate``
the simulated pairs of :func:`simulate` (``sky_model_carry_simulation.json``), ``--drift``
those of the drift refresh (``fit --from --refit-prior drift``, :func:`drift_simulation`,
``sky_model_drift_simulation.json``, in the ``.md`` when there).

Usage::

    python experiments/sky_model_carry_table.py [--simulate | --drift | --integrated | --markdown]
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from isp_jax.pointing.prior_scale import drift_likelihood, drift_posterior

RESULTS = Path(__file__).resolve().parent / "results"


def _harmonic(name: str) -> bool:
    from isp_jax.models.tpoint.harmonics import harmonic_term

    return harmonic_term(name) is not None


def persistence(terms: dict, night) -> dict:
    """IA, IE and the carried harmonics' scale ``rho`` refitted on ``night``, the other
    terms held: ``rho``, its standard error, the exact LOO RMS; and the LOO with the
    harmonics dropped (module docstring)."""
    from isp_jax.selection.selection import design, loo_rms

    harmonics = [n for n in terms if _harmonic(n)]
    held = [n for n in terms if n not in harmonics and n not in ("IA", "IE")]
    target = design(night, ["IA", "IE"])[1]
    if held:
        target = target - design(night, held)[0] @ np.array([terms[n] for n in held])
    field = design(night, harmonics)[0] @ np.array([terms[n] for n in harmonics])
    index = design(night, ["IA", "IE"])[0]
    matrix = np.concatenate([index, field[:, None]], axis=1)
    theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
    sigma2 = float(np.sum((target - matrix @ theta) ** 2)) / (target.size - matrix.shape[1])
    se = float(np.sqrt(sigma2 * np.linalg.inv(matrix.T @ matrix)[-1, -1]))
    return {"rho": float(theta[-1]), "rho_se": se, "scaled_loo_rms_arcsec": loo_rms(matrix, target),
            "dropped_loo_rms_arcsec": loo_rms(index, target)}  # fmt: skip


def group_persistence(terms: dict, night) -> dict:
    """``persistence`` by group: the carried harmonics of elevation only (azimuth multiple
    0) and those with an azimuth multiple, each group's field with its own ``rho``, fitted
    with IA and IE by least squares (the other terms held): ``{group: {"n", "rho",
    "rho_se", "field_rms_arcsec"}}`` (the field's RMS at the night's stars)."""
    from isp_jax.selection.selection import design
    from isp_jax.selection.sky_model import harmonic_orders

    harmonics = [n for n in terms if _harmonic(n)]
    orders = harmonic_orders(harmonics)
    groups = {
        "elevation_only": [n for n, o in zip(harmonics, orders, strict=True) if o[0] == 0],
        "with_azimuth": [n for n, o in zip(harmonics, orders, strict=True) if o[0] != 0],
    }
    groups = {g: names for g, names in groups.items() if names}
    held = [n for n in terms if n not in ("IA", "IE") and n not in harmonics]
    index, target = design(night, ["IA", "IE"])
    if held:
        target = target - design(night, held)[0] @ np.array([terms[n] for n in held])
    fields = [design(night, g)[0] @ np.array([terms[n] for n in g]) for g in groups.values()]
    matrix = np.column_stack([index, *fields])
    theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
    sigma2 = float(np.sum((target - matrix @ theta) ** 2)) / (target.size - matrix.shape[1])
    se = np.sqrt(sigma2 * np.diag(np.linalg.inv(matrix.T @ matrix)))
    return {g: {"n": len(names), "rho": float(theta[2 + k]), "rho_se": float(se[2 + k]),
                "field_rms_arcsec": float(np.sqrt(np.mean(fields[k] ** 2)))}
            for k, (g, names) in enumerate(groups.items())}  # fmt: skip


def _fold(matrix, target, keep, mean=(), precision=None, sigma=1.0):
    """A refresh's squared on-sky error of the star left out of ``keep``: IA, IE (the
    first two columns) free, the others under ``N(mean, precision^-1)``."""
    from isp_jax.fitting.linear import solve_linear

    shifted = target - matrix[:, 2:] @ np.asarray(mean, dtype=float)
    prior = np.zeros((matrix.shape[1],) * 2)
    if precision is not None:
        prior[2:, 2:] = precision
    fit = solve_linear(matrix / sigma, shifted / sigma, mask=keep, prior_precision=prior)
    return float(np.sum((shifted - matrix @ fit.coef)[~keep] ** 2))


def _rms(errors, folds) -> float:
    """The on-sky RMS of the scored stars over ``folds`` (each error a fold's sum)."""
    return float(np.sqrt(np.sum(errors) / sum(np.sum(~keep) // 2 for keep in folds)))


def _folds(n):
    for star in range(n):
        keep = np.ones(2 * n, bool)
        keep[[star, n + star]] = False
        yield keep


def scaled_refresh(terms: dict, night, without=None) -> dict:
    """``--refit-harmonics scale`` on ``night``, the rest held: ``rho`` ± SE under its
    prior and the leave-one-star-out RMS, ``rho`` refitted in every fold (``without``: the
    sky model's standard terms without its harmonics, moved back toward with ``rho``)."""
    from isp_jax.selection import persistence

    found = persistence.harmonic_persistence(night, terms, ["IA", "IE"], without=without)
    shift = persistence.standard_shift(terms, without)
    matrix, target, _, _ = persistence.persistence_system(night, terms, ["IA", "IE"], (), shift)
    errors = []
    for keep in _folds(target.size // 2):
        rho = persistence.persistence_fit(matrix, target, 2, mask=keep)["rho"]
        errors.append(_fold(matrix[:, :2], target - (rho - 1) * matrix[:, -1], keep))
    return {"prior_rho": found["rho"], "prior_rho_se": found["rho_se"],
            "prior_loo_rms_arcsec": float(np.sqrt(np.mean(errors)))}  # fmt: skip


def _default_system(model: dict, night):
    """``fit --from``'s default refresh of ``model`` on ``night`` (module docstring): the
    persistence fit's matrix and target, the constrained terms' covariance, precision and
    mean, the stars' noise."""
    from isp_jax.selection import persistence

    terms = model["terms"]
    names, cov = model["covariance_given_harmonics"]
    constrained = [n for n in names if n not in ("IA", "IE")]
    index = [names.index(n) for n in constrained]
    cov = np.asarray(cov)[np.ix_(index, index)]
    precision = np.linalg.inv(cov)
    precision = (precision + precision.T) / 2  # symmetric to rounding
    shift = persistence.standard_shift(terms, model.get("without_harmonics"))
    matrix, target, _, _ = persistence.persistence_system(night, terms, ["IA", "IE"],
                                                          constrained, shift)  # fmt: skip
    mean = [terms[n] for n in constrained]
    return matrix, target, cov, precision, mean, float(model["sigma"])


def default_loo(model: dict, night, mean: float, width: float, folds=None) -> float:
    """Leave-one-star-out RMS of ``fit --from``'s default refresh of ``model`` on ``night``
    with ``rho``'s prior ``N(mean, width²)``, ``rho`` refitted in every fold (``folds``:
    the refresh's stars of each fold, the others scored; default one left out each)."""
    from isp_jax.selection import persistence

    matrix, target, cov, precision, prior_mean, sigma = _default_system(model, night)
    unshifted = target + matrix[:, 2:-1] @ prior_mean  # _fold takes the prior's mean off itself
    columns, field = matrix[:, :-1], matrix[:, -1]
    errors, folds = [], list(_folds(target.size // 2)) if folds is None else folds
    for keep in folds:
        fold = persistence.persistence_fit(matrix, target, 2, covariance=cov, sigma_arcsec=sigma,
                                           mean=mean, width=width, mask=keep)  # fmt: skip
        errors.append(_fold(columns, unshifted - (fold["rho"] - 1) * field, keep, prior_mean,
                            precision, sigma))  # fmt: skip
    return _rms(errors, folds)


def previous_loo(model: dict, night) -> float:
    """The previous stop's default refresh, for comparison: the harmonics alone scaled
    (no shift of the standard terms), rho ~ N(1, 1) against the stars weighted by the
    model's noise; leave-one-star-out RMS, rho refitted in every fold."""
    from isp_jax.fitting.linear import solve_linear

    matrix, target, cov, precision, mean, sigma = _default_system(
        model | {"without_harmonics": None}, night)  # fmt: skip
    prior = np.zeros((matrix.shape[1],) * 2)
    prior[2:-1, 2:-1] = precision
    prior[-1, -1] = 1.0
    unshifted = target + matrix[:, 2:-1] @ mean
    errors = []
    for keep in _folds(target.size // 2):
        fit = solve_linear(matrix / sigma, target / sigma, prior_precision=prior, mask=keep)
        errors.append(_fold(matrix[:, :-1], unshifted - fit.coef[-1] * matrix[:, -1], keep,
                            mean, precision, sigma))  # fmt: skip
    return float(np.sqrt(np.mean(errors)))


def prior_refresh(model: dict, night) -> dict:
    """``fit --from``'s default refresh (module docstring) on ``night``: ``rho`` ± SE
    fitted with the constrained terms, the stars alone's ``rho`` ± SE (the night's
    scatter; what the persistence prior is estimated from), and the leave-one-star-out RMS
    with the carried harmonics held and scaled by ``rho`` (refitted in every fold)."""
    from isp_jax.selection import persistence

    matrix, target, cov, precision, mean, sigma = _default_system(model, night)
    found = persistence.persistence_fit(matrix, target, 2, covariance=cov, sigma_arcsec=sigma)
    unshifted = target + matrix[:, 2:-1] @ mean
    held = [_fold(matrix[:, :-1], unshifted, keep, mean, precision, sigma)
            for keep in _folds(target.size // 2)]  # fmt: skip
    return {"default_rho": found["rho"], "default_rho_se": found["rho_se"],
            "rho_night": found["rho_data"], "rho_night_se": found["rho_data_se"],
            "default_held_loo_rms_arcsec": float(np.sqrt(np.mean(held))),
            "default_scaled_loo_rms_arcsec": default_loo(model, night, persistence.PRIOR_MEAN,
                                                         persistence.PRIOR_WIDTH),
            "previous_scaled_loo_rms_arcsec": previous_loo(model, night)}  # fmt: skip


def random_effects(rho, se) -> dict:
    """DerSimonian and Laird's random-effects mean of the pairs' ``rho`` (± ``se``): the
    between-pair variance ``tau2`` by moments (Cochran's ``q`` on ``len - 1`` degrees of
    freedom), the mean weighted by ``1 / (se² + tau2)``, and the predictive standard
    deviation of a new pair's ``rho``, ``sqrt(SE(mean)² + tau2)`` (``width``)."""
    rho, se = np.asarray(rho, dtype=float), np.asarray(se, dtype=float)
    w = 1 / se**2
    fixed = np.sum(w * rho) / w.sum()
    q = float(np.sum(w * (rho - fixed) ** 2))
    tau2 = max(0.0, (q - (rho.size - 1)) / (w.sum() - np.sum(w**2) / w.sum()))
    w = 1 / (se**2 + tau2)
    mean = float(np.sum(w * rho) / w.sum())
    return {"mean": mean, "width": float(np.sqrt(1 / w.sum() + tau2)), "tau2": tau2, "q": q,
            "dof": int(rho.size - 1)}  # fmt: skip


def persistence_prior(rows: list[dict], models: dict) -> dict:
    """The persistence prior from the carried ``auto`` models' stars-alone ``rho`` on
    every pair (:func:`random_effects`), and each pair scored with the prior estimated from
    the other pairs (leave-one-pair-out: no pair's own stars in its prior)."""
    import sky_model_table as table

    pairs = [r for r in rows if r["auto"].get("rho_night") is not None]
    rho = [r["auto"]["rho_night"] for r in pairs]
    se = [r["auto"]["rho_night_se"] for r in pairs]
    out = random_effects(rho, se) | {"pairs": [f"{r['from']} -> {r['to']}" for r in pairs]}
    for i, r in enumerate(pairs):
        others = [k for k in range(len(pairs)) if k != i]
        prior = random_effects([rho[k] for k in others], [se[k] for k in others])
        loo = default_loo(models[(r["from"], r["to"])], table._run(r["to"]), prior["mean"],
                          prior["width"])  # fmt: skip
        r["auto"] |= {"lopo_prior_mean": prior["mean"], "lopo_prior_width": prior["width"],
                      "lopo_scaled_loo_rms_arcsec": loo}  # fmt: skip
    return out


def integrated_rho(model: dict, night, keep=None) -> dict:
    """The stars-alone ``rho`` ± SE of ``model`` refreshed on ``night`` (the stars of
    ``keep``) as the integrated refresh fits it: the constrained terms under ``k C`` and
    the stars weighted by ``s``, both the posterior's (:func:`drift_posterior`) with the
    harmonics at the model's values; ``rho``'s own prior left out. What the persistence
    prior under the integrated refresh is estimated from (:func:`integrated_prior`)."""
    from isp_jax.selection import persistence

    matrix, target, cov, _, prior_mean, sigma = _default_system(model, night)
    keep = np.ones(target.size, bool) if keep is None else keep
    unshifted = target + matrix[:, 2:-1] @ prior_mean
    c, s = _scaled("integrated", matrix[:, :-1], unshifted, prior_mean, cov, keep, sigma)
    found = persistence.persistence_fit(matrix, target, 2, covariance=c, sigma_arcsec=s,
                                        mask=keep)  # fmt: skip
    return {"rho_night": found["rho_data"], "rho_night_se": found["rho_data_se"],
            "k": float(c[0, 0] / cov[0, 0]), "s": s}  # fmt: skip


def integrated_prior(sizes=(6, 12), draws: int = 40, seed: int = 33) -> dict:
    """The persistence prior re-estimated under the integrated refresh as
    :func:`persistence_prior` estimated it under the model refresh: a random-effects mean
    of ``auto``'s stars-alone ``rho`` (:func:`integrated_rho`) over the pairs where it
    carries harmonics, and each pair scored (the integrated refresh, full second night and
    ``sizes`` of its stars, the folds of :func:`integrated_table`) with the prior of the
    other pairs only (leave-one-pair-out), beside the code's prior and the standard terms."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import persistence

    code = (persistence.PRIOR_MEAN, persistence.PRIOR_WIDTH)
    pairs = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            model = table._carried(first, "auto")
            if not any(map(_harmonic, model["terms"])):
                continue
            night = table._run(second)
            standard = table._carried(first, "standard")
            pairs.append({"from": first, "to": second, "model": model, "night": night,
                          "standard": (standard["terms"], standard["covariance"],
                                       standard["sigma"]),
                          **integrated_rho(model, night)})  # fmt: skip
        rho = [p["rho_night"] for p in pairs]
        se = [p["rho_night_se"] for p in pairs]
        out = random_effects(rho, se) | {"code_prior": list(code), "rows": []}
        for i, p in enumerate(pairs):
            others = [k for k in range(len(pairs)) if k != i]
            lopo = random_effects([rho[k] for k in others], [se[k] for k in others])
            n = p["night"].obs_az.size - int(np.sum(p["night"].masked))
            cases = _cases(n, sizes, draws, seed)
            row = {"from": p["from"], "to": p["to"], "rho_night": p["rho_night"],
                   "rho_night_se": p["rho_night_se"], "k": p["k"], "s_arcsec": p["s"],
                   "lopo_prior": [lopo["mean"], lopo["width"]]}  # fmt: skip
            for case, folds in cases.items():
                errors = {
                    label: _sky_model_errors(p["model"], p["night"], folds, ("integrated",),
                                             prior)["integrated"]
                    for label, prior in (("code", code), ("all_pairs", (out["mean"], out["width"])),
                                         ("lopo", (lopo["mean"], lopo["width"])))
                }  # fmt: skip
                errors["standard"] = _term_list_errors(p["standard"], p["night"], folds,
                                                       ("integrated",))["integrated"]  # fmt: skip
                row[case] = {label: _rms(e, folds) for label, e in errors.items()} | {
                    "lopo_against_standard": paired(errors["lopo"], errors["standard"], folds),
                    "lopo_against_code": paired(errors["lopo"], errors["code"], folds),
                }
            print(row, flush=True)
            out["rows"].append(row)
    return out


def _prior_system(terms: dict, covariance, night):
    """The prior refresh's system of ``terms`` on ``night`` (``_prior_refreshed_loo``'s):
    the matrix (IA, IE, then the constrained terms of ``covariance``), the target less the
    held terms, the constrained terms' names, mean and covariance."""
    from isp_jax.selection.selection import design

    names, cov = covariance
    keep = [k for k, n in enumerate(names) if n not in ("IA", "IE")]
    constrained = [names[k] for k in keep]
    held = [n for n in terms if n not in ("IA", "IE") and n not in constrained]
    matrix, target = design(night, ["IA", "IE", *constrained])
    if held:
        target = target - design(night, held)[0] @ np.array([terms[n] for n in held])
    mean = np.array([terms[n] for n in constrained])
    return matrix, target, constrained, mean, np.asarray(cov)[np.ix_(keep, keep)]


def drift_refresh(terms: dict, covariance, night) -> dict:
    """The prior refresh with the carried covariance scaled by the night's own ``k`` (and
    the stars weighted by its ``s``, :func:`drift_likelihood`): ``k`` and ``s`` on all the
    night's stars, and the leave-one-star-out RMS with both re-estimated in every fold (no
    star scored by a prior learned from it)."""
    matrix, target, _, mean, cov = _prior_system(terms, covariance, night)
    found = drift_likelihood(matrix, target, mean, cov)
    errors = []
    for keep in _folds(target.size // 2):
        fold = drift_likelihood(matrix, target, mean, cov, keep)
        precision = np.linalg.inv(fold["k"] * cov)
        errors.append(_fold(matrix, target, keep, mean, (precision + precision.T) / 2,
                            fold["s"]))  # fmt: skip
    return {"drift_k": found["k"], "drift_s_arcsec": found["s"],
            "drift_loo_rms_arcsec": float(np.sqrt(np.mean(errors)))}  # fmt: skip


def prior_strength(terms: dict, covariance, sigma: float, night) -> dict:
    """A term list carried as ``fit --from`` does by default (its full covariance as
    prior), with the diagonal of that covariance only (as a ``.mod`` file carries it: no
    correlations), and with the covariance scaled by the night's own drift
    (:func:`drift_refresh`); exact LOO RMS, arcsec."""
    import sky_model_table as table

    names, cov = covariance
    cov = np.asarray(cov)
    return {"default_loo_rms_arcsec": table._prior_refreshed_loo(terms, (names, cov), sigma,
                                                                  night),
            "diagonal_loo_rms_arcsec": table._prior_refreshed_loo(
                terms, (names, np.diag(np.diag(cov))), sigma, night),
            **drift_refresh(terms, (names, cov), night)}  # fmt: skip


def night_alone(night) -> float:
    """The second night's own standard terms, least squares on its stars (exact LOO): what
    the night says without any carried model."""
    from isp_jax.selection import choice
    from isp_jax.selection.selection import loo_rms

    data = choice.run_data(night, order=1)
    return loo_rms(data.matrix(data.standard, np.arange(data.n_stars)), data.y)


def _subsets(n: int, size: int, draws: int, rng):
    """``draws`` folds whose refresh stars are ``size`` of the ``n`` drawn at random."""
    for _ in range(draws):
        keep = np.zeros(2 * n, bool)
        stars = rng.choice(n, size, replace=False)
        keep[np.concatenate([stars, n + stars])] = True
        yield keep


def _cases(n: int, sizes, draws: int, seed: int) -> dict:
    """The folds a refresh is scored on: ``"full"`` (leave one star out of ``n``) and, per
    size, ``draws`` random sets of that many stars (seeded by ``seed + size``)."""
    cases = {"full": list(_folds(n))}
    for size in sizes:
        cases[str(size)] = list(_subsets(n, size, draws, np.random.default_rng(seed + size)))
    return cases


def few_star_refresh(carried: dict, night, sizes=(6, 12), draws: int = 40, seed: int = 33):
    """The models of ``carried`` (``label: (terms, covariance, sigma)``, a term list; or
    ``label: model``, a sky model) refreshed on a few of the night's stars (``sizes``,
    ``draws`` random sets each, the same sets for every model) predicting the others, as
    an observatory refreshes: ``fit --from``'s default refresh, the term lists also with
    their covariance's diagonal and scaled by the drift ``k`` those stars measure
    (:func:`drift_likelihood`), beside the night's own standard terms fitted on them
    (``night_alone``); on-sky RMS of the predicted stars, arcsec."""
    from isp_jax.fitting.linear import solve_linear
    from isp_jax.selection import choice, persistence

    n = night.obs_az.size - int(np.sum(night.masked))
    data = choice.run_data(night, order=1)
    standard = data.matrix(data.standard, np.arange(data.n_stars))
    out = {}
    for size in sizes:
        folds = list(_subsets(n, size, draws, np.random.default_rng(seed + size)))
        row = {}
        alone = []
        for keep in folds:
            coef = solve_linear(standard, data.y, mask=keep).coef
            alone.append(float(np.sum((data.y - standard @ coef)[~keep] ** 2)))
        row["night_alone"] = _rms(alone, folds)
        for label, model in carried.items():
            if isinstance(model, dict):  # a sky model: its default refresh, rho per fold
                row[label] = default_loo(model, night, persistence.PRIOR_MEAN,
                                         persistence.PRIOR_WIDTH, folds)  # fmt: skip
                continue
            terms, (names, cov), sigma = model
            for how, scaled in (("default", cov), ("diagonal", np.diag(np.diag(cov))),
                                ("drift", None), ("drift_noise", None)):  # fmt: skip
                matrix, target, _, mean, c = _prior_system(
                    terms, (names, scaled if scaled is not None else cov), night
                )
                errors = []
                for keep in folds:
                    s = sigma
                    if scaled is None:  # drift_noise: k alone, the stars at the model's noise
                        given = sigma if how == "drift_noise" else None
                        found = drift_likelihood(matrix, target, mean, c, keep, s=given)
                        c_fold, s = found["k"] * c, found["s"]
                    else:
                        c_fold = c
                    precision = np.linalg.inv(c_fold)
                    errors.append(_fold(matrix, target, keep, mean,
                                        (precision + precision.T) / 2, s))  # fmt: skip
                row[f"{label}_{how}"] = _rms(errors, folds)
        out[str(size)] = row
    return out


#: the refreshes compared by :func:`integrated_table`: ``fit --from --refit-prior`` choices
REFRESHES = ("model", "integrated", "drift")


def _scaled(how, matrix, target, mean, cov, keep, sigma):
    """The prior covariance and the stars' noise of the refresh ``how`` on the stars of
    ``keep``: the model's (``model``), ``k C`` and ``s`` by their posterior (``integrated``,
    :func:`drift_posterior` with the model's noise) or maximum likelihood (``drift``)."""
    if how == "model":
        return cov, sigma
    if how == "integrated":
        found = drift_posterior(matrix, target, mean, cov, keep, noise=sigma)
    else:
        found = drift_likelihood(matrix, target, mean, cov, keep)
    return found["k"] * cov, found["s"]


def _term_list_errors(model, night, folds, refreshes=REFRESHES) -> dict:
    """A term list (``(terms, covariance, sigma)``) refreshed on each fold's stars by each of
    ``refreshes``, scored on the fold's other stars: ``{refresh: [each fold's sum of squared
    errors]}``."""
    terms, covariance, sigma = model
    matrix, target, _, mean, cov = _prior_system(terms, covariance, night)
    out = {}
    for how in refreshes:
        errors = []
        for keep in folds:
            c, s = _scaled(how, matrix, target, mean, cov, keep, sigma)
            precision = np.linalg.inv(c)
            errors.append(_fold(matrix, target, keep, mean, (precision + precision.T) / 2, s))
        out[how] = errors
    return out


def _sky_model_errors(model: dict, night, folds, refreshes=REFRESHES, prior=None) -> dict:
    """A sky model refreshed as ``fit --from`` does on each fold's stars with each of
    ``refreshes`` (:func:`isp_jax.pointing.refresh.refresh_problem`): ``k`` and ``s``
    with the harmonics at the model's values, ``rho`` under ``k C`` (its prior ``prior``,
    ``(mean, width)``; default the code's), ``k`` and ``s`` again with the harmonics
    scaled; ``{refresh: [each fold's sum of squared errors]}``."""
    from isp_jax.selection import persistence

    rho_mean, rho_width = prior or (persistence.PRIOR_MEAN, persistence.PRIOR_WIDTH)
    matrix, target, cov, _, prior_mean, sigma = _default_system(model, night)
    unshifted = target + matrix[:, 2:-1] @ prior_mean
    columns, field = matrix[:, :-1], matrix[:, -1]
    out = {}
    for how in refreshes:
        errors = []
        for keep in folds:
            c, s = _scaled(how, columns, unshifted, prior_mean, cov, keep, sigma)
            rho = persistence.persistence_fit(
                matrix,
                target,
                2,
                covariance=c,
                sigma_arcsec=s,
                mean=rho_mean,
                width=rho_width,
                mask=keep,
            )["rho"]
            moved = unshifted - (rho - 1) * field
            if how != "model":
                c, s = _scaled(how, columns, moved, prior_mean, cov, keep, sigma)
            precision = np.linalg.inv(c)
            errors.append(_fold(columns, moved, keep, prior_mean, (precision + precision.T) / 2,
                                s))  # fmt: skip
        out[how] = errors
    return out


def paired(errors, against, folds) -> dict:
    """``errors`` against ``against`` (each fold's sum of squared errors, the same folds):
    the RMS ratio, and the paired difference of the mean squared error per star over its
    standard error across folds (``z``; beyond noise where ``|z| > 2``)."""
    a, b = np.asarray(errors), np.asarray(against)
    stars = np.array([np.sum(~keep) // 2 for keep in folds], dtype=float)
    d = (a - b) / stars
    se = float(np.std(d, ddof=1) / np.sqrt(d.size))
    return {"ratio": _rms(a, folds) / _rms(b, folds),
            "z": float(np.mean(d) / se) if se > 0 else 0.0}  # fmt: skip


def _mixture_fold(matrix, target, keep, mean, cov, sigma, share=1e-4) -> float:
    """The scale mixture's squared error on the stars left out of ``keep``: the predictive
    mean averaged over the posterior of ``k`` and ``s`` (:func:`drift_posterior`'s grid,
    the points holding all but ``share`` of its mass), not the refresh's plug-in."""
    found = drift_posterior(matrix, target, mean, cov, keep, noise=sigma, grid=True)["grid"]
    w = found["weights"]
    order = np.argsort(w, axis=None)[::-1]
    kept = order[: int(np.searchsorted(np.cumsum(w.flat[order]), 1 - share)) + 1]
    shifted = target - matrix[:, 2:] @ np.asarray(mean, dtype=float)
    a, b = matrix[keep], shifted[keep]
    inverse = np.linalg.inv(cov)
    inverse = (inverse + inverse.T) / 2
    i, j = np.unravel_index(kept, w.shape)
    k, s2 = found["k"][i], found["s"][j] ** 2
    prior = np.zeros((matrix.shape[1],) * 2)
    prior[2:, 2:] = inverse
    normal = (a.T @ a)[None] / s2[:, None, None] + prior[None] / k[:, None, None]
    theta = np.linalg.solve(normal, (a.T @ b)[None, :, None] / s2[:, None, None])[..., 0]
    weights = w.flat[kept] / w.flat[kept].sum()
    prediction = matrix @ (weights @ theta)  # the predictive mean: linear in theta
    return float(np.sum((shifted - prediction)[~keep] ** 2))


def mixture_table(sizes=(6, 12), draws: int = 40, seed: int = 33) -> list[dict]:
    """The plug-in integrated refresh against the scale mixture's predictive mean
    (:func:`_mixture_fold`) and the model refresh, for the term lists carried
    (the standard terms, ``fdr``, the ``.mod``), on the folds of :func:`integrated_table`."""
    import sky_model_table as table

    from isp_jax.apply import load_model
    from isp_jax.runtime.blas_threads import single_blas_thread

    rows = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            n = night.obs_az.size - int(np.sum(night.masked))
            cases = _cases(n, sizes, draws, seed)
            carried = {}
            for method in ("standard", "fdr"):
                model = table._carried(first, method)
                carried[method] = (model["terms"], model["covariance"], model["sigma"])
            mod = table.DATA / f"{first}_fauto.mod"
            if mod.is_file():
                tpoint = load_model(mod)
                carried["tpoint_fauto_mod"] = (
                    {**dict(zip(tpoint.names, tpoint.values, strict=True)), **dict(tpoint.fixed)},
                    (tuple(tpoint.names), np.asarray(tpoint.covariance)),
                    float(tpoint.noise["sigma_arcsec"]))  # fmt: skip
            row = {"from": first, "to": second}
            for case, folds in cases.items():
                row[case] = {}
                for label, (terms, covariance, sigma) in carried.items():
                    v = {
                        how: _rms(e, folds)
                        for how, e in _term_list_errors(
                            (terms, covariance, sigma), night, folds, ("model", "integrated")
                        ).items()
                    }
                    matrix, target, _, mean, cov = _prior_system(terms, covariance, night)
                    v["mixture"] = _rms([_mixture_fold(matrix, target, keep, mean, cov, sigma)
                                         for keep in folds], folds)  # fmt: skip
                    row[case][label] = v
            print(row, flush=True)
            rows.append(row)
    return rows


def scale_diagnosis(sizes=(6, 12), draws: int = 40, seed: int = 33) -> list[dict]:
    """Where the integrated refresh's plug-in ``k`` and ``s`` cost on a few stars: the
    standard terms carried on every pair, ``k``'s posterior on the full second night (its
    mean in log and 68 % interval) and on ``sizes`` of its stars (the folds of
    :func:`integrated_table`: median and quartiles of the folds' ``k``), and those folds'
    on-sky RMS (arcsec) with the model's ``k = 1`` and noise (``model``), the posterior's
    ``k`` and ``s`` (``integrated``), ``k = 1`` with the posterior's ``s`` and the posterior's
    ``k`` with the model's noise: which of the two the few-star loss comes from."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread

    rows = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            model = table._carried(first, "standard")
            sigma = model["sigma"]
            matrix, target, _, mean, cov = _prior_system(model["terms"], model["covariance"],
                                                         night)  # fmt: skip
            n = target.size // 2
            full = drift_posterior(matrix, target, mean, cov, noise=sigma)
            row = {
                "from": first,
                "to": second,
                "stars": n,
                "model_sigma_arcsec": sigma,
                "full": {"k": full["k"], "k_interval": full["k_interval"], "s": full["s"]},
            }
            for size in sizes:
                folds = list(_subsets(n, size, draws, np.random.default_rng(seed + size)))
                errors = {"model": [], "integrated": [], "k1_s_posterior": [],
                          "k_posterior_s_model": []}  # fmt: skip
                ks = []
                for keep in folds:
                    found = drift_posterior(matrix, target, mean, cov, keep, noise=sigma)
                    ks.append(found["k"])
                    for label, (k, s) in (
                        ("model", (1.0, sigma)),
                        ("integrated", (found["k"], found["s"])),
                        ("k1_s_posterior", (1.0, found["s"])),
                        ("k_posterior_s_model", (found["k"], sigma)),
                    ):
                        precision = np.linalg.inv(k * cov)
                        errors[label].append(
                            _fold(matrix, target, keep, mean, (precision + precision.T) / 2, s)
                        )
                row[str(size)] = {
                    "k_median": float(np.median(ks)),
                    "k_quartiles": [float(q) for q in np.percentile(ks, [25, 75])],
                    **{label: _rms(e, folds) for label, e in errors.items()},
                    "integrated_against_model": paired(
                        errors["integrated"], errors["model"], folds
                    ),
                }
            print(row, flush=True)
            rows.append(row)
    return rows


def integrated_table(sizes=(6, 12), draws: int = 40, seed: int = 33) -> list[dict]:
    """The refreshes of :data:`REFRESHES` side by side on every pair: the standard terms,
    ``auto`` (a sky model where it found harmonics, else the standard terms), ``fdr`` and
    TPOINT's ``.mod`` carried from the first night, refreshed on the whole second night
    (exact leave-one-star-out: ``k`` and ``s`` re-estimated in every fold) and on ``sizes``
    of its stars (``draws`` random sets, the same as :func:`few_star_refresh`'s) predicting
    the others; on-sky RMS, arcsec."""
    import sky_model_table as table

    from isp_jax.apply import load_model
    from isp_jax.runtime.blas_threads import single_blas_thread

    rows = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            n = night.obs_az.size - int(np.sum(night.masked))
            cases = _cases(n, sizes, draws, seed)
            carried = {}
            for method in ("standard", "auto", "fdr"):
                model = table._carried(first, method)
                if method == "auto" and any(map(_harmonic, model["terms"])):
                    carried[method] = model
                elif method == "auto":
                    carried[method] = carried["standard"]
                else:
                    carried[method] = (model["terms"], model["covariance"], model["sigma"])
            mod = table.DATA / f"{first}_fauto.mod"
            if mod.is_file():
                tpoint = load_model(mod)
                carried["tpoint_fauto_mod"] = (
                    {**dict(zip(tpoint.names, tpoint.values, strict=True)), **dict(tpoint.fixed)},
                    (tuple(tpoint.names), np.asarray(tpoint.covariance)),
                    float(tpoint.noise["sigma_arcsec"]))  # fmt: skip
            row = {"from": first, "to": second}
            for case, folds in cases.items():
                errors = {label: (_sky_model_errors(m, night, folds) if isinstance(m, dict)
                                  else _term_list_errors(m, night, folds))
                          for label, m in carried.items()}  # fmt: skip
                row[case] = {label: {how: _rms(e, folds) for how, e in v.items()}
                             for label, v in errors.items()}  # fmt: skip
                auto = errors["auto"]["integrated"]
                row[case]["paired"] = {  # the integrated auto against the others
                    "auto_against_standard": paired(auto, errors["standard"]["integrated"], folds),
                    "auto_against_model_refresh": paired(auto, errors["auto"]["model"], folds),
                } | ({"auto_against_mod": paired(auto, errors["tpoint_fauto_mod"]["integrated"],
                                                 folds)}
                     if "tpoint_fauto_mod" in errors else {})  # fmt: skip
            print(row, flush=True)
            rows.append(row)
    return rows


def integrated_markdown(rows: list[dict]) -> list[str]:
    """The refreshes of :func:`integrated_table`, and auto's against the others."""
    labels = ("standard", "auto", "fdr", "tpoint_fauto_mod")
    lines = ["The refreshes side by side (`fit --from --refit-prior model | integrated |"
             " drift`; `integrated`: k and s averaged over their posterior,"
             " `isp_jax.pointing.prior_scale.drift_posterior`; `drift`: maximum likelihood):"
             " each model carried from the first night and refreshed on the whole second night"
             " (exact LOO, k and s re-estimated in every fold) or on 6 or 12 of its stars (the"
             " same 40 random sets as above) predicting the others; on-sky RMS, arcsec,"
             " model / integrated / drift; and the integrated auto's RMS over the integrated"
             " standard terms', the integrated `.mod`'s and the model refresh of auto (paired z:"
             " the mean difference of squared errors per star over its standard error across"
             " the folds; beyond noise where |z| > 2):", "",
             "| from -> to | stars | " + " | ".join(labels)
             + " | integrated auto against standard / .mod / auto's model refresh |",
             "|---|---:|" + "---:|" * (len(labels) + 1)]  # fmt: skip
    for r in rows:
        for case in [c for c in r if c not in ("from", "to")]:
            p = r[case]["paired"]
            cells = []
            for label in labels:
                v = r[case].get(label)
                cells.append("-" if v is None else " / ".join(f"{v[h]:.2f}" for h in REFRESHES))
            against = " / ".join("-" if key not in p else
                                 f"{p[key]['ratio']:.3f} ({p[key]['z']:+.1f})"
                                 for key in ("auto_against_standard", "auto_against_mod",
                                             "auto_against_model_refresh"))  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {case} | " + " | ".join(cells)
                         + f" | {against} |")  # fmt: skip
    return [*lines, ""]


def mod_diagnosis(first: str, night) -> dict:
    """Why TPOINT's ``.mod`` of ``first`` carries as it does: refreshed as ``fit --from
    FILE.mod`` does (its sigmas a diagonal covariance); its term list refitted by least
    squares on the first night's stars and carried with that fit's full covariance and
    with its diagonal; and each free term's value beside its refit on the second night
    (the ``.mod``'s term list and IE free there; ± standard errors)."""
    import sky_model_table as table

    from isp_jax.apply import load_model
    from isp_jax.selection.selection import design

    tpoint = load_model(table.DATA / f"{first}_fauto.mod")
    free = list(tpoint.names)
    terms = {**dict(zip(free, tpoint.values, strict=True)), **dict(tpoint.fixed)}
    cov = np.asarray(tpoint.covariance)
    out = {"default_loo_rms_arcsec": table._prior_refreshed_loo(
        terms, (tuple(free), cov), float(tpoint.noise["sigma_arcsec"]), night)}  # fmt: skip
    matrix, target = design(table._run(first), free)
    theta = np.linalg.lstsq(matrix, target, rcond=None)[0]
    s2 = float(np.sum((target - matrix @ theta) ** 2)) / (target.size - len(free))
    refit = dict(zip(free, theta, strict=True))
    full = s2 * np.linalg.inv(matrix.T @ matrix)
    sigma = float(np.sqrt(s2))
    out["refit_full_loo_rms_arcsec"] = table._prior_refreshed_loo(refit, (tuple(free), full),
                                                                  sigma, night)  # fmt: skip
    out["refit_diagonal_loo_rms_arcsec"] = table._prior_refreshed_loo(
        refit, (tuple(free), np.diag(np.diag(full))), sigma, night
    )
    second = [*free, *(["IE"] if "IE" not in free else [])]
    matrix, target = design(night, second)
    theta, s2 = np.linalg.lstsq(matrix, target, rcond=None)[0], None
    s2 = float(np.sum((target - matrix @ theta) ** 2)) / (target.size - len(second))
    se2 = np.sqrt(s2 * np.diag(np.linalg.inv(matrix.T @ matrix)))
    out["terms"] = {n: {"value": terms[n], "se": float(np.sqrt(cov[k, k])),
                        "second_night": float(theta[second.index(n)]),
                        "second_night_se": float(se2[second.index(n)]),
                        "harmonic": _harmonic(n)}
                    for k, n in enumerate(free)}  # fmt: skip
    return out


def carry_table() -> dict:
    import sky_model_table as table

    from isp_jax.apply import load_model
    from isp_jax.io.modfile import read_mod
    from isp_jax.runtime.blas_threads import single_blas_thread

    nested = {
        r["run"]: {m: v["nested_loo_rms_arcsec"] for m, v in r["methods"].items()}
        for r in json.loads((RESULTS / "sky_model_table.json").read_text())["runs"]
    }
    rows, models = [], {}
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            row = {"from": first, "to": second, "first_night_nested_loo_rms_arcsec":
                   nested[first], "night_alone_loo_rms_arcsec": night_alone(night)}  # fmt: skip
            carried = {}  # what the few-star refresh carries
            for method in ("standard", "smooth", "auto", "fdr"):
                model = table._carried(first, method)
                terms = model["terms"]
                if method in ("standard", "fdr"):
                    carried[method] = (terms, model["covariance"], model["sigma"])
                elif method == "auto" and any(map(_harmonic, terms)):
                    carried[method] = model
                row[method] = {"held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                               "n_harmonics": sum(map(_harmonic, terms))}  # fmt: skip
                if method in ("standard", "fdr"):  # term lists: fit --from's prior refresh
                    row[method] |= prior_strength(terms, model["covariance"], model["sigma"],
                                                  night)  # fmt: skip
                    row[method]["terms"] = list(terms)
                    if row[method]["n_harmonics"]:
                        row[method] |= persistence(terms, night)
                        row[method]["groups"] = group_persistence(terms, night)
                    continue
                if row[method]["n_harmonics"]:
                    without = model.get("without_harmonics")
                    row[method] |= persistence(terms, night)
                    row[method]["groups"] = group_persistence(terms, night)
                    row[method] |= scaled_refresh(terms, night, without)
                    row[method] |= prior_refresh(model, night)
                    models[(first, second)] = model
            mod = table.DATA / f"{first}_fauto.mod"
            if mod.is_file():
                saved = read_mod(mod)
                terms = dict(zip(saved.names, saved.values, strict=True))
                row["tpoint_fauto_mod"] = {
                    "held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                    "n_harmonics": sum(map(_harmonic, terms)),
                }
                if row["tpoint_fauto_mod"]["n_harmonics"]:
                    found = persistence(terms, night) | scaled_refresh(terms, night)
                    row["tpoint_fauto_mod"] |= found | {"groups": group_persistence(terms, night)}
                row["tpoint_fauto_mod"] |= mod_diagnosis(first, night)
                tpoint = load_model(mod)
                carried["tpoint_fauto_mod"] = (
                    {**dict(zip(tpoint.names, tpoint.values, strict=True)), **dict(tpoint.fixed)},
                    (tuple(tpoint.names), np.asarray(tpoint.covariance)),
                    float(tpoint.noise["sigma_arcsec"]))  # fmt: skip
            row["few_stars"] = few_star_refresh(carried, night)
            print(row, flush=True)
            rows.append(row)
        prior = persistence_prior(rows, models)
    return {"rows": rows, "persistence_prior": prior}


def _simulated_night(rng, n, terms, noise):
    """``n`` stars above 20 deg whose offsets are ``terms`` (arcsec) and Gaussian noise."""
    from isp_jax.io.tpoint_file import PointingRun
    from isp_jax.models.tpoint.terms import corrections
    from isp_jax.units import ARCSEC

    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(np.radians(20), np.radians(80), n)
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, noise, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, noise, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


def simulate(pairs: int = 20, seed: int = 33) -> list[dict]:
    """Simulated pairs of nights: a first night of 40 stars with the standard terms and two
    harmonics of twice the noise (1"), ``auto`` fitted there (harmonics up to multiple 2)
    and carried to a second night of 40 stars whose standard terms moved (2" per term, 10"
    the index terms) and whose harmonics are the first's times ``persists`` (0, the prior's
    mean, 1), its noise 1". Each pair's default refresh (leave-one-star-out, rho refitted in
    every fold) of ``auto``'s model, under the persistence prior and under the previous
    stop's rule, against the standard terms carried the same way: the mean ratio and the
    pairs where ``auto`` is worse."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import persistence

    rng = np.random.default_rng(seed)
    standard = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0,
                "TF": 2.0, "TX": 1.0}  # fmt: skip
    harmonics = {"HASA2": 2.0, "HECE2": -2.0}
    rows = []
    with single_blas_thread():
        for persists in (0.0, persistence.PRIOR_MEAN, 1.0):
            ratios, previous, worse = [], [], 0
            for _ in range(pairs):
                first = _simulated_night(rng, 40, standard | harmonics, 1.0)
                model = table._carried("simulated", "auto", run=first, order=2)
                if not any(_harmonic(n) for n in model["terms"]):
                    continue  # auto found no harmonics: it carries the standard terms
                moved = {n: v + rng.normal(0, 10.0 if n in ("IA", "IE") else 2.0)
                         for n, v in standard.items()}  # fmt: skip
                night = _simulated_night(rng, 40, moved | {n: persists * v for n, v in
                                                           harmonics.items()}, 1.0)  # fmt: skip
                carried = table._carried("simulated", "standard", run=first, order=2)
                base = table._prior_refreshed_loo(carried["terms"], carried["covariance"],
                                                  carried["sigma"], night)  # fmt: skip
                new = default_loo(model, night, persistence.PRIOR_MEAN, persistence.PRIOR_WIDTH)
                ratios.append(new / base)
                previous.append(previous_loo(model, night) / base)
                worse += new > base
            rows.append({"persists": persists, "pairs": len(ratios),
                         "mean_ratio": float(np.mean(ratios)),
                         "max_ratio": float(np.max(ratios)), "worse": int(worse),
                         "previous_mean_ratio": float(np.mean(previous)),
                         "previous_max_ratio": float(np.max(previous))})  # fmt: skip
            print(rows[-1], flush=True)
    return rows


def drift_simulation(pairs: int = 40, seed: int = 29, sizes=(6, 12), draws: int = 10) -> list:
    """Simulated pairs of nights for the drift refresh (``--refit-prior drift``): a first
    night of 40 stars (the standard terms, noise 1"), its least squares carried with its
    covariance to a second night of 40 stars whose terms did not drift (only IA and IE
    moved: ``k`` should be near 1), and whose other terms drifted by 2" each (10" IA and
    IE). Each pair: the default refresh (``--refit-prior model``) and the drift refresh,
    exact LOO on the full night and few-star refreshes (``sizes`` stars, ``draws`` sets)
    predicting the other stars; the drift refresh's ``k``, and how often its interval
    holds 1 on the nights without drift."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread

    rng = np.random.default_rng(seed)
    standard = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0,
                "TF": 2.0, "TX": 1.0}  # fmt: skip
    rows = []
    with single_blas_thread():
        for drift in (0.0, 2.0):
            found = {"loo_ratio": [], "k": [], "covers_1": []} | {
                f"few_{n}_ratio": [] for n in sizes
            }
            for _ in range(pairs):
                first = _simulated_night(rng, 40, standard, 1.0)
                model = table._carried("simulated", "standard", run=first, order=2)
                terms, covariance, sigma = model["terms"], model["covariance"], model["sigma"]
                moved = {n: v + rng.normal(0, 10.0 if n in ("IA", "IE") else drift)
                         for n, v in standard.items()}  # fmt: skip
                night = _simulated_night(rng, 40, moved, 1.0)
                default = table._prior_refreshed_loo(terms, covariance, sigma, night)
                refresh = drift_refresh(terms, covariance, night)
                found["loo_ratio"].append(refresh["drift_loo_rms_arcsec"] / default)
                found["k"].append(refresh["drift_k"])
                matrix, target, _, mean, c = _prior_system(terms, covariance, night)
                lo, hi = drift_likelihood(matrix, target, mean, c)["k_interval"]
                found["covers_1"].append(lo <= 1.0 <= hi)
                for size in sizes:
                    folds = list(_subsets(40, size, draws, rng))
                    precision = np.linalg.inv(c)
                    both = {"model": [], "drift": []}
                    for keep in folds:
                        both["model"].append(
                            _fold(matrix, target, keep, mean, (precision + precision.T) / 2, sigma)
                        )
                        fold = drift_likelihood(matrix, target, mean, c, keep)
                        p = np.linalg.inv(fold["k"] * c)
                        both["drift"].append(_fold(matrix, target, keep, mean, (p + p.T) / 2,
                                                   fold["s"]))  # fmt: skip
                    found[f"few_{size}_ratio"].append(
                        _rms(both["drift"], folds) / _rms(both["model"], folds)
                    )
            row = {"drift_arcsec": drift, "pairs": pairs,
                   "k_median": float(np.median(found["k"])),
                   "k_quartiles": [float(q) for q in np.percentile(found["k"], [25, 75])],
                   "k_interval_holds_1": float(np.mean(found["covers_1"]))}  # fmt: skip
            for key in ("loo_ratio", *(f"few_{n}_ratio" for n in sizes)):
                row[key] = {"mean": float(np.mean(found[key])), "max": float(np.max(found[key])),
                            "worse": int(np.sum(np.asarray(found[key]) > 1.0))}  # fmt: skip
            print(row, flush=True)
            rows.append(row)
    return rows


def integrated_simulation(
    pairs: int = 40, seed: int = 31, sizes=(6, 12), draws: int = 10
) -> list[dict]:
    """:func:`drift_simulation`'s pairs (the same nights' law, another seed) for the
    integrated refresh (``--refit-prior integrated``): its RMS over the model refresh's
    (``--refit-prior model``) on the full night (exact LOO) and on ``sizes`` stars predicting
    the others, with the terms not drifting (the cost of not knowing there is no drift) and
    drifting by 2" each; its ``k``; and the scale mixture's RMS (:func:`_mixture_fold`) over
    the integrated refresh's on the same folds (``mixture_full``, ``mixture_6``, ...)."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread

    rng = np.random.default_rng(seed)
    standard = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0,
                "TF": 2.0, "TX": 1.0}  # fmt: skip
    rows = []
    with single_blas_thread():
        for drift in (0.0, 2.0):
            cases_ = ("full", *map(str, sizes))
            found = {"k": []} | {c: [] for c in cases_} | {f"mixture_{c}": [] for c in cases_}
            for _ in range(pairs):
                first = _simulated_night(rng, 40, standard, 1.0)
                model = table._carried("simulated", "standard", run=first, order=2)
                carried = (model["terms"], model["covariance"], model["sigma"])
                moved = {n: v + rng.normal(0, 10.0 if n in ("IA", "IE") else drift)
                         for n, v in standard.items()}  # fmt: skip
                night = _simulated_night(rng, 40, moved, 1.0)
                matrix, target, _, mean, c = _prior_system(model["terms"], model["covariance"],
                                                           night)  # fmt: skip
                found["k"].append(drift_posterior(matrix, target, mean, c,
                                                  noise=model["sigma"])["k"])  # fmt: skip
                cases = {"full": list(_folds(40))} | {
                    str(n): list(_subsets(40, n, draws, rng)) for n in sizes
                }
                for case, folds in cases.items():
                    v = _term_list_errors(carried, night, folds, ("model", "integrated"))
                    found[case].append(_rms(v["integrated"], folds) / _rms(v["model"], folds))
                    mixture = [_mixture_fold(matrix, target, keep, mean, c, model["sigma"])
                               for keep in folds]  # fmt: skip
                    found[f"mixture_{case}"].append(_rms(mixture, folds)
                                                    / _rms(v["integrated"], folds))  # fmt: skip
            row = {
                "drift_arcsec": drift,
                "pairs": pairs,
                "k_median": float(np.median(found["k"])),
                "k_quartiles": [float(q) for q in np.percentile(found["k"], [25, 75])],
            }
            for case in (*cases_, *(f"mixture_{c}" for c in cases_)):
                x = np.asarray(found[case])
                row[case] = {"mean": float(x.mean()), "max": float(x.max()),
                             "worse": int(np.sum(x > 1.0))}  # fmt: skip
            print(row, flush=True)
            rows.append(row)
    return rows


def mixture_markdown(rows: list[dict] | None) -> list[str]:
    """The plug-in against the scale mixture (:func:`mixture_table`)."""
    if not rows:
        return []
    labels = ("standard", "fdr", "tpoint_fauto_mod")
    lines = ["The integrated refresh uses k and s at their posterior means in log (one Gaussian"
             " prior); the scale mixture averages the predictive mean over their posterior"
             " instead (`mixture_table`): model / integrated (plug-in) / mixture, on-sky RMS,"
             " arcsec, the same folds:", "",
             "| from -> to | stars | " + " | ".join(labels) + " |",
             "|---|---:|" + "---:|" * len(labels)]  # fmt: skip
    for r in rows:
        for case in [c for c in r if c not in ("from", "to")]:
            cells = ["-" if r[case].get(m) is None else " / ".join(
                f"{r[case][m][h]:.2f}" for h in ("model", "integrated", "mixture"))
                for m in labels]  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {case} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def integrated_prior_markdown(found: dict | None) -> list[str]:
    """The persistence prior re-estimated under the integrated refresh
    (:func:`integrated_prior`) and its leave-one-pair-out check."""
    if not found:
        return []
    code = found["code_prior"]
    lines = ["rho's persistence prior re-estimated under the integrated refresh"
             " (`integrated_prior`: auto's stars-alone rho with the constrained terms under k C"
             " and the stars weighted by s, DerSimonian-Laird over the pairs where auto carries"
             f" harmonics): mean {found['mean']:.3f}, predictive SD {found['width']:.3f}"
             f" (tau2 {found['tau2']:.4f}, Q = {found['q']:.2f} on {found['dof']} degrees of"
             f" freedom), against the code's N({code[0]:.2f}, {code[1]:.2f}^2) estimated under"
             " the model refresh. auto refreshed by the integrated refresh with the code's"
             " prior / the re-estimated one (all pairs) / the one of the other pairs only"
             " (leave-one-pair-out, the honest check), beside the integrated standard terms;"
             " on-sky RMS, arcsec, the folds of the table above; and the LOPO prior's RMS over"
             " the standard terms' and the code prior's (paired z):", "",
             "| from -> to | rho alone (k) | LOPO prior | stars | code / all pairs / LOPO |"
             " standard | LOPO against standard / code |",
             "|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in found["rows"]:
        for case in [c for c in r if c in ("full", "6", "12")]:
            v = r[case]
            against = " / ".join(f"{v[key]['ratio']:.3f} ({v[key]['z']:+.1f})"
                                 for key in ("lopo_against_standard",
                                             "lopo_against_code"))  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {r['rho_night']:.3f} ± "
                         f"{r['rho_night_se']:.3f} ({r['k']:.0f}) | {r['lopo_prior'][0]:.2f} ± "
                         f"{r['lopo_prior'][1]:.2f} | {case} | {v['code']:.3f} / "
                         f"{v['all_pairs']:.3f} / {v['lopo']:.3f} | {v['standard']:.3f} |"
                         f" {against} |")  # fmt: skip
    return [*lines, ""]


def scale_diagnosis_markdown(rows: list[dict] | None) -> list[str]:
    """The few-star refreshes of :func:`scale_diagnosis`."""
    if not rows:
        return []
    lines = ["Where the plug-in costs on a few stars (`scale_diagnosis`, the standard terms"
             " carried): k's posterior on the full second night (mean in log, 68 % interval)"
             " and on the 6- and 12-star sets (median, quartiles), and those sets' on-sky RMS,"
             " arcsec, with k = 1 and the model's noise (the model refresh) / the posterior's"
             " k and s (integrated) / k = 1 and the posterior's s / the posterior's k and the"
             " model's noise; integrated over model (paired z):", "",
             "| from -> to | full night: k (interval) | stars | k: median (quartiles) |"
             " model / integrated / k = 1 / model's noise | integrated over model |",
             "|---|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        lo, hi = r["full"]["k_interval"]
        for size in [c for c in r if c.isdigit()]:
            v, q = r[size], r[size]["k_quartiles"]
            p = v["integrated_against_model"]
            lines.append(f"| {r['from']} -> {r['to']} | {r['full']['k']:.1f} ({lo:.1f} to"
                         f" {hi:.1f}) | {size} | {v['k_median']:.1f} ({q[0]:.1f} to {q[1]:.1f})"
                         " | " + " / ".join(f"{v[h]:.2f}" for h in
                                            ("model", "integrated", "k1_s_posterior",
                                             "k_posterior_s_model"))
                         + f" | {p['ratio']:.3f} ({p['z']:+.1f}) |")  # fmt: skip
    return [*lines, ""]


def integrated_simulation_markdown(rows: list[dict]) -> list[str]:
    """The simulated pairs of :func:`integrated_simulation`."""
    lines = ["Simulated pairs for the integrated refresh (`sky_model_carry_table.py"
             f" --integrated`; {rows[0]['pairs']} pairs each, 40 stars a night, noise 1\", the"
             " standard terms fitted on the first night and carried with their covariance):"
             " the integrated refresh's RMS over the model refresh's (`--refit-prior model`),"
             " mean / max / pairs worse, on the full night (exact LOO) and refreshed on 6 and"
             " 12 stars predicting the others (10 random sets a pair); its k on the full night"
             " (median, quartiles); and the scale mixture's RMS over the integrated refresh's"
             " (plug-in), the same folds (`mixture`):", "",
             "| the other terms drift by | k: median (quartiles) | full night | 6 stars |"
             " 12 stars | mixture: full night | 6 stars | 12 stars |",
             "|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip

    def ratio(v):
        return "-" if v is None else f"{v['mean']:.3f} / {v['max']:.3f} / {v['worse']}"

    for r in rows:
        lo, hi = r["k_quartiles"]
        mixture = " | ".join(ratio(r.get(f"mixture_{c}")) for c in ("full", "6", "12"))
        lines.append(f"| {r['drift_arcsec']:g}\" | {r['k_median']:.2f} ({lo:.2f} to {hi:.2f}) |"
                     f" {ratio(r['full'])} | {ratio(r['6'])} | {ratio(r['12'])} |"
                     f" {mixture} |")  # fmt: skip
    return [
        *lines,
        "",
        "In the tables below `default` is the model refresh (`--refit-prior"
        " model`), `fit --from`'s default until the integrated refresh replaced it.",
        "",
    ]


def drift_markdown(rows: list[dict]) -> list[str]:
    """The simulated pairs of :func:`drift_simulation`."""
    lines = ["", "Simulated pairs for the drift refresh (`--refit-prior drift`; "
             f"{rows[0]['pairs']} pairs each, 40 stars a night, noise 1\", the standard terms"
             " fitted on the first night and carried with their covariance): the drift"
             " refresh's RMS over the default's (`--refit-prior model`), mean / max / pairs"
             " worse, on the full night (exact LOO) and refreshed on 6 and 12 stars predicting"
             " the others; its k (median, quartiles) and how often k's 68 % interval holds 1:",
             "", "| the other terms drift by | k: median (quartiles) | interval holds 1 |"
             " full night | 6 stars | 12 stars |", "|---:|---:|---:|---:|---:|---:|"]  # fmt: skip

    def ratio(v):
        return f"{v['mean']:.3f} / {v['max']:.3f} / {v['worse']}"

    for r in rows:
        lo, hi = r["k_quartiles"]
        lines.append(f"| {r['drift_arcsec']:g}\" | {r['k_median']:.2f} ({lo:.2f} to {hi:.2f}) |"
                     f" {100 * r['k_interval_holds_1']:.0f} % | {ratio(r['loo_ratio'])} |"
                     f" {ratio(r['few_6_ratio'])} | {ratio(r['few_12_ratio'])} |")  # fmt: skip
    return [*lines, ""]


def markdown(table: dict) -> str:
    def cell(v, key):
        return f"{v[key]:.2f}" if v.get(key) is not None else "-"

    def pm(v, key):
        return f"{v[key]:.2f} ± {v[key + '_se']:.2f}" if v.get(key) is not None else "-"

    def fine(v, key):  # the default refresh's differences are a few 0.1 %: three decimals
        return f"{v[key]:.3f}" if v.get(key) is not None else "-"

    rows, prior = table["rows"], table["persistence_prior"]
    lines = ["Carried to the next night and refreshed as `fit --from` does by default (IA, IE"
             " free, the model's other standard terms under its covariance as a prior, the"
             " stars weighted by its noise; exact leave-one-star-out RMS, arcsec, rho"
             " refitted in every fold): the standard terms; the sky model with its harmonics"
             " held; scaled by rho with the persistence prior"
             f" N({prior['mean']:.2f}, {prior['width']:.2f}²) of all the pairs (`scaled`),"
             " and with the prior of the other pairs only (`left-one-pair-out`, its mean ±"
             " width); `rho`: with that prior, and the stars alone (their scatter).", "",
             "| from -> to | standard | model | held | scaled | left-one-pair-out | rho |"
             " rho, the stars alone | previous stop's (harmonics alone, N(1, 1)) |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        for model in ("smooth", "auto"):
            v = r[model]
            if not v["n_harmonics"]:
                continue
            lopo = "-"
            if v.get("lopo_scaled_loo_rms_arcsec") is not None:
                lopo = (f"{v['lopo_scaled_loo_rms_arcsec']:.3f} ({v['lopo_prior_mean']:.2f}"
                        f" ± {v['lopo_prior_width']:.2f})")  # fmt: skip
            standard = r["standard"]["default_loo_rms_arcsec"]
            lines.append(f"| {r['from']} -> {r['to']} | {standard:.3f}"
                         f" | {model} ({v['n_harmonics']} harmonics) |"
                         f" {fine(v, 'default_held_loo_rms_arcsec')} |"
                         f" {fine(v, 'default_scaled_loo_rms_arcsec')} | {lopo} |"
                         f" {pm(v, 'default_rho')} | {pm(v, 'rho_night')} |"
                         f" {fine(v, 'previous_scaled_loo_rms_arcsec')} |")  # fmt: skip
    lines += ["", f"The persistence prior: DerSimonian-Laird mean {prior['mean']:.3f}, predictive"
              f" width {prior['width']:.3f}, between-pair variance {prior['tau2']:.3f}"
              f" (Cochran's Q = {prior['q']:.2f} on {prior['dof']} degrees of freedom), from"
              f" `auto`'s stars-alone rho on {', '.join(prior['pairs'])}.", "",
              "The same, IA and IE refreshed and the rest held (exact LOO, arcsec); `rho`: the"
              " carried harmonics' scale refitted with IA and IE by least squares (± its SE;"
              " the harmonics alone, the standard terms not moved); `scaled`: that refresh's"
              " LOO; `dropped`: the harmonics left out; `prior rho` and"
              " `--refit-harmonics scale`: rho under the persistence prior, the standard terms"
              " moved with it, and that refresh's LOO (every fold refitted):", "",
              "| from -> to | standard | model | held | rho | scaled | dropped | prior rho |"
              " --refit-harmonics scale |",
              "|---|---:|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        for model in ("smooth", "auto", "fdr", "tpoint_fauto_mod"):
            if model not in r or (model == "fdr" and not r[model]["n_harmonics"]):
                continue
            v = r[model]
            rho = f"{v['rho']:.2f} ± {v['rho_se']:.2f}" if "rho" in v else "-"
            scaled = (f"{v['prior_rho']:.2f} ± {v['prior_rho_se']:.2f}"
                      if "prior_rho" in v else "-")  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {r['standard']['held_loo_rms_arcsec']:.2f}"
                         f" | {model} ({v['n_harmonics']} harmonics) |"
                         f" {v['held_loo_rms_arcsec']:.2f} | {rho} |"
                         f" {cell(v, 'scaled_loo_rms_arcsec')} |"
                         f" {cell(v, 'dropped_loo_rms_arcsec')} | {scaled} |"
                         f" {cell(v, 'prior_loo_rms_arcsec')} |")  # fmt: skip
    return "\n".join([*carried_markdown(rows), *lines]) + "\n"


def _default(row: dict, method: str):
    """``method``'s LOO on the second night, refreshed as ``fit --from`` does by default
    (``auto`` without harmonics: the standard terms)."""
    v = row.get(method)
    if v is None:
        return None
    if method in ("smooth", "auto"):
        return v.get("default_scaled_loo_rms_arcsec", row["standard"]["default_loo_rms_arcsec"])
    return v["default_loo_rms_arcsec"]


def carried_markdown(rows: list[dict]) -> list[str]:
    """The methods carried side by side, why TPOINT's ``.mod`` carries, and its terms."""

    def f(x):
        return "-" if x is None else f"{x:.2f}"

    methods = ("standard", "smooth", "auto", "fdr", "tpoint_fauto_mod")
    chosen = ("standard", "smooth", "auto", "fdr")
    lines = ["Every method fitted on the first night and carried to the next with `fit --from`'s"
             " default refresh (exact leave-one-star-out RMS on the second night, arcsec; a term"
             " list under its full covariance, a `.mod` under its sigmas, a sky model scaled by"
             " rho), beside the second night's own standard terms (`night alone`, least squares"
             " on its stars) and each method's nested LOO on the first night"
             " (`sky_model_table.md`):", "",
             "| from -> to | night alone | " + " | ".join(methods)
             + " | first night's nested LOO: " + " / ".join(chosen) + " |",
             "|---|" + "---:|" * (len(methods) + 2)]  # fmt: skip
    for r in rows:
        nested = " / ".join(f(r["first_night_nested_loo_rms_arcsec"][m]) for m in chosen)
        lines.append(
            f"| {r['from']} -> {r['to']} | {f(r['night_alone_loo_rms_arcsec'])} | "
            + " | ".join(f(_default(r, m)) for m in methods)
            + f" | {nested} |"
        )
    lines += ["", "Why the `.mod` carries: the prior's strength. A `.mod` file carries sigmas, no"
              " correlations, so `fit --from FILE.mod` constrains each term by its marginal"
              " standard error alone. The same term list refitted on the first night here and"
              " carried with that fit's full covariance (`refit, full`) or its diagonal"
              " (`refit, diagonal`), the standard terms and `fdr` likewise, and with the full"
              " covariance scaled by `k`, the drift the second night's own stars measure"
              " (marginal likelihood, IA and IE flat, `k` and the noise re-estimated in every"
              " fold; exact LOO RMS, arcsec):", "",
              "| from -> to | night alone | .mod (fit --from) | .mod refit, full | .mod refit,"
              " diagonal | standard, full | standard, diagonal | standard, drift (k) | fdr,"
              " full | fdr, diagonal | fdr, drift (k) |",
              "|---|" + "---:|" * 10]  # fmt: skip
    for r in rows:
        mod, std, fdr = r.get("tpoint_fauto_mod", {}), r["standard"], r["fdr"]
        cells = [f(r["night_alone_loo_rms_arcsec"]), f(mod.get("default_loo_rms_arcsec")),
                 f(mod.get("refit_full_loo_rms_arcsec")),
                 f(mod.get("refit_diagonal_loo_rms_arcsec"))]  # fmt: skip
        for v in (std, fdr):
            cells += [f(v["default_loo_rms_arcsec"]), f(v["diagonal_loo_rms_arcsec"]),
                      f"{v['drift_loo_rms_arcsec']:.2f} ({v['drift_k']:.0f})"]  # fmt: skip
        lines.append(f"| {r['from']} -> {r['to']} | " + " | ".join(cells) + " |")
    for r in rows:
        mod = r.get("tpoint_fauto_mod", {})
        if not mod.get("n_harmonics"):
            continue
        fdr = set(r["fdr"]["terms"])
        lines += ["", f"The terms of TPOINT's `.mod` of {r['from']}: its value ± sigma (as"
                  f" `fit --from` reads it), the same terms (and IE) refitted by least squares"
                  f" on {r['to']}, and whether `fdr` chose the term on {r['from']}:", "",
                  "| term | harmonic | .mod | refitted on the second night | in fdr's"
                  " selection |", "|---|---|---:|---:|---|"]  # fmt: skip
        for name, v in mod["terms"].items():
            lines.append(f"| {name} | {'yes' if v['harmonic'] else 'no'} |"
                         f" {v['value']:.2f} ± {v['se']:.2f} |"
                         f" {v['second_night']:.2f} ± {v['second_night_se']:.2f} |"
                         f" {'yes' if name in fdr else 'no'} |")  # fmt: skip
    sizes = list(rows[0]["few_stars"])
    labels = [("night_alone", "night alone")]
    for m in ("standard", "fdr", "tpoint_fauto_mod"):
        labels += [(f"{m}_{h}", f"{m}, {h.replace('_', ' ')}")
                   for h in ("default", "diagonal", "drift", "drift_noise")]  # fmt: skip
    labels.insert(5, ("auto", "auto, default"))
    lines += ["", "Refreshed on a few stars of the second night (random sets of "
              + " and ".join(sizes) + " stars, 40 each, the same for every model), predicting"
              " its other stars (on-sky RMS, arcsec): the night's own standard terms fitted on"
              " those stars, and each model carried with `fit --from`'s default refresh, with its"
              " covariance's diagonal, and scaled by the drift `k` those stars measure"
              " (`drift`: `k` and the noise `s`, `fit --from --refit-prior drift`; `drift"
              " noise`: `k` alone, the stars at the model's noise):", "",
              "| from -> to | stars | " + " | ".join(t for _, t in labels) + " |",
              "|---|---:|" + "---:|" * len(labels)]  # fmt: skip
    for r in rows:
        for size in sizes:
            v = r["few_stars"][size]
            lines.append(f"| {r['from']} -> {r['to']} | {size} | "
                         + " | ".join(f(v.get(k)) for k, _ in labels) + " |")  # fmt: skip
    lines += ["", "The carried harmonics' persistence by group (IA and IE refitted beside one rho"
              " per group, the other terms held; least squares, ± SE; the group's field RMS at"
              " the second night's stars, arcsec): harmonics of elevation only, and those with"
              " an azimuth multiple:", "",
              "| from -> to | model | elevation only: n, field, rho | with azimuth: n, field,"
              " rho |", "|---|---|---:|---:|"]  # fmt: skip
    for r in rows:
        for model in ("smooth", "auto", "fdr", "tpoint_fauto_mod"):
            groups = r.get(model, {}).get("groups")
            if not groups:
                continue
            cells = [f"{g['n']}, {g['field_rms_arcsec']:.2f}, {g['rho']:.2f} ± {g['rho_se']:.2f}"
                     if g else "-" for g in (groups.get("elevation_only"),
                                            groups.get("with_azimuth"))]  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {model} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulate", action="store_true", help="the simulated pairs only"
                        " (sky_model_carry_simulation.json)")  # fmt: skip
    parser.add_argument("--drift", action="store_true", help="the drift refresh's simulated"
                        " pairs only (sky_model_drift_simulation.json)")  # fmt: skip
    parser.add_argument("--integrated", action="store_true", help="the refreshes side by side"
                        " and the integrated refresh's simulated pairs only"
                        " (sky_model_integrated.json)")  # fmt: skip
    parser.add_argument("--markdown", action="store_true", help="the .md again from the saved"
                        " sky_model_carry_table.json")  # fmt: skip
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    if args.simulate:
        rows = simulate(pairs=40)
        (RESULTS / "sky_model_carry_simulation.json").write_text(json.dumps(rows, indent=1) + "\n")
        return
    if args.drift:
        rows = drift_simulation()
        (RESULTS / "sky_model_drift_simulation.json").write_text(json.dumps(rows, indent=1) + "\n")
        print("\n".join(drift_markdown(rows)))
        return
    if args.integrated:
        found = {"pairs": integrated_table(), "simulated": integrated_simulation(),
                 "mixture": mixture_table(), "persistence_prior": integrated_prior(),
                 "scale_diagnosis": scale_diagnosis()}  # fmt: skip
        (RESULTS / "sky_model_integrated.json").write_text(json.dumps(found, indent=1) + "\n")
    if args.markdown or args.integrated:
        table = json.loads((RESULTS / "sky_model_carry_table.json").read_text())
    else:
        table = carry_table()
        (RESULTS / "sky_model_carry_table.json").write_text(json.dumps(table, indent=1) + "\n")
    text = markdown(table)
    integrated = RESULTS / "sky_model_integrated.json"
    if integrated.is_file():  # the refreshes side by side (--integrated): first, the default's
        found = json.loads(integrated.read_text())
        text = (
            "\n".join(
                [
                    *integrated_markdown(found["pairs"]),
                    *mixture_markdown(found.get("mixture")),
                    *integrated_prior_markdown(found.get("persistence_prior")),
                    *scale_diagnosis_markdown(found.get("scale_diagnosis")),
                    *integrated_simulation_markdown(found["simulated"]),
                ]
            )
            + "\n"
            + text
        )
    simulated = RESULTS / "sky_model_drift_simulation.json"
    if simulated.is_file():  # the drift refresh's simulated pairs (--drift)
        text += "\n".join(drift_markdown(json.loads(simulated.read_text())))
    (RESULTS / "sky_model_carry_table.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
