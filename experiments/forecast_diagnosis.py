"""Why the held-out bands miss: PIT values of the held-out stars under the hierarchical
predictive, per telescope and per night (issue 29's diagnosis).

Every night of each telescope is held out in turn as in ``experiments/forecast_coverage.py``
(refreshed on its first 5 stars, :func:`isp_jax.selection.hierarchical.predict_night`) and
its other stars' PIT values (the predictive mixture's CDF at the observed residual) are kept.
Per night it reports:

- the coverage of the 68 % and 95 % bands and a 10-bin histogram of the PIT values (too
  central: the predictive is too wide; U-shaped: too narrow);
- the same coverage under one Gaussian of the mixture's mean and variance (``gaussian``:
  whether the mixture's tails, from the uncertain spreads and noise, make the difference);
- where the predictive variance comes from, averaged over the stars: the noise ``s^2``,
  the terms' conditional uncertainty ``x^T V x``, the spread of the draws' means;
- a whole-night shift: per coordinate the mean of the normal scores ``Phi^-1(PIT)`` times
  ``sqrt(n)`` (about N(0, 1) if the night's residuals were independent; the night's terms'
  shared error makes them correlated, so this measures how much of the miss is one shift);
- the night's own noise: the RMS per coordinate of the held-out stars about the night's own
  least-squares fit of all its stars, beside the predicted noise;
- the night's own terms (fitted on the predicted stars) against the refreshed prediction of
  its terms: per term in standard deviations, and their Mahalanobis distance (about the
  number of terms when the prediction is right-sized);
- with the Student-t population, each night's scale ``w`` (the held-out night's last, from
  its refresh stars: a night whose terms jumped has a small ``w``).

Per telescope, the coverage's between-night standard error (the SD of the nights' values over
sqrt(N)) and the binomial one as if the residuals were independent.

With ``--calibrated``, instead, how the mean over the held-out nights is distributed when the
bands are exactly calibrated (:func:`calibrated_means`).

    python experiments/forecast_diagnosis.py [--noise shared|per-night]
                                             [--spread-prior fixed|nights]
                                             [--population normal|student] [--json OUT]
    python experiments/forecast_diagnosis.py --calibrated
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
RESULT = ROOT / "experiments" / "results" / "forecast_diagnosis.json"
TELESCOPES = {"MMT": "mmt_raw_*.dat", "AuxTel": "auxtel_*.dat"}
REFRESH = 5


def night_figures(post, head, tail, run) -> dict:
    """The diagnosis of one held-out night (module docstring)."""
    from scipy.special import ndtr, ndtri

    from isp_jax.selection import hierarchical as H
    from isp_jax.selection.selection import design

    xb, yb = H._later_stars(post, tail)
    part = post.parts()
    terms_z, mahalanobis = _terms_against_own_fit(post, tail)
    new = H.refreshed_night(post)
    noise = new["s"]
    mean, var = (np.asarray(a) for a in H._predictive_draws(
        new["mu"], new["tau"], new["s_refresh"], noise, new["gram"], new["xty"], xb))  # fmt: skip
    got = H._score(mean, var, yb)
    pit = got["pit"]
    m, total = mean.mean(0), var.mean(0) + mean.var(0)
    gauss = ndtr((yb - m) / np.sqrt(total))
    s2 = float(np.mean(noise**2))
    n = yb.size // 2
    z = ndtri(np.clip(pit, 1e-6, 1 - 1e-6))
    # the night's own fit of all its stars: its noise on the held-out ones
    x_all, y_all = design(run, post.base_terms)
    theta, *_ = np.linalg.lstsq(x_all, y_all, rcond=None)
    xt, yt = design(tail, post.base_terms)
    own = yt - xt @ theta
    dof = (y_all.size - x_all.shape[1]) / y_all.size
    return {
        "n_stars": int(n),
        "inside_68": got["inside_68"], "inside_95": got["inside_95"],
        "gaussian_68": float(np.mean(np.abs(gauss - 0.5) <= H.HALF_68)),
        "gaussian_95": float(np.mean(np.abs(gauss - 0.5) <= H.HALF_95)),
        "pit_histogram": np.histogram(pit, bins=10, range=(0, 1))[0].tolist(),
        "variance_arcsec2": {"noise": s2, "terms": float(np.mean(var.mean(0)) - s2),
                             "between_draws": float(np.mean(mean.var(0)))},  # fmt: skip
        "predictive_sd_arcsec": float(np.sqrt(np.mean(total))),
        "rms_per_coordinate_arcsec": float(np.sqrt(np.mean((yb - m) ** 2))),
        "shift_score": {"A": float(np.sqrt(n) * z[:n].mean()),
                        "E": float(np.sqrt(n) * z[n:].mean())},
        "normal_score_sd": float(z.std()),
        "noise_arcsec": {"predicted_median": float(np.median(noise)),
                         "predicted_ci68": np.quantile(noise, [0.16, 0.84]).tolist(),
                         "own_fit": float(np.sqrt(np.mean(own**2) / dof))},  # fmt: skip
        "terms_z": terms_z, "terms_mahalanobis": mahalanobis,
        "tau_median_arcsec": dict(zip(post.terms, np.median(part["tau"], 0).tolist(), strict=True)),
        "tau_log_sd": dict(zip(post.terms, np.std(np.log(part["tau"]), 0).tolist(), strict=True)),
        "converged": bool(post.diagnostics.converged), "steps": int(post.meta["steps"]),
        # Student-t population: each night's scale w (training nights, then the held-out one
        # from its refresh stars), median and 68 % interval; normal: all one
        "night_scale_w": {"median": np.median(part["w"], 0).tolist(),
                          "ci68": np.quantile(part["w"], [0.16, 0.84], axis=0).T.tolist()},
        "pit": pit.tolist(),
    }  # fmt: skip


def _terms_against_own_fit(post, tail) -> tuple[dict, float]:
    """The held-out night's own terms (least squares on the stars predicted) against the
    refreshed prediction of its terms (the mixture over draws: mean, covariance plus the
    spread of the draws' means), per term in standard deviations (the own fit's covariance
    added) and as one Mahalanobis distance (about the number of terms if the prediction is
    right-sized)."""
    from isp_jax.selection import hierarchical as H
    from isp_jax.selection.selection import design

    part = post.parts()
    mean, cov = H._night_terms_draws(part["mu"], post.night_spreads(), part["s"],
                                     post.stats["gram"], post.stats["xty"])  # fmt: skip
    mean, cov = np.asarray(mean)[:, -1], np.asarray(cov)[:, -1]
    p = len(post.base_terms)
    m = mean.mean(0)[:p]
    v = (cov.mean(0) + np.cov(mean, rowvar=False))[:p, :p]
    x, y = design(tail, post.base_terms)
    theta, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ theta
    own = float(r @ r / (y.size - p)) * np.linalg.inv(x.T @ x)
    d = theta - m
    total = v + own
    z = d / np.sqrt(np.diag(total))
    return dict(zip(post.base_terms, z.tolist(), strict=True)), float(d @ np.linalg.solve(total, d))


def _between(values) -> dict:
    v = np.asarray(values, float)
    return {"mean": float(v.mean()), "sd_nights": float(v.std(ddof=1)),
            "se_between_nights": float(v.std(ddof=1) / np.sqrt(v.size))}  # fmt: skip


def run_telescope(pattern: str, noise: str, spread_prior: str = "fixed",
                  population: str = "normal") -> dict:  # fmt: skip
    from isp_jax.data import load_input
    from isp_jax.selection.hierarchical import predict_night
    from isp_jax.selection.nights import HIERARCHICAL_MAX_STEPS, HIERARCHICAL_STEPS, _split

    paths = sorted(DATA.glob(pattern))
    runs = [load_input(p, None, setup="altaz") for p in paths]
    nights = {}
    for j, path in enumerate(paths):
        head, tail = _split(runs[j], REFRESH)
        others = [r for i, r in enumerate(runs) if i != j]
        post, _ = predict_night(others, head, tail, seed=0, steps=HIERARCHICAL_STEPS,
                                max_steps=HIERARCHICAL_MAX_STEPS, noise=noise,
                                spread_prior=spread_prior, population=population)  # fmt: skip
        nights[path.stem] = night_figures(post, head, tail, runs[j])
        print(f"  {path.stem}: {nights[path.stem]['inside_68']:.2f} "
              f"{nights[path.stem]['inside_95']:.2f}", file=sys.stderr, flush=True)  # fmt: skip
    pit = np.concatenate([np.asarray(v["pit"]) for v in nights.values()])
    n_res = pit.size
    summary = {}
    for key, half in (("inside_68", 0.34), ("inside_95", 0.475)):
        p = float(np.mean(np.abs(pit - 0.5) <= half))
        summary[key] = _between([v[key] for v in nights.values()]) | {
            "pooled_over_residuals": p,
            "se_binomial_independent": float(np.sqrt(p * (1 - p) / n_res))}  # fmt: skip
    summary["pit_histogram"] = np.histogram(pit, bins=10, range=(0, 1))[0].tolist()
    for key in ("gaussian_68", "gaussian_95"):
        summary[key] = float(np.mean([v[key] for v in nights.values()]))
    return {"nights": nights, "summary": summary}


def calibrated_means(reps: int = 2000, seed: int = 0) -> dict:
    """How the mean over a telescope's held-out nights is distributed when the bands are
    exactly calibrated: the nights simulated and refreshed at the population of
    ``experiments/results/forecast_coverage.json``'s calibrated spread, as its
    ``calibrated_spread`` does, ``reps`` sets; quantiles of the means and how often the
    95 % bands' mean reaches 98 % and 99 %, and per night the coverage's SD."""
    from isp_jax.data import load_input
    from isp_jax.selection.nights import band_fractions
    from isp_jax.selection.selection import design

    saved = json.loads((RESULT.parent / "forecast_coverage.json").read_text(encoding="utf-8"))
    out = {}
    for name, c in saved["calibrated_spread"].items():
        pop = c["population"]
        mu, tau = np.asarray(pop["mu"]), np.asarray(pop["tau"])
        runs = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob(TELESCOPES[name]))]
        rng = np.random.default_rng(seed)
        per = np.zeros((reps, len(runs), 2))
        for k in range(reps):
            for n, (run, s) in enumerate(zip(runs, pop["noise"], strict=True)):
                x, _ = design(run, pop["terms"])
                m = x.shape[0] // 2
                head = np.r_[np.arange(REFRESH), m + np.arange(REFRESH)]
                tail = np.setdiff1d(np.arange(2 * m), head)
                y = x @ (mu + tau * rng.normal(size=mu.size)) + s * rng.normal(size=2 * m)
                xa, xb = x[head], x[tail]
                cov = np.linalg.inv(np.diag(tau**-2.0) + xa.T @ xa / s**2)
                mean = cov @ (mu / tau**2 + xa.T @ y[head] / s**2)
                var = np.einsum("ij,jk,ik->i", xb, cov, xb) + s**2
                f = band_fractions(y[tail] - xb @ mean, var)
                per[k, n] = f["inside_68"], f["inside_95"]
        means = per.mean(axis=1)
        q = [0.05, 0.25, 0.5, 0.75, 0.95]
        out[name] = {"reps": reps, "quantiles": q,
                     "inside_68": np.quantile(means[:, 0], q).tolist(),
                     "inside_95": np.quantile(means[:, 1], q).tolist(),
                     "p_95_at_least_98": float(np.mean(means[:, 1] > 0.98)),
                     "p_95_at_least_99": float(np.mean(means[:, 1] >= 0.99)),
                     "per_night_sd": per.reshape(-1, 2).std(axis=0).tolist()}  # fmt: skip
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", default="shared", choices=("shared", "per-night"))
    parser.add_argument("--spread-prior", default="fixed", choices=("fixed", "nights"))
    parser.add_argument("--population", default="normal", choices=("normal", "student"))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument(
        "--calibrated",
        action="store_true",
        help="only the calibrated means (calibrated_means), no sampling",
    )
    args = parser.parse_args(argv)
    if args.calibrated:
        path = args.json or RESULT.with_name("forecast_diagnosis_calibrated.json")
        path.write_text(json.dumps(calibrated_means(), indent=1) + "\n", encoding="utf-8")
        return 0
    out = {"refresh_stars": REFRESH, "noise": args.noise, "spread_prior": args.spread_prior,
           "population": args.population, "telescopes": {}}  # fmt: skip
    for name, pattern in TELESCOPES.items():
        t0 = time.perf_counter()
        out["telescopes"][name] = run_telescope(pattern, args.noise, args.spread_prior,
                                                args.population)  # fmt: skip
        print(f"{name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    student = "_student" if args.population == "student" else ""
    path = args.json or RESULT.with_name(
        f"forecast_diagnosis_{args.noise}_{args.spread_prior}_prior{student}.json"
    )
    path.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
