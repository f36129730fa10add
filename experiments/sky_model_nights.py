"""Does a term list chosen on other nights help the many-night models? (issue 33)

For each telescope's nights in ``tests/data`` (the four MMT raw logs, the four AuxTel
runs, as ``experiments/forecast_coverage.py`` takes them), every night is held out in turn
and scored as ``isp-jax validate`` scores it (:mod:`isp_jax.selection.nights`: refreshed on
its first 5 stars, the others predicted; on-sky RMS and the fraction of residuals inside
the 68 % and 95 % bands) with two term lists:

- ``standard``: the mount's standard terms (validate's default);
- ``fdr``: the staged FDR forward selection (:mod:`isp_jax.selection.fdr`, ``--terms
  fdr``'s rule) run on the **pooled training nights** (:func:`training_choice`): IA and IE
  per training night as its base, every other candidate (the other standard terms, the
  harmonics up to multiple 8) shared by the nights. Fixed before any score was seen, and
  why pooled: it is the one list of the many-night models (the pooled fit and the
  hierarchical model share every term but IA and IE), it tests a harmonic on all the
  training stars at once (what persists between nights, not one night's structure), and it
  never sees the held-out night.

``auto`` and ``smooth`` are not carried: they are a regularised harmonic model (REML's
shrinkage of one night's stars), not a term list the pooled or hierarchical model can take
(``--terms`` takes TPOINT names); the single-night carry of those is
``experiments/sky_model_carry_table.py``'s.

The models scored (validate's rows): each training night's own fit carried (mean over
them), the single night chosen on the training nights (:func:`~isp_jax.selection.nights
.choose_single`), the pooled fit of the training nights, and the hierarchical model (its
defaults: shared noise, 2,000 steps lengthened up to 32,000 while its diagnostics fail,
seed 0; its convergence recorded). A list a model cannot determine (a single night with
more terms than it fixes) is recorded as such. Per telescope and model: the means over the
held-out nights, and the paired log RMS ratio fdr / standard (mean and its standard error
over the held-out nights: beyond noise where the mean is more than twice it).

Writes ``experiments/results/sky_model_nights.json`` and ``.md``::

    python experiments/sky_model_nights.py [--no-hierarchical] [--markdown]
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
RESULTS = ROOT / "experiments" / "results"
TELESCOPES = {"MMT": "mmt_raw_*.dat", "AuxTel": "auxtel_*.dat"}
REFRESH = 5
LISTS = ("standard", "fdr")
MODELS = ("single night carried (mean)", "chosen single night", "pooled", "hierarchical")


def training_choice(train, order: int = 8) -> tuple[str, ...]:
    """The FDR term list of the pooled training nights ``train`` (module docstring;
    harmonics up to multiple ``order``): IA and IE first, then the shared terms in their
    order of addition."""
    from isp_jax.selection import choice
    from isp_jax.selection.fdr import fdr_select, stages

    data = [choice.run_data(run, order=order) for run in train]
    base = data[0].base
    shared = [n for n in data[0].names if n not in base]
    sizes = [d.y.size for d in data]
    starts = np.cumsum([0, *sizes])
    columns = {}
    for n in shared:
        columns[n] = np.concatenate([d.matrix([n], np.arange(d.n_stars))[:, 0] for d in data])
    for k, d in enumerate(data):  # the index terms, one column per night
        for b in base:
            col = np.zeros(starts[-1])
            col[starts[k] : starts[k + 1]] = d.matrix([b], np.arange(d.n_stars))[:, 0]
            columns[f"{b}@{k}"] = col
    per_night = [f"{b}@{k}" for k in range(len(data)) for b in base]
    target = np.concatenate([d.y for d in data])
    chosen = fdr_select(columns, target, per_night, stages(shared, data[0].mount))
    return (*base, *(n for n in chosen.names if n not in per_night))


def fold_choices(runs, order: int = 8) -> list[tuple[str, ...]]:
    """Per held-out night, the FDR list of the other nights (:func:`training_choice`)."""
    from isp_jax.runtime.blas_threads import single_blas_thread

    with single_blas_thread():
        return [training_choice([r for i, r in enumerate(runs) if i != j], order)
                for j in range(len(runs))]  # fmt: skip


def _rows(runs, j, terms, labels, hierarchical: bool) -> list[dict]:
    """validate's rows of held-out night ``j`` with ``terms`` (its loop, one night)."""
    from isp_jax.errors import InputError
    from isp_jax.selection import nights

    others = [i for i in range(len(runs)) if i != j]
    held, rows, own = runs[j], [], {}
    for i in others:
        try:
            own[i] = nights.fit_night(runs[i], terms)
            rows.append({"model": f"night {labels[i]}", **nights.carry(own[i], held, REFRESH)})
        except InputError as error:  # a single night that does not determine the list
            rows.append({"model": f"night {labels[i]}", "undetermined": str(error)})
    if len(own) == len(others):
        pick = others[nights.choose_single([own[i] for i in others], [runs[i] for i in others],
                                    REFRESH)]  # fmt: skip
        rows.append(next(r for r in rows if r["model"] == f"night {labels[pick]}")
                    | {"model": "chosen single night", "chosen": labels[pick]})  # fmt: skip
    pooled = nights.fit_pooled([runs[i] for i in others], terms)
    rows.append({"model": "pooled", **nights.carry(pooled, held, REFRESH)})
    if hierarchical:
        t0 = time.process_time()
        row = nights._hierarchical_row(
            runs, j, REFRESH, terms, ("IA", "IE"), labels[j], 0, None, None
        )
        rows.append(row | {"cpu_s": time.process_time() - t0})
    return [{"held_out": labels[j], **r} for r in rows]


FIGURES = ("rms_arcsec", "inside_68", "inside_95")


def _mean_rows(rows) -> dict:
    """Per model, the means of :data:`FIGURES` over the held-out nights (the single nights
    averaged per held-out night first; unconverged chains and undetermined fits left out
    and named)."""
    out = {}
    singles = {}
    for r in rows:
        if r["model"].startswith("night "):
            singles.setdefault(r["held_out"], []).append(r)
    per = {}
    for night, rs in singles.items():
        if all("undetermined" not in r for r in rs):
            per[night] = {k: float(np.mean([r[k] for r in rs])) for k in FIGURES}
    by_model = {"single night carried (mean)": per}
    for model in MODELS[1:]:
        by_model[model] = {r["held_out"]: r for r in rows if r["model"] == model
                           and r.get("converged", True)}  # fmt: skip
    nights = list(dict.fromkeys(r["held_out"] for r in rows))
    for model, got in by_model.items():
        if not any(r["model"] == model for r in rows) and model != MODELS[0]:
            continue
        out[model] = {
            "per_night": {n: {k: got[n][k] for k in FIGURES} for n in nights if n in got},
            "left_out": [n for n in nights if n not in got],
            **{k: float(np.mean([got[n][k] for n in got])) if got else None for k in FIGURES},
        }
    return out


def paired(means: dict) -> dict:
    """Per model, fdr against standard over the held-out nights both score: the mean of
    ``log(RMS_fdr / RMS_standard)``, its standard error, their ratio ``z``, and the mean
    coverage differences (fdr less standard)."""
    out = {}
    for model in MODELS:
        a, b = means["fdr"].get(model), means["standard"].get(model)
        if a is None or b is None:
            continue
        nights = [n for n in a["per_night"] if n in b["per_night"]]
        if len(nights) < 2:
            continue
        log = np.log([a["per_night"][n]["rms_arcsec"] / b["per_night"][n]["rms_arcsec"]
                      for n in nights])  # fmt: skip
        se = float(np.std(log, ddof=1) / np.sqrt(log.size))
        out[model] = {"nights": nights, "mean_log_ratio": float(log.mean()), "se": se,
                      "z": float(log.mean() / se) if se > 0 else None,
                      "ratio": float(np.exp(log.mean())), "worse_nights": int(np.sum(log > 0)),
                      **{f"{k}_difference": float(np.mean([a["per_night"][n][k]
                                                           - b["per_night"][n][k]
                                                           for n in nights]))
                         for k in ("inside_68", "inside_95")}}  # fmt: skip
    return out


def run(hierarchical: bool = True) -> dict:
    from isp_jax.data import load_input

    out = {"refresh_stars": REFRESH, "lists": list(LISTS), "telescopes": {}}
    for name, pattern in TELESCOPES.items():
        paths = sorted(DATA.glob(pattern))
        runs = [load_input(p, None, setup="altaz") for p in paths]
        labels = [p.stem for p in paths]
        rows = {m: [] for m in LISTS}
        chosen = dict(zip(labels, map(list, fold_choices(runs)), strict=True))
        for j in range(len(runs)):
            for method in LISTS:
                terms = None if method == "standard" else chosen[labels[j]]
                got = _rows(runs, j, terms, labels, hierarchical)
                print(name, labels[j], method,
                      [(r["model"], round(r.get("rms_arcsec", np.nan), 2)) for r in got],
                      file=sys.stderr, flush=True)  # fmt: skip
                rows[method] += got
        means = {m: _mean_rows(rows[m]) for m in LISTS}
        out["telescopes"][name] = {"nights": labels, "fdr_terms": chosen, "rows": rows,
                                   "means": means, "paired": paired(means)}  # fmt: skip
    return out


def _pct(x) -> str:
    return "" if x is None else f"{100 * x:.0f} %"


def _names(nights) -> str:
    return ", ".join(nights) or "-"


def markdown(table: dict) -> str:
    lines = [
        "Leave one night out, each held-out night refreshed on its first "
        f"{table['refresh_stars']} stars (validate's machinery), with the standard terms and"
        " with the FDR list chosen on the pooled training nights (`experiments/"
        "sky_model_nights.py`). Mean over the held-out nights; paired: fdr / standard RMS"
        " (geometric mean over the held-out nights, ± the SE of the log ratio, z).",
        "",
        "| telescope | model | standard RMS (arcsec) | fdr RMS | standard 68 / 95 % |"
        " fdr 68 / 95 % | fdr / standard | z | nights left out (standard; fdr) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for name, t in table["telescopes"].items():
        for model in MODELS:
            s, f = t["means"]["standard"].get(model), t["means"]["fdr"].get(model)
            if s is None or f is None:
                continue
            p = t["paired"].get(model, {})

            def rms(x):
                return "" if x["rms_arcsec"] is None else f"{x['rms_arcsec']:.2f}"

            ratio = f"{p['ratio']:.3f} ± {p['se']:.3f}" if p else ""
            z = f"{p['z']:.1f}" if p.get("z") is not None else ""
            lines.append(f"| {name} | {model} | {rms(s)} | {rms(f)} | {_pct(s['inside_68'])} /"
                         f" {_pct(s['inside_95'])} | {_pct(f['inside_68'])} /"
                         f" {_pct(f['inside_95'])} | {ratio} | {z} |"
                         f" {_names(s['left_out'])}; {_names(f['left_out'])} |")  # fmt: skip
    lines += ["", "The FDR lists (chosen without the held-out night):", ""]
    for name, t in table["telescopes"].items():
        for night, terms in t["fdr_terms"].items():
            lines.append(f"- {name}, {night} held out: {len(terms)} terms, {', '.join(terms)}")
    hier = [r for t in table["telescopes"].values() for m in LISTS for r in t["rows"][m]
            if r["model"] == "hierarchical"]  # fmt: skip
    if hier:
        lines += ["", "Hierarchical chains converged: "
                  f"{sum(r['converged'] for r in hier)} of {len(hier)} (steps: "
                  f"{', '.join(str(r['steps']) for r in hier)})."]  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-hierarchical", action="store_true")
    parser.add_argument("--markdown", action="store_true", help="the .md from the JSON only")
    args = parser.parse_args()
    path = RESULTS / "sky_model_nights.json"
    if not args.markdown:
        table = run(hierarchical=not args.no_hierarchical)
        path.write_text(json.dumps(table, indent=1) + "\n")
    table = json.loads(path.read_text())
    (RESULTS / "sky_model_nights.md").write_text(markdown(table))


if __name__ == "__main__":
    main()
