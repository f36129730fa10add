"""How much weight ``--terms auto`` should give the sky model: rules compared on every real run.

``--terms auto`` predicts ``(1 - w)`` times the standard terms plus ``w`` times the
regularised sky model (:func:`isp_jax.selection.choice.fit_auto`). Its prediction is linear
in ``w`` (the standard terms refitted given ``w`` times the harmonics are ``(1 - w)`` times
their fit on the stars the sky model kept plus ``w`` times the sky model's), so one pass
over the folds (each star left out, then 10 blocks in observation order) that keeps, per
fold, REML's likelihood ratio ``T`` of the training stars, the standard terms' prediction
(on all the training stars and on those the sky model kept), the sky model's prediction
and the leave-one-out residuals of both on the training stars, scores every rule at once:

- ``ramp``: the previous stop's rule, the Akaike weight ``1 / (1 + exp(3 - T / 2))``
  times ``(T - 2) / 3`` clipped to [0, 1] (2 and 5 from four run designs' simulated null);
- ``test``: the Akaike weight times ``(T - T90) / (T95 - T90)`` clipped, ``T90``, ``T95``
  the 90 % and 95 % points of ``T``'s null distribution simulated on the run's own design:
  the sky model gets no weight unless REML's test rejects "no harmonics" at 10 %, its full
  Akaike weight from 5 %; ``test_strict``: the same from 5 % to 1 %;
- ``gate``: ``(T - T90) / (T95 - T90)`` clipped, without the Akaike weight: the sky model
  as REML tuned it where the test rejects at 5 %, the standard terms where it does not
  reject at 10 % (the previous stop's ``--terms auto``);
- ``interval``: ``(T - T_lo) / (T_hi - T_lo)`` clipped, ``[T_lo, T_hi]`` the 95 % Monte
  Carlo interval of the null's 90 % point from its draws (order statistics): the test at
  10 %, ramped across the simulation's own uncertainty of its critical value
  (``--terms auto``'s rule, :func:`isp_jax.selection.choice.weight_of`);
- ``stack``: stacking (Breiman 1996, *Machine Learning* 24, 49): the ``w`` of least
  leave-one-out error of the mixture on the training stars (both models' exact LOO
  residuals at their fitted hyperparameters), clipped to [0, 1];
- ``test_stack``: ``stack`` times the ``test`` rule's ramp.

Writes ``experiments/results/sky_model_weight_rule.json`` and ``.md``.

``--simulate``: the chosen rule's false alarms and power on simulated runs (:func:`simulate`).

Usage::

    python experiments/sky_model_weight_rule.py [--runs NAME ...] [--draws 1000]
    python experiments/sky_model_weight_rule.py --simulate
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
RULES = ("standard", "ramp", "test", "test_strict", "gate", "interval", "stack", "smooth")


def _loo_residuals(matrix: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Each star's exact leave-one-out residual ``(n, 2)`` of least squares (2x2 hat blocks)."""
    q = np.linalg.qr(matrix)[0]
    e = target - q @ (q.T @ target)
    n = target.size // 2
    qa, qe = q[:n], q[n:]
    a11, a22, a12 = 1 - np.sum(qa * qa, 1), 1 - np.sum(qe * qe, 1), -np.sum(qa * qe, 1)
    det = a11 * a22 - a12**2
    return np.stack([(a22 * e[:n] - a12 * e[n:]) / det, (-a12 * e[:n] + a11 * e[n:]) / det], 1)


def null_quantiles(data, draws: int) -> dict:
    """The 75, 90, 95 and 99 % points of REML's likelihood ratio without harmonics,
    simulated on the design of all the run's stars (the ratio depends on neither sigma nor
    the terms), and the Monte Carlo interval of the 90 % point (``T_lo``, ``T_hi``:
    :func:`isp_jax.selection.choice.critical_interval`)."""
    from isp_jax.selection import choice, sky_model

    null = sky_model.null_ratios(choice.decomposition(data, np.arange(data.n_stars)), draws)
    lo, hi = choice.critical_interval(null)
    return {f"T{round(100 * q)}": float(np.quantile(null, q)) for q in (0.75, 0.9, 0.95, 0.99)
            } | {"T_lo": lo, "T_hi": hi}  # fmt: skip


def fold_parts(data, train, test) -> dict:
    """What every rule needs of one fold (module docstring)."""
    from isp_jax.selection import choice

    found = choice.decomposition(data, train)
    ratio = found.likelihood_ratio()
    predict, info = choice.fit_smooth(data, train, decomposition=found)
    kept = np.asarray(train, int)[info["kept"]]

    def standard(stars):
        x = data.matrix(data.standard, stars)
        return data.matrix(data.standard, test) @ np.linalg.lstsq(
            x, data.y[data.rows(stars)], rcond=None)[0]  # fmt: skip

    e_standard = _loo_residuals(data.matrix(data.standard, kept), data.y[data.rows(kept)])
    e_smooth = info["fit"].loo
    d = e_standard - e_smooth
    stack = float(np.clip(np.sum(e_standard * d) / max(np.sum(d * d), 1e-300), 0.0, 1.0))
    return {"ratio": ratio, "standard_all": standard(train), "standard_kept": standard(kept),
            "smooth": predict(test), "y": data.y[data.rows(test)], "stack": stack}  # fmt: skip


def weights(parts: dict, quantiles: dict) -> dict:
    """Each rule's weight of the sky model in one fold (module docstring)."""
    t = parts["ratio"]
    akaike = 1.0 / (1.0 + np.exp(3.0 - t / 2.0))  # 3: tau and the two decays

    def ramp(lo, hi):
        return float(np.clip((t - quantiles[lo]) / (quantiles[hi] - quantiles[lo]), 0.0, 1.0))

    old = akaike * float(np.clip((t - 2.0) / 3.0, 0.0, 1.0))  # the previous stop's rule
    return {"standard": 0.0, "ramp": old, "test": akaike * ramp("T90", "T95"),
            "test_strict": akaike * ramp("T95", "T99"), "gate": ramp("T90", "T95"),
            "interval": ramp("T_lo", "T_hi"),
            "stack": parts["stack"],
            "smooth": 1.0}  # fmt: skip


def squared_errors(parts: dict, w: float) -> np.ndarray:
    if w == 0.0:
        p = np.asarray(parts["standard_all"])
    else:
        p = (1 - w) * np.asarray(parts["standard_kept"]) + w * np.asarray(parts["smooth"])
    e = np.asarray(parts["y"]) - p
    m = e.size // 2
    return e[:m] ** 2 + e[m:] ** 2


def score_run(name: str, draws: int) -> dict:
    """Each fold's parts (:func:`fold_parts`) of one run, and its null quantiles."""
    import sky_model_table as table

    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import choice

    data = choice.run_data(table._run(name))
    n = data.n_stars
    out = {"run": name, "n_stars": n, "draws": draws}
    with single_blas_thread():
        out["null"] = null_quantiles(data, draws)
        edges = np.linspace(0, n, min(10, n) + 1).round().astype(int)
        blocks = [np.arange(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
        folds = {"nested_loo": [(np.delete(np.arange(n), i), np.array([i])) for i in range(n)],
                 "leave_block_out": [(np.setdiff1d(np.arange(n), b), b) for b in blocks],
                 "all_stars": [(np.arange(n), np.arange(n))]}  # fmt: skip
        for score, pairs in folds.items():
            out[score] = [{k: v.tolist() if isinstance(v, np.ndarray) else v
                           for k, v in fold_parts(data, train, test).items()}
                          for train, test in pairs]  # fmt: skip
    return out


def evaluate(row: dict) -> dict:
    """Each rule's nested LOO and leave-block-out RMS, the nested LOO's errors, and its
    weight on all the stars."""
    out = {"run": row["run"], "n_stars": row["n_stars"], "null": row["null"],
           "ratio_all_stars": row["all_stars"][0]["ratio"]}  # fmt: skip
    for rule in RULES:
        result = {}
        for score in ("nested_loo", "leave_block_out"):
            errors = np.concatenate([squared_errors(p, weights(p, row["null"])[rule])
                                     for p in row[score]])  # fmt: skip
            result[f"{score}_rms_arcsec"] = float(np.sqrt(errors.mean()))
            if score == "nested_loo":
                result["errors_arcsec2"] = errors
        result["weight_all_stars"] = weights(row["all_stars"][0], row["null"])[rule]
        out[rule] = result
    return out


def markdown(rows: list[dict]) -> str:
    from isp_jax.selection.selection import paired_comparison

    runs = json.loads((RESULTS / "sky_model_table.json").read_text())["runs"]
    best = {r["run"]: min(v["nested_loo_rms_arcsec"] for v in r["methods"].values())
            for r in runs}  # fmt: skip
    lines = ["Nested leave-one-out RMS (leave-block-out), arcsec; `/best`: against the best"
             " method of `sky_model_table.md`; `p`: the paired one-sided test of the rule"
             " being worse than the standard terms' nested LOO:", "",
             "| run (stars) | T all stars (T90 [T_lo, T_hi], T95, T99) | "
             + " | ".join(RULES) + " |",
             "|---|---|" + "---:|" * len(RULES)]  # fmt: skip
    for r in map(evaluate, rows):
        cells = []
        for rule in RULES:
            v = r[rule]
            text = f"{v['nested_loo_rms_arcsec']:.3f} ({v['leave_block_out_rms_arcsec']:.2f})"
            if rule != "standard":
                paired = paired_comparison(v["errors_arcsec2"], r["standard"]["errors_arcsec2"])
                ratio = v["nested_loo_rms_arcsec"] / best[r["run"]]
                text += f" {ratio:.3f}/best, p {paired['paired_p_value']:.2f}"
                text += f", w {v['weight_all_stars']:.2f}"
            cells.append(text)
        q = r["null"]
        lines.append(f"| {r['run']} ({r['n_stars']}) | {r['ratio_all_stars']:.2f}"
                     f" ({q['T90']:.2f} [{q['T_lo']:.2f}, {q['T_hi']:.2f}], {q['T95']:.2f},"
                     f" {q['T99']:.2f}) | "
                     + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines) + "\n"


def _simulated_run(rng, n, extra, noise):
    """``n`` stars on the sky above 20 deg: standard terms, ``extra`` terms, Gaussian noise."""
    from isp_jax.io.tpoint_file import PointingRun
    from isp_jax.models.tpoint.terms import corrections
    from isp_jax.units import ARCSEC

    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(np.radians(20), np.radians(80), n)
    terms = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0, **extra}
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, noise, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, noise, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


def simulate(runs: int = 200, seed: int = 5) -> list[dict]:
    """``--terms auto``'s weight on simulated runs without harmonics (false alarms: weight
    above 0, weight 1) and with them (power), harmonics up to multiple 2, 1" noise."""
    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import choice

    rng = np.random.default_rng(seed)
    rows = []
    cases = [(n, a) for n in (20, 40) for a in (0.0, 1.0, 2.0)]
    with single_blas_thread():
        for n, amplitude in cases:
            weights = []
            for _ in range(runs):
                extra = {"HASA2": amplitude, "HECE2": -amplitude} if amplitude else {}
                data = choice.run_data(_simulated_run(rng, n, extra, 1.0), order=2)
                weights.append(choice.smooth_weight(data, np.arange(n))[0])
            w = np.array(weights)
            rows.append({"n_stars": n, "harmonic_arcsec": amplitude, "runs": runs,
                         "weight_above_0": float(np.mean(w > 0)),
                         "weight_1": float(np.mean(w == 1))})  # fmt: skip
            print(rows[-1], flush=True)
    return rows


def main() -> None:
    import sky_model_table as table

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="*", default=[*table.RUNS, *table.VARIANTS])
    parser.add_argument("--draws", type=int, default=1000)
    parser.add_argument("--partial", type=Path, default=Path("sky_model_weight_partial"))
    parser.add_argument("--simulate", action="store_true", help="the false-alarm and power"
                        " simulation only (sky_model_weight_rule_simulation.json)")  # fmt: skip
    args = parser.parse_args()
    if args.simulate:
        rows = simulate()
        RESULTS.mkdir(exist_ok=True)
        path = RESULTS / "sky_model_weight_rule_simulation.json"
        path.write_text(json.dumps(rows, indent=1) + "\n")
        return
    args.partial.mkdir(parents=True, exist_ok=True)
    for name in args.runs:
        path = args.partial / f"{name}.json"
        if not path.is_file():
            path.write_text(json.dumps(score_run(name, args.draws)) + "\n")
    paths = [args.partial / f"{n}.json" for n in [*table.RUNS, *table.VARIANTS]]
    rows = [json.loads(p.read_text()) for p in paths if p.is_file()]
    RESULTS.mkdir(exist_ok=True)
    summary = [evaluate(r) for r in rows]
    for r in summary:
        for rule in RULES:
            r[rule].pop("errors_arcsec2")
    (RESULTS / "sky_model_weight_rule.json").write_text(json.dumps(summary, indent=1) + "\n")
    (RESULTS / "sky_model_weight_rule.md").write_text(markdown(rows))
    print(markdown(rows))


if __name__ == "__main__":
    main()
