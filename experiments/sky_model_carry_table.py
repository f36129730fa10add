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

Writes ``experiments/results/sky_model_carry_table.json`` and ``.md``; ``--simulate``
the simulated pairs of :func:`simulate` (``sky_model_carry_simulation.json``).

Usage::

    python experiments/sky_model_carry_table.py [--simulate]
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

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


def default_loo(model: dict, night, mean: float, width: float) -> float:
    """Leave-one-star-out RMS of ``fit --from``'s default refresh of ``model`` on ``night``
    with ``rho``'s prior ``N(mean, width²)``, ``rho`` refitted in every fold."""
    from isp_jax.selection import persistence

    matrix, target, cov, precision, prior_mean, sigma = _default_system(model, night)
    unshifted = target + matrix[:, 2:-1] @ prior_mean  # _fold takes the prior's mean off itself
    columns, field = matrix[:, :-1], matrix[:, -1]
    errors = []
    for keep in _folds(target.size // 2):
        fold = persistence.persistence_fit(matrix, target, 2, covariance=cov, sigma_arcsec=sigma,
                                           mean=mean, width=width, mask=keep)  # fmt: skip
        errors.append(_fold(columns, unshifted - (fold["rho"] - 1) * field, keep, prior_mean,
                            precision, sigma))  # fmt: skip
    return float(np.sqrt(np.mean(errors)))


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


def standard_default_loo(first: str, night) -> float:
    """The standard terms carried and refreshed as ``fit --from`` does by default."""
    import sky_model_table as table

    model = table._carried(first, "standard")
    return table._prior_refreshed_loo(model["terms"], model["covariance"], model["sigma"], night)


def carry_table() -> dict:
    import sky_model_table as table

    from isp_jax.io.modfile import read_mod
    from isp_jax.runtime.blas_threads import single_blas_thread

    rows, models = [], {}
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            row = {"from": first, "to": second}
            for method in ("standard", "smooth", "auto"):
                model = table._carried(first, method)
                terms = model["terms"]
                row[method] = {"held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                               "n_harmonics": sum(map(_harmonic, terms))}  # fmt: skip
                if method == "standard":
                    row[method]["default_loo_rms_arcsec"] = standard_default_loo(first, night)
                if row[method]["n_harmonics"]:
                    without = model.get("without_harmonics")
                    row[method] |= persistence(terms, night)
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
                    row["tpoint_fauto_mod"] |= found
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
        for model in ("smooth", "auto", "tpoint_fauto_mod"):
            if model not in r:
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
    return "\n".join(lines) + "\n"


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulate", action="store_true", help="the simulated pairs only"
                        " (sky_model_carry_simulation.json)")  # fmt: skip
    args = parser.parse_args()
    RESULTS.mkdir(exist_ok=True)
    if args.simulate:
        rows = simulate(pairs=40)
        (RESULTS / "sky_model_carry_simulation.json").write_text(json.dumps(rows, indent=1) + "\n")
        return
    table = carry_table()
    (RESULTS / "sky_model_carry_table.json").write_text(json.dumps(table, indent=1) + "\n")
    (RESULTS / "sky_model_carry_table.md").write_text(markdown(table))
    print(markdown(table))


if __name__ == "__main__":
    main()
