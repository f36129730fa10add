"""Do a night's harmonics persist to the next night? The sky model carried, diagnosed.

For each pair of consecutive nights of a telescope (``sky_model_table.NEXT_NIGHT``), the
regularised sky model and ``--terms auto`` fitted on the first night are carried to the
second, beside the standard terms (and TPOINT's own ``.mod`` where tests/data has one),
each refreshed there with IA and IE refitted and the rest held (exact leave-one-out RMS
on the second night, arcsec on the sky). The diagnosis: the carried harmonics' field
``h = Z c`` (what they add at the second night's stars) gets one more free coefficient,
its **persistence** ``rho``, fitted with IA and IE (least squares: ``rho = 1`` the
harmonics persist as fitted, 0 they are gone); the table gives ``rho``, that refresh's
LOO, and the LOO with the harmonics dropped (the sky model's standard terms only). And
the refresh ``fit --from MODEL --refit-harmonics scale`` does
(:func:`isp_jax.selection.persistence.harmonic_persistence`: ``rho`` under its prior
``N(1, 1)``), its exact leave-one-star-out RMS by refitting without each star (the
stars' noise and ``rho`` refitted in every fold). Both again for the refresh ``fit --from``
does by default with ``model.json``'s covariance (the standard terms' given the held
harmonics, under it as a Gaussian prior, the stars weighted by the model's noise):
harmonics held, and scaled by ``rho`` (refitted in every fold as above, with the standard
terms at the model's values).

Writes ``experiments/results/sky_model_carry_table.json`` and ``.md``.

Usage::

    python experiments/sky_model_carry_table.py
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


def scaled_refresh(terms: dict, night) -> dict:
    """``--refit-harmonics scale`` on ``night``, the rest held: ``rho`` ± SE under its
    prior and the leave-one-star-out RMS, ``rho`` refitted in every fold."""
    from isp_jax.selection import persistence

    found = persistence.harmonic_persistence(night, terms, ["IA", "IE"])
    matrix, target, _ = persistence.persistence_system(night, terms, ["IA", "IE"])
    errors = []
    for keep in _folds(target.size // 2):
        rho = persistence.persistence_fit(matrix, target, 2, mask=keep)["rho"]
        errors.append(_fold(matrix[:, :2], target - (rho - 1) * matrix[:, -1], keep))
    return {"prior_rho": found["rho"], "prior_rho_se": found["rho_se"],
            "prior_loo_rms_arcsec": float(np.sqrt(np.mean(errors)))}  # fmt: skip


def prior_refresh(model: dict, night) -> dict:
    """``fit --from``'s default refresh (module docstring) on ``night``: ``rho`` ± SE
    fitted with the constrained terms, and the leave-one-star-out RMS with the carried
    harmonics held and scaled by ``rho`` (refitted in every fold)."""
    from isp_jax.selection import persistence

    terms, sigma = model["terms"], float(model["sigma"])
    names, cov = model["covariance_given_harmonics"]
    constrained = [n for n in names if n not in ("IA", "IE")]
    index = [names.index(n) for n in constrained]
    cov = np.asarray(cov)[np.ix_(index, index)]
    precision = np.linalg.inv(cov)
    precision = (precision + precision.T) / 2  # symmetric to rounding
    mean = [terms[n] for n in constrained]
    found = persistence.harmonic_persistence(night, terms, ["IA", "IE"], constrained=constrained,
                                             covariance=cov, sigma_arcsec=sigma)  # fmt: skip
    matrix, target, _ = persistence.persistence_system(night, terms, ["IA", "IE"], constrained)
    unshifted = target + matrix[:, 2:-1] @ mean  # _fold takes the prior's mean off itself
    columns, field = matrix[:, :-1], matrix[:, -1]
    held, scaled = [], []
    for keep in _folds(target.size // 2):
        fold = persistence.persistence_fit(matrix, target, 2, covariance=cov,
                                           sigma_arcsec=sigma, mask=keep)  # fmt: skip
        held.append(_fold(columns, unshifted, keep, mean, precision, sigma))
        scaled.append(_fold(columns, unshifted - (fold["rho"] - 1) * field, keep, mean,
                            precision, sigma))  # fmt: skip
    return {"default_rho": found["rho"], "default_rho_se": found["rho_se"],
            "default_held_loo_rms_arcsec": float(np.sqrt(np.mean(held))),
            "default_scaled_loo_rms_arcsec": float(np.sqrt(np.mean(scaled)))}  # fmt: skip


def carry_table() -> list[dict]:
    import sky_model_table as table

    from isp_jax.io.modfile import read_mod
    from isp_jax.runtime.blas_threads import single_blas_thread

    rows = []
    with single_blas_thread():
        for first, second in table.NEXT_NIGHT:
            night = table._run(second)
            row = {"from": first, "to": second}
            for method in ("standard", "smooth", "auto"):
                model = table._carried(first, method)
                terms = model["terms"]
                row[method] = {"held_loo_rms_arcsec": table._refreshed_loo(terms, night),
                               "n_harmonics": sum(map(_harmonic, terms))}  # fmt: skip
                if row[method]["n_harmonics"]:
                    row[method] |= persistence(terms, night) | scaled_refresh(terms, night)
                    row[method] |= prior_refresh(model, night)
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
    return rows


def markdown(rows: list[dict]) -> str:
    def cell(v, key):
        return f"{v[key]:.2f}" if key in v else "-"

    lines = ["Carried to the next night, IA and IE refreshed there, the rest held (exact LOO,"
             " arcsec); `rho`: the carried harmonics' scale refitted with IA and IE (± its"
             " SE); `scaled`: that refresh's LOO; `dropped`: the harmonics left out; `prior rho`"
             " and `--refit-harmonics scale`: rho under its prior N(1, 1) and that refresh's"
             " LOO (every fold refitted); `default`: the refresh `fit --from` does by default"
             " (the model's standard terms under their covariance as a prior), rho fitted"
             " with them, and its LOO with the harmonics held and scaled by rho:", "",
             "| from -> to | standard | model | held | rho | scaled | dropped | prior rho |"
             " --refit-harmonics scale | default rho | default held | default scaled |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        for model in ("smooth", "auto", "tpoint_fauto_mod"):
            if model not in r:
                continue
            v = r[model]
            rho = f"{v['rho']:.2f} ± {v['rho_se']:.2f}" if "rho" in v else "-"
            prior = f"{v['prior_rho']:.2f} ± {v['prior_rho_se']:.2f}" if "rho" in v else "-"
            default = (f"{v['default_rho']:.2f} ± {v['default_rho_se']:.2f}"
                       if "default_rho" in v else "-")  # fmt: skip
            lines.append(f"| {r['from']} -> {r['to']} | {r['standard']['held_loo_rms_arcsec']:.2f}"
                         f" | {model} ({v['n_harmonics']} harmonics) |"
                         f" {v['held_loo_rms_arcsec']:.2f} | {rho} |"
                         f" {cell(v, 'scaled_loo_rms_arcsec')} |"
                         f" {cell(v, 'dropped_loo_rms_arcsec')} | {prior} |"
                         f" {cell(v, 'prior_loo_rms_arcsec')} |"
                         f" {default} | {cell(v, 'default_held_loo_rms_arcsec')} |"
                         f" {cell(v, 'default_scaled_loo_rms_arcsec')} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    rows = carry_table()
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sky_model_carry_table.json").write_text(json.dumps(rows, indent=1) + "\n")
    (RESULTS / "sky_model_carry_table.md").write_text(markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
