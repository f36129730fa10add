"""The whole hierarchical pipeline on simulated nights with start-of-night offsets: do its
held-out bands hold 68 % and 95 % when the nights come from the model's own generative
process at a known population (issue 29)?

The population is the one the hierarchical model with start offsets learns from all of a
telescope's real nights (posterior medians of ``mu``, ``tau`` and the shared noise,
:func:`isp_jax.selection.hierarchical.sample_nights` with ``start_stars`` 5 and the fixed
spread priors, the wider). Each set of
nights keeps the real nights' sky positions; night n's terms are ``mu + tau z``, its first 5
stars carry offsets of the index terms drawn from their population, its noise is the
population's (``--noise per-night``: learned and simulated per night, ``log s_n ~ N(lambda,
omega^2)``, and predicted with per-night noise; ``experiments/results/
forecast_simulation_per_night.json``). Each night of a set is held out in turn and predicted by
:func:`isp_jax.selection.hierarchical.predict_night` exactly as
``experiments/forecast_coverage.py`` predicts the real nights (chain lengthened until it
converges); the coverage is averaged over every held-out night of every set, with its
standard error from the nights' spread (a night's residuals share its terms' error, so the
night, not the residual, is the independent unit).

Each spread prior of :func:`isp_jax.selection.hierarchical.sample_nights` (``fixed``, the
default, and ``nights``, scaled by the nights' own fits) predicts the same simulated nights.
With ``--population student`` the population is learned, the nights drawn (one scale ``w ~
Gamma(nu/2, nu/2)`` per night: a whole night's terms ``mu + tau z / sqrt(w)``) and predicted
with the Student-t population (``experiments/results/forecast_simulation_student.json``).

    python experiments/forecast_simulation.py [--telescope MMT] [--spread-prior fixed]
                                              [--sets 8] [--population student]
                                              [--noise per-night] [--json OUT]

``--choice`` checks ``noise="auto"``'s rule instead
(:func:`isp_jax.selection.hierarchical.choose_noise`, no chain): on sets of nights
simulated from each telescope's committed populations, shared noise
(``forecast_simulation.json``) and per-night noise (``forecast_simulation_per_night.json``),
each night held out in turn and the noise chosen on the other nights (with their
start-of-night offsets, as :func:`isp_jax.selection.hierarchical.predict_night` sees
them); how often per-night noise is chosen (``experiments/results/
forecast_noise_choice.json``).

    python experiments/forecast_simulation.py --choice [--sets 6]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
RESULT = ROOT / "experiments" / "results" / "forecast_simulation.json"
CHOICE = ROOT / "experiments" / "results" / "forecast_noise_choice.json"
#: the committed populations simulated by --choice, per noise kind
POPULATIONS = {"shared": RESULT,
               "per-night": RESULT.with_name("forecast_simulation_per_night.json")}  # fmt: skip
TELESCOPES = {"MMT": "mmt_raw_*.dat", "AuxTel": "auxtel_*.dat"}
REFRESH = 5


def simulated_run(base, y: np.ndarray):
    """``base`` with its fitted stars' offsets replaced by ``y`` (``dA cos E`` then ``dE``,
    arcsec)."""
    from isp_jax.units import ARCSEC

    used = ~np.asarray(base.masked, bool)
    n = int(used.sum())
    raw_az, raw_el = base.obs_az.copy(), base.obs_el.copy()
    raw_az[used] = base.obs_az[used] - y[:n] * ARCSEC / np.cos(base.obs_el[used])
    raw_el[used] = base.obs_el[used] - y[n:] * ARCSEC
    return dataclasses.replace(base, raw_az=raw_az, raw_el=raw_el)


def population(runs, seed: int = 0, steps: int = 4000, **options) -> dict:
    """The posterior medians of the hierarchical model with start offsets of ``runs``
    (``options``: :func:`isp_jax.selection.hierarchical.sample_nights`'s ``noise``,
    ``population`` and ``student_df``; per-night noise: the noise population's ``lambda``
    and ``omega``)."""
    from isp_jax.selection.hierarchical import sample_nights

    post = sample_nights(runs, seed=seed, steps=steps, start_stars=REFRESH, spread_prior="fixed",
                         **options)  # fmt: skip
    part = post.parts()
    df = post.student_df if post.population == "student" else None
    pop = {"terms": list(post.terms), "mu": np.median(part["mu"], 0).tolist(),
           "tau": np.median(part["tau"], 0).tolist(),
           "noise": float(np.median(part["s"][:, 0])), "student_df": df}  # fmt: skip
    if post.noise == "per-night":  # each night's noise a draw of the learned lognormal
        pop |= {"noise": None, "log_noise_mean": float(np.median(part["lam"])),
                "log_noise_sd": float(np.median(part["omega"]))}  # fmt: skip
    return pop


def simulate_set(runs, pop: dict, rng) -> list:
    """One set of nights on ``runs``' sky positions drawn from ``pop`` (module docstring)."""
    from isp_jax.selection.hierarchical import _with_start_offsets
    from isp_jax.selection.selection import design

    terms = [t for t in pop["terms"] if not t.startswith("start_")]
    columns = [terms.index(t[len("start_") :]) for t in pop["terms"] if t.startswith("start_")]
    mu, tau = np.asarray(pop["mu"]), np.asarray(pop["tau"])
    df = pop.get("student_df")
    out = []
    for run in runs:
        x, _ = design(run, terms)
        x = _with_start_offsets(x, columns, REFRESH)
        # a Student-t population: the whole night's terms at one scale w ~ Gamma(df/2, df/2)
        scale = 1.0 if df is None else 1.0 / np.sqrt(rng.gamma(0.5 * df, 2.0 / df))
        theta = mu + scale * tau * rng.normal(size=mu.size)
        noise = pop["noise"]
        if noise is None:  # per-night noise: log s ~ N(lambda, omega^2)
            noise = np.exp(pop["log_noise_mean"] + pop["log_noise_sd"] * rng.normal())
        y = x @ theta + noise * rng.normal(size=x.shape[0])
        out.append(simulated_run(run, y))
    return out


def held_out(nights, seed: int = 0, **options) -> list[dict]:
    """Each night of ``nights`` held out in turn (refreshed on its first stars): coverage,
    RMS and whether the chain converged."""
    from isp_jax.selection.hierarchical import predict_night
    from isp_jax.selection.nights import HIERARCHICAL_MAX_STEPS, HIERARCHICAL_STEPS, _split

    options = {"steps": HIERARCHICAL_STEPS, "max_steps": HIERARCHICAL_MAX_STEPS} | options
    rows = []
    for j, night in enumerate(nights):
        others = [r for i, r in enumerate(nights) if i != j]
        post, got = predict_night(others, *_split(night, REFRESH), seed=seed, **options)
        rows.append({k: got[k] for k in ("inside_68", "inside_95", "rms_arcsec")}
                    | {"converged": bool(post.diagnostics.converged)})  # fmt: skip
    return rows


def coverage(rows: list[dict]) -> dict:
    """Mean coverage over held-out nights and its standard error (the nights' spread)."""
    out = {"n_nights": len(rows), "converged": int(sum(r["converged"] for r in rows))}
    for key in ("inside_68", "inside_95"):
        v = np.array([r[key] for r in rows])
        out[key] = {"mean": float(v.mean()), "se": float(v.std(ddof=1) / np.sqrt(v.size))}
    return out


def merge(path: Path, spread_prior: str, telescope: str, got: dict) -> dict:
    """``path``'s JSON with ``got`` as the result of ``telescope`` under ``spread_prior``
    (the other runs kept: each prior and telescope is one run of this script)."""
    result = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    result.setdefault("refresh_stars", REFRESH)
    result.setdefault("spread_priors", {}).setdefault(spread_prior, {})[telescope] = got
    path.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return result


def committed_population(noise: str, telescope: str) -> dict:
    """``telescope``'s population of the committed simulation with ``noise`` (any spread
    prior's: :func:`population` learns it with the fixed one)."""
    result = json.loads(POPULATIONS[noise].read_text(encoding="utf-8"))
    return next(got[telescope]["population"] for got in result["spread_priors"].values()
                if telescope in got)  # fmt: skip


def choice_rates(sets: int, telescopes=tuple(TELESCOPES)) -> dict:
    """``--choice`` (module docstring): per telescope and simulated noise, the held-out
    nights' choices and how often per-night noise was chosen."""
    from isp_jax.data import load_input
    from isp_jax.selection.hierarchical import (
        INDEX_SPREAD_SCALE,
        PHYSICAL_SPREAD_SCALE,
        _nights,
        choose_noise,
    )

    out = {"refresh_stars": REFRESH, "sets": sets, "telescopes": {}}
    for name in telescopes:
        runs = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob(TELESCOPES[name]))]
        got = {}
        for noise in POPULATIONS:
            pop = committed_population(noise, name)
            rng = np.random.default_rng(3)
            log_bf = []
            for _ in range(sets):
                nights = simulate_set(runs, pop, rng)
                for j in range(len(nights)):
                    others = [r for i, r in enumerate(nights) if i != j]
                    _, terms, wide, designs, _ = _nights(others, None, None, REFRESH)
                    scales = np.array([INDEX_SPREAD_SCALE if t in wide else
                                       PHYSICAL_SPREAD_SCALE for t in terms])  # fmt: skip
                    log_bf.append(choose_noise(designs, terms, scales, seed=j)["log_bayes_factor"])
            picks = int(np.sum(np.asarray(log_bf) > 0))
            got[noise] = {"choices": len(log_bf), "per_night_chosen": picks,
                          "rate_per_night": picks / len(log_bf),
                          "log_bayes_factor": log_bf}  # fmt: skip
            print(f"{name}, simulated {noise} noise: per-night chosen {picks} of {len(log_bf)}",
                  file=sys.stderr, flush=True)  # fmt: skip
        out["telescopes"][name] = got
    return out


def main(argv=None) -> int:
    from isp_jax.data import load_input

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--telescope", choices=tuple(TELESCOPES), action="append")
    parser.add_argument("--sets", type=int, default=8)
    parser.add_argument("--noise", default="shared", choices=("shared", "per-night"))
    parser.add_argument("--spread-prior", action="append", choices=("fixed", "nights"))
    parser.add_argument("--population", default="normal", choices=("normal", "student"),
                        help="the night-to-night population simulated and fitted")  # fmt: skip
    parser.add_argument("--student-df", type=float, default=4.0)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--choice", action="store_true",
                        help="check noise=auto's choice instead (module docstring)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.choice:
        got = choice_rates(args.sets, args.telescope or tuple(TELESCOPES))
        (args.json or CHOICE).write_text(json.dumps(got, indent=1) + "\n", encoding="utf-8")
        return 0
    args.json = args.json or RESULT
    model = {"population": args.population}
    if args.population == "student":
        model["student_df"] = args.student_df
    for prior in args.spread_prior or ("fixed", "nights"):
        for name in args.telescope or tuple(TELESCOPES):
            t0 = time.perf_counter()
            runs = [load_input(p, None, setup="altaz")
                    for p in sorted(DATA.glob(TELESCOPES[name]))]  # fmt: skip
            pop = population(runs, noise=args.noise, **model)
            rng = np.random.default_rng(1)  # the same nights for every prior: paired
            rows = []
            for k in range(args.sets):
                rows += held_out(simulate_set(runs, pop, rng), noise=args.noise,
                                 spread_prior=prior, **model)  # fmt: skip
                print(f"{name}, {prior} spread prior, set {k + 1}: {coverage(rows)}",
                      file=sys.stderr, flush=True)  # fmt: skip
            merge(args.json, prior, name, {"population": pop, "sets": args.sets,
                                           "noise": args.noise, "rows": rows, **coverage(rows),
                                           "wall_s": time.perf_counter() - t0})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
