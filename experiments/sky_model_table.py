"""The out-of-sample table of the pointing-model methods on every real run in tests/data.

For each run and method of :mod:`isp_jax.selection.choice` (standard terms, the stepwise
LOO selection, the staged FDR selection, the regularised sky model, and ``auto``, the sky
model where REML's test finds harmonics, else the standard terms), the nested
leave-one-out RMS (the whole procedure redone without each star, which it then predicts)
and the leave-block-out RMS (10 blocks in observation order), arcsec on the sky. Then,
across nights: each method's model of one night carried to the next night of the same
telescope, its IA and IE refreshed there (scored by their exact leave-one-out: the
carried terms were chosen without the new night), and refreshed under the carried
posterior as ``fit --from`` does by default, beside TPOINT's own ``.mod`` of that night
where tests/data has one; and each AuxTel night fitted with the terms the selections
chose on the other AuxTel nights (exact LOO). ``--methods`` recomputes some methods only,
the others' figures kept from the partial results (or the results file).

Usage::

    python experiments/sky_model_table.py                      # everything, then collect
    python experiments/sky_model_table.py --runs auxtel_20200125 --partial DIR
    python experiments/sky_model_table.py --collect DIR         # merge partial results

Writes ``experiments/results/sky_model_table.json`` and ``.md`` (the pointing guide states
the table from the JSON; ``tests/test_sky_model_table.py`` checks it matches).
"""

from __future__ import annotations

import argparse
import json
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent.parent / "tests" / "data"
RESULTS = Path(__file__).resolve().parent / "results"
#: the runs, in time order per telescope (mmt_raw_20210821 is the night of mmt_k_and_e)
RUNS = ("auxtel_20200125", "auxtel_20200219", "auxtel_20200314", "auxtel_20220406",
        "mmt_k_and_e_20210821", "mmt_raw_20210821", "mmt_raw_20230702", "mmt_raw_20230924",
        "mmt_raw_20250326")  # fmt: skip
#: the same run without the star of data line 14 (the issue's second row)
VARIANTS = {"auxtel_20220406_without_line_14": ("auxtel_20220406", [14])}
NEXT_NIGHT = (
    ("auxtel_20200125", "auxtel_20200219"), ("auxtel_20200219", "auxtel_20200314"),
    ("auxtel_20200314", "auxtel_20220406"), ("mmt_raw_20210821", "mmt_raw_20230702"),
    ("mmt_raw_20230702", "mmt_raw_20230924"), ("mmt_raw_20230924", "mmt_raw_20250326"),
)  # fmt: skip
METHODS = ("standard", "stepwise", "fdr", "smooth", "auto")


def _run(name):
    from isp_jax.data import load_input
    from isp_jax.io.tpoint_file import mask_lines

    base, lines = VARIANTS.get(name, (name, []))
    run = load_input(DATA / f"{base}.dat")
    return mask_lines(run, lines) if lines else run


def _procedure(method):
    from isp_jax.selection import choice

    return choice.fit_auto if method == "auto" else choice.METHODS[method]


@contextmanager
def _smooth_fits_kept():
    """The smooth fit of each training set computed once: ``auto`` (which fits the smooth
    model where its test finds structure) reuses the ``smooth`` column's fits."""
    from isp_jax.selection import choice

    original, kept = choice.METHODS["smooth"], {}

    def fit(data, train, **given):
        key = (id(data), np.asarray(train, int).tobytes())
        if key not in kept:
            kept[key] = original(data, train, **given)
        return kept[key]

    choice.METHODS["smooth"] = fit
    try:
        yield
    finally:
        choice.METHODS["smooth"] = original


def score_run(name: str, methods=METHODS, previous: Path | None = None) -> dict:
    """Nested LOO and leave-block-out of ``methods`` on one run (the others' figures taken
    from ``previous``, a run's partial result, or else from the results file)."""
    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import choice

    data = choice.run_data(_run(name))
    out = {"run": name, "n_stars": data.n_stars, "methods": {}}
    if set(methods) != set(METHODS):
        if previous is not None and previous.is_file():
            before = json.loads(previous.read_text())
        else:
            before = {r["run"]: r for r in json.loads((RESULTS / "sky_model_table.json")
                                                      .read_text())["runs"]}[name]  # fmt: skip
        out["methods"] = {m: v for m, v in before["methods"].items() if m not in methods}
    # many small eigendecompositions: one BLAS thread each is several times faster
    with single_blas_thread(), _smooth_fits_kept():
        for method in [m for m in METHODS if m in methods]:
            start = time.perf_counter()
            procedure = _procedure(method)
            out["methods"][method] = {
                "nested_loo_rms_arcsec": choice.nested_loo(data, procedure),
                "leave_block_out_rms_arcsec": choice.leave_block_out(data, procedure),
                "seconds": time.perf_counter() - start,
            }
            print(name, method, out["methods"][method], flush=True)
        weight = choice.fit_auto(data, np.arange(data.n_stars))[1]["weight"]
        out["auto_smooth_weight_all_stars"] = weight
    out["methods"] = {m: out["methods"][m] for m in METHODS}
    return out


def _carried(name: str, method: str, *, run=None, order: int = 8) -> dict:
    """``method`` fitted on all of the run's stars: its terms ``{term: arcsec}``, their
    covariance (``names``, ``matrix``, arcsec^2) and the noise per coordinate (arcsec).
    For the sky model the covariance is the full posterior one (``covariance``) and the
    standard terms' given the held harmonics (``covariance_given_harmonics``, what
    ``model.json`` of ``--terms smooth`` carries), and the standard terms' least squares on
    the same stars without the harmonics (``without_harmonics``, as ``model.json``'s
    statistics carry them). ``run``: a run in place of the named one (harmonics up to
    multiple ``order``)."""
    from isp_jax.selection import choice, sky_model

    data = choice.run_data(_run(name) if run is None else run, order=order)
    stars = np.arange(data.n_stars)
    _, info = (choice.fit_auto if method == "auto" else choice.METHODS[method])(data, stars)
    if method == "auto" and info["weight"] == 0.0:  # no evidence of harmonics: the standard terms
        method = "standard"
    if method in ("smooth", "auto"):
        fit, kept = info["fit"], np.flatnonzero(info["kept"])
        weight = info.get("weight", 1.0)
        x, z = data.matrix(data.standard, kept), data.matrix(data.harmonics, kept)
        names = (*data.standard, *data.harmonics)
        full = sky_model.coefficient_covariance(x, z, sky_model.harmonic_orders(data.harmonics),
                                                fit.hyper)  # fmt: skip
        sigma = fit.hyper.sigma_arcsec
        b, c = (fit.b, fit.c) if method == "smooth" else (info["b"], info["c"])
        # auto's harmonics are the sky model's scaled by its weight: their covariance too
        scale = np.concatenate([np.ones(len(data.standard)), np.full(len(data.harmonics), weight)])
        full = full * np.outer(scale, scale)
        alone = np.linalg.lstsq(x, data.y[data.rows(kept)], rcond=None)[0]
        return {"terms": dict(zip(names, (*b, *c), strict=True)), "sigma": sigma,
                "covariance": (names, full),
                "covariance_given_harmonics": (data.standard,
                                               sigma**2 * np.linalg.inv(x.T @ x)),
                "without_harmonics": dict(zip(data.standard, alone, strict=True))}  # fmt: skip
    names = data.standard if method == "standard" else info["selection"].names
    matrix = data.matrix(names, stars)
    theta, rss = np.linalg.lstsq(matrix, data.y, rcond=None)[:2]
    sigma2 = float(np.sum((data.y - matrix @ theta) ** 2)) / (data.y.size - len(names))
    return {
        "terms": dict(zip(names, theta, strict=True)),
        "sigma": np.sqrt(sigma2),
        "covariance": (tuple(names), sigma2 * np.linalg.inv(matrix.T @ matrix)),
    }


def _model_terms(name: str, method: str) -> dict:
    """``{term: arcsec}`` of ``method`` fitted on all of the run's stars."""
    return _carried(name, method)["terms"]


def _prior_refreshed_loo(terms: dict, covariance, sigma: float, night) -> float:
    """Exact LOO RMS on ``night`` of ``terms`` refreshed under the carried posterior, as
    ``isp-jax fit NIGHT --from MODEL`` does by default (:mod:`isp_jax.pointing.refresh`):
    IA, IE free, every term of ``covariance`` (names, matrix) free with that Gaussian prior
    centred on its values, the others held, the stars weighted by the carried noise
    ``sigma``. The refreshed fit is a linear smoother of the stars' offsets: its star
    rows' hat blocks give each star's residual without it (the prior rows stay)."""
    from isp_jax.selection.selection import design

    names_c, cov = covariance
    refit = ["IA", "IE"]
    keep = [k for k, n in enumerate(names_c) if n not in refit]
    constrained = [names_c[k] for k in keep]
    held = [n for n in terms if n not in refit and n not in constrained]
    free = [*refit, *constrained]
    matrix, target = design(night, free)
    if held:
        target = target - design(night, held)[0] @ np.array([terms[n] for n in held])
    whiten = np.linalg.inv(np.linalg.cholesky(cov[np.ix_(keep, keep)]))
    prior_rows = np.concatenate([np.zeros((len(keep), len(refit))), whiten], axis=1)
    a = np.concatenate([matrix / sigma, prior_rows])
    b = np.concatenate([target / sigma, whiten @ np.array([terms[n] for n in constrained])])
    q = np.linalg.qr(a)[0]
    e = (b - q @ (q.T @ b))[: target.size] * sigma
    n = target.size // 2
    qa, qe = q[:n], q[n : 2 * n]
    a11, a22, a12 = 1 - np.sum(qa * qa, 1), 1 - np.sum(qe * qe, 1), -np.sum(qa * qe, 1)
    det = a11 * a22 - a12**2
    la, le = (a22 * e[:n] - a12 * e[n:]) / det, (-a12 * e[:n] + a11 * e[n:]) / det
    return float(np.sqrt(np.mean(la**2 + le**2)))


def _refreshed_loo(terms: dict, night) -> float:
    """Exact LOO RMS on ``night`` of ``terms`` carried with IA, IE refitted."""
    from isp_jax.selection.selection import design, loo_rms

    names = [n for n in terms if n not in ("IA", "IE")]
    carried = design(night, names)[0] @ np.array([terms[n] for n in names])
    matrix, target = design(night, ["IA", "IE"])
    return loo_rms(matrix, target - carried)


def next_night() -> list[dict]:
    """Each method's model carried to the next night (module docstring)."""
    from isp_jax.apply import load_model
    from isp_jax.io.modfile import read_mod

    rows = []
    for first, second in NEXT_NIGHT:
        night = _run(second)
        row = {"from": first, "to": second, "carried_refreshed_loo_rms_arcsec": {},
               "carried_prior_refreshed_loo_rms_arcsec": {}}  # fmt: skip
        held, prior = (
            row["carried_refreshed_loo_rms_arcsec"],
            row["carried_prior_refreshed_loo_rms_arcsec"],
        )
        for method in METHODS:
            model = _carried(first, method)
            held[method] = _refreshed_loo(model["terms"], night)
            prior[method] = _prior_refreshed_loo(model["terms"], model["covariance"],
                                                 model["sigma"], night)  # fmt: skip
            if "covariance_given_harmonics" in model:
                prior[f"{method}_given_harmonics"] = _prior_refreshed_loo(
                    model["terms"], model["covariance_given_harmonics"], model["sigma"], night
                )
        mod = DATA / f"{first}_fauto.mod"
        if mod.is_file():
            saved = read_mod(mod)
            held["tpoint_fauto_mod"] = _refreshed_loo(
                dict(zip(saved.names, saved.values, strict=True)), night
            )
            tpoint = load_model(mod)
            prior["tpoint_fauto_mod"] = _prior_refreshed_loo(
                {**dict(zip(tpoint.names, tpoint.values, strict=True)), **dict(tpoint.fixed)},
                (tuple(tpoint.names), np.asarray(tpoint.covariance)),
                float(tpoint.noise["sigma_arcsec"]),
                night,
            )
        print(row, flush=True)
        rows.append(row)
    return rows


def other_nights_terms() -> list[dict]:
    """Each AuxTel night fitted with the terms the selections chose on the other nights."""
    from isp_jax.selection import choice
    from isp_jax.selection.selection import loo_rms

    nights = [r for r in RUNS if r.startswith("auxtel")]
    chosen = {}
    for night in nights:
        data = choice.run_data(_run(night))
        stars = np.arange(data.n_stars)
        chosen[night] = {m: choice.METHODS[m](data, stars)[1]["selection"].names
                         for m in ("stepwise", "fdr")}  # fmt: skip
    rows = []
    for night in nights:
        data = choice.run_data(_run(night))
        stars = np.arange(data.n_stars)
        row = {"night": night, "standard_loo_rms_arcsec": loo_rms(
            data.matrix(data.standard, stars), data.y)}  # fmt: skip
        for method in ("stepwise", "fdr"):
            union = list(dict.fromkeys(n for other in nights if other != night
                                       for n in chosen[other][method]))  # fmt: skip
            score = loo_rms(data.matrix(union, stars), data.y)  # inf: more than it determines
            row[f"{method}_terms_of_other_nights_loo_rms_arcsec"] = _finite(score)
            row[f"{method}_terms_of_other_nights"] = len(union)
        rows.append(row)
    return rows


def _finite(x):
    return float(x) if x is not None and np.isfinite(x) else None


def _cell(x) -> str:
    return "-" if x is None else f"{x:.2f}"


def markdown(table: dict) -> str:
    head = ["| run (stars) | " + " | ".join(METHODS) + " | auto's sky-model weight (all stars) |",
            "|---|" + "---:|" * (len(METHODS) + 1)]  # fmt: skip
    rows = []
    for r in table["runs"]:
        cells = [
            f"{r['methods'][m]['nested_loo_rms_arcsec']:.2f}"
            f" ({r['methods'][m]['leave_block_out_rms_arcsec']:.2f})"
            for m in METHODS
        ]
        rows.append(f"| {r['run']} ({r['n_stars']}) | " + " | ".join(cells)
                    + f" | {r['auto_smooth_weight_all_stars']:.2f} |")  # fmt: skip
    text = ["Nested leave-one-out RMS (leave-block-out RMS, 10 blocks in observation order),"
            " arcsec on the sky:", "", *head, *rows, ""]  # fmt: skip
    if table.get("next_night"):
        names = [*METHODS, "tpoint_fauto_mod"]
        text += ["Carried to the next night, IA and IE refreshed there (exact LOO, arcsec):",
                 "", "| from -> to | " + " | ".join(names) + " |",
                 "|---|" + "---:|" * len(names)]  # fmt: skip
        for r in table["next_night"]:
            v = r["carried_refreshed_loo_rms_arcsec"]
            text.append(
                f"| {r['from']} -> {r['to']} | "
                + " | ".join(f"{v[n]:.2f}" if n in v else "-" for n in names)
                + " |"
            )
        text.append("")
        names = [*METHODS, "smooth_given_harmonics", "auto_given_harmonics", "tpoint_fauto_mod"]
        text += ["Carried to the next night and refreshed under the carried posterior (IA, IE"
                 " free, the other terms with the model's covariance as prior, the stars weighted"
                 " by its noise: `fit --from`'s default; exact LOO, arcsec; `*_given_harmonics`:"
                 " the covariance of the standard terms only, the harmonics held, as `model.json`"
                 " carries it):", "", "| from -> to | " + " | ".join(names) + " |",
                 "|---|" + "---:|" * len(names)]  # fmt: skip
        for r in table["next_night"]:
            v = r.get("carried_prior_refreshed_loo_rms_arcsec", {})
            text.append(
                f"| {r['from']} -> {r['to']} | "
                + " | ".join(f"{v[n]:.2f}" if n in v else "-" for n in names)
                + " |"
            )
        text.append("")
    if table.get("other_nights_terms"):
        text += ["Terms chosen on the other AuxTel nights, refitted on a night (exact LOO,"
                 " arcsec):", "", "| night | standard | stepwise terms of the others |"
                 " fdr terms of the others |", "|---|---:|---:|---:|"]  # fmt: skip
        for r in table["other_nights_terms"]:
            text.append(
                f"| {r['night']} | {r['standard_loo_rms_arcsec']:.2f} |"
                f" {_cell(r['stepwise_terms_of_other_nights_loo_rms_arcsec'])} |"
                f" {_cell(r['fdr_terms_of_other_nights_loo_rms_arcsec'])} |"
            )
        text.append("")
        text.append("(-: the other nights' terms together are more than the night determines.)")
    return "\n".join(text) + "\n"


def collect(partial: Path) -> dict:
    found = {
        p.stem: json.loads(p.read_text(), parse_constant=lambda _: None)
        for p in partial.glob("*.json")
    }  # Infinity (rank deficient) read as None
    order = [*RUNS, *VARIANTS]
    table = {"runs": [found[n] for n in order if n in found],
             "next_night": found.get("_next_night", {}).get("rows"),
             "other_nights_terms": found.get("_other_nights", {}).get("rows")}  # fmt: skip
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sky_model_table.json").write_text(json.dumps(table, indent=1) + "\n")
    (RESULTS / "sky_model_table.md").write_text(markdown(table))
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="*", help="runs (and _next_night, _other_nights)")
    parser.add_argument("--partial", type=Path, help="folder of per-run results")
    parser.add_argument("--collect", type=Path, help="merge the per-run results of a folder")
    parser.add_argument(
        "--methods",
        nargs="*",
        default=list(METHODS),
        help="recompute these methods only (the others from the results file)",
    )
    args = parser.parse_args()
    if args.collect:
        print(markdown(collect(args.collect)))
        return
    partial = args.partial or Path("sky_model_partial")
    partial.mkdir(parents=True, exist_ok=True)
    for name in args.runs or [*RUNS, *VARIANTS, "_next_night", "_other_nights"]:
        if name == "_next_night":
            result = {"rows": next_night()}
        elif name == "_other_nights":
            result = {"rows": other_nights_terms()}
        else:
            result = score_run(name, tuple(args.methods), partial / f"{name}.json")
        (partial / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    if not args.runs:
        print(markdown(collect(partial)))


if __name__ == "__main__":
    main()
