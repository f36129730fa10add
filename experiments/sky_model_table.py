"""The out-of-sample table of the pointing-model methods on every real run in tests/data.

For each run and method of :mod:`isp_jax.selection.choice` (standard terms, the stepwise
LOO selection, the staged FDR selection, the regularised sky model, and ``auto``, the
choice among them by inner cross-validation), the nested leave-one-out RMS (the whole
procedure redone without each star, which it then predicts) and the leave-block-out RMS
(10 blocks in observation order), arcsec on the sky. Then, across nights: each method's
model of one night carried to the next night of the same telescope, its IA and IE
refreshed there (scored by their exact leave-one-out: the carried terms were chosen
without the new night), beside TPOINT's own ``.mod`` of that night where tests/data has
one; and each AuxTel night fitted with the terms the selections chose on the other
AuxTel nights (exact LOO).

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


def score_run(name: str) -> dict:
    """Nested LOO and leave-block-out of every method on one run."""
    from isp_jax.selection import choice

    data = choice.run_data(_run(name))
    out = {"run": name, "n_stars": data.n_stars, "methods": {}}
    for method in METHODS:
        start = time.perf_counter()
        procedure = _procedure(method)
        out["methods"][method] = {
            "nested_loo_rms_arcsec": choice.nested_loo(data, procedure),
            "leave_block_out_rms_arcsec": choice.leave_block_out(data, procedure),
            "seconds": time.perf_counter() - start,
        }
        print(name, method, out["methods"][method], flush=True)
    out["auto_choice_all_stars"] = choice.choose(data).method
    return out


def _model_terms(name: str, method: str) -> dict:
    """``{term: arcsec}`` of ``method`` fitted on all of the run's stars."""
    from isp_jax.selection import choice

    data = choice.run_data(_run(name))
    stars = np.arange(data.n_stars)
    chosen = choice.choose(data).method if method == "auto" else method
    _, info = choice.METHODS[chosen](data, stars)
    if chosen == "smooth":
        fit = info["fit"]
        return dict(zip((*data.standard, *data.harmonics), (*fit.b, *fit.c), strict=True))
    names = data.standard if chosen == "standard" else info["selection"].names
    theta = np.linalg.lstsq(data.matrix(names, stars), data.y, rcond=None)[0]
    return dict(zip(names, theta, strict=True))


def _refreshed_loo(terms: dict, night) -> float:
    """Exact LOO RMS on ``night`` of ``terms`` carried with IA, IE refitted."""
    from isp_jax.selection.selection import design, loo_rms

    names = [n for n in terms if n not in ("IA", "IE")]
    carried = design(night, names)[0] @ np.array([terms[n] for n in names])
    matrix, target = design(night, ["IA", "IE"])
    return loo_rms(matrix, target - carried)


def next_night() -> list[dict]:
    """Each method's model carried to the next night (module docstring)."""
    from isp_jax.io.modfile import read_mod

    rows = []
    for first, second in NEXT_NIGHT:
        night = _run(second)
        row = {"from": first, "to": second, "carried_refreshed_loo_rms_arcsec": {}}
        for method in METHODS:
            row["carried_refreshed_loo_rms_arcsec"][method] = _refreshed_loo(
                _model_terms(first, method), night
            )
        mod = DATA / f"{first}_fauto.mod"
        if mod.is_file():
            saved = read_mod(mod)
            row["carried_refreshed_loo_rms_arcsec"]["tpoint_fauto_mod"] = _refreshed_loo(
                dict(zip(saved.names, saved.values, strict=True)), night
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
    head = ["| run (stars) | " + " | ".join(METHODS) + " | auto's choice (all stars) |",
            "|---|" + "---:|" * (len(METHODS) + 1)]  # fmt: skip
    rows = []
    for r in table["runs"]:
        cells = [
            f"{r['methods'][m]['nested_loo_rms_arcsec']:.2f}"
            f" ({r['methods'][m]['leave_block_out_rms_arcsec']:.2f})"
            for m in METHODS
        ]
        rows.append(f"| {r['run']} ({r['n_stars']}) | " + " | ".join(cells)
                    + f" | {r['auto_choice_all_stars']} |")  # fmt: skip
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
            result = score_run(name)
        (partial / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    if not args.runs:
        print(markdown(collect(partial)))


if __name__ == "__main__":
    main()
