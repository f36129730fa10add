"""The model that predicts the next night: MMT pointing models carried from one night to others.

Four real MMT nights (raw mount logs, ``tests/data/mmt_raw_*.dat``, read by
:func:`isp_jax.io.mmt_log.read_mmt_log`): 2021-08-21, 2023-07-02,
2023-09-24, 2025-03-26. For each training night, four models are fitted:

- ``IA,IE``: the index terms only;
- ``standard8``: IA, IE, NPAE, CA, AN, AW, TF, TX;
- ``auto``: ``--terms auto`` with its defaults (stepwise selection from the base
  IA, IE over the standard terms, single-factor harmonics and two-factor products
  up to multiple 8, scored by the exact leave-one-star-out RMS; a standard term kept
  when it lowers the mean squared LOO error by more than one paired standard error, a
  harmonic only beyond the Bonferroni quantile over the harmonic candidates, 3.85 for
  848 of them; :func:`isp_jax.selection.selection.select_terms`), with its nested LOO
  (:func:`isp_jax.selection.selection.nested_loo_rms`, the selection redone without each
  star), the out-of-sample figure ``fit.json`` reports;
- ``auto_previous``: the rule before that (one paired standard error for every
  candidate, harmonics too: ``harmonic_threshold_se=1``).

Each model is then applied to every other night with all its terms held at
the training values except IA and IE (the index terms, which change between
nights), which are refitted on that night; the score is that night's on-sky
RMS ``sqrt(mean(r_A^2 cos^2 E + r_E^2))`` in arcsec. Also reported: each
model's in-sample sky RMS and leave-one-out RMS on its training night, and, for
``auto`` against ``auto_previous``, each other night's RMS difference with its
standard error over that night's stars (paired, delta method: the noise of a
difference).

``--auxtel`` adds the AuxTel runs with TPOINT's automatic models
(``tests/data/auxtel_*``): the LOO of TPOINT's model, of both selections, and the
nested LOO of each selection procedure (:func:`isp_jax.selection.selection.nested_loo_rms`,
the selection redone without each star).

Prints a table and writes ``pointing_next_night.json``. Run from the
repository root::

    .venv/bin/python experiments/pointing_next_night.py [--out out/experiments] [--auxtel]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from isp_jax.io import read_tpoint
from isp_jax.io.mmt_log import read_mmt_log
from isp_jax.io.modfile import read_mod
from isp_jax.outputs import atomic_write_json
from isp_jax.selection.selection import design, loo_rms, nested_loo_rms, select_terms, sky_rms

DATA = Path(__file__).parent.parent / "tests" / "data"
NIGHTS = ("20210821", "20230702", "20230924", "20250326")
STANDARD = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
INDEX = ("IA", "IE")
#: the stopping rule before the Bonferroni threshold of the harmonics
PREVIOUS = {"harmonic_threshold_se": 1.0}
#: TPOINT's automatic model of the AuxTel run of 2020-03-14 (TSTN-014; IE, CA held at 0)
FAUTO_0314 = ("IA", "HACA2", "HASA7", "HESACE", "HESA2", "HESA3", "HESE", "HESE5", "HESE7",
              "HECE7", "HESE8", "HECE8", "NPAE", "HSCA5CE8", "HSSA6CE6", "HSCE3", "HSSE8",
              "HSCE8", "AN", "AW", "TF", "TX")  # fmt: skip


def _rms(residuals: np.ndarray, n: int) -> float:
    return float(np.sqrt(np.sum(residuals**2) / n))


def carried_squares(run, names, values) -> np.ndarray:
    """Per-star ``r_A^2 cos^2 E + r_E^2`` on ``run`` of a model carried to it: its non-index
    terms fixed at ``values``, IA and IE refitted."""
    matrix, target = design(run, names)
    fixed = [k for k, n in enumerate(names) if n not in INDEX]
    free = [k for k, n in enumerate(names) if n in INDEX]
    rest = target - matrix[:, fixed] @ np.asarray(values)[fixed]
    theta = np.linalg.lstsq(matrix[:, free], rest, rcond=None)[0]
    left = rest - matrix[:, free] @ theta
    return left[: run.n_used] ** 2 + left[run.n_used :] ** 2


def carried_rms(run, names, values) -> float:
    """On-sky RMS on ``run`` of a model with its non-index terms fixed and IA, IE refitted."""
    return float(np.sqrt(np.mean(carried_squares(run, names, values))))


def rms_difference(new: np.ndarray, old: np.ndarray) -> tuple[float, float]:
    """RMS(new) - RMS(old) over the same stars and its standard error (paired, delta method)."""
    rms_new, rms_old = np.sqrt(new.mean()), np.sqrt(old.mean())
    d = new - old
    return float(rms_new - rms_old), float(d.std(ddof=1) / np.sqrt(d.size) / (rms_new + rms_old))


def auxtel() -> dict:
    """LOO of TPOINT's automatic models and of both selections, and their nested LOO."""
    import dataclasses

    runs = {
        "20200125": dataclasses.replace(read_tpoint(DATA / "auxtel_20200125.dat"),
                                        masked=np.arange(17) == 0),  # the 16 stars fauto used
        "20200314": read_tpoint(DATA / "auxtel_20200314.dat"),
    }  # fmt: skip
    model = read_mod(DATA / "auxtel_20200125_fauto.mod")
    fauto = {
        "20200125": [("TX" if n == "TX10" else n) for n, f in zip(model.names, model.fixed,
                                                                 strict=True) if not f],
        "20200314": list(FAUTO_0314),
    }  # fmt: skip
    out = {}
    for night, run in runs.items():
        row = {"n_stars": run.n_used, "tpoint_fauto_terms": len(fauto[night]),
               "tpoint_fauto_loo_rms_arcsec": loo_rms(*design(run, fauto[night]))}  # fmt: skip
        for label, options in (("auto", {}), ("auto_previous", PREVIOUS)):
            chosen = select_terms(run, **options)
            row[label] = {"terms": list(chosen.names), "loo_rms_arcsec": chosen.loo_rms_arcsec,
                          "nested_loo_rms_arcsec": nested_loo_rms(run, **options)}  # fmt: skip
        out[night] = row
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/experiments")
    parser.add_argument("--auxtel", action="store_true", help="also the AuxTel runs")
    args = parser.parse_args(argv)
    runs = {n: read_mmt_log(DATA / f"mmt_raw_{n}.dat") for n in NIGHTS}
    results = {}
    for train, run in runs.items():
        models = {"IA,IE": INDEX, "standard8": STANDARD, "auto": select_terms(run).names,
                  "auto_previous": select_terms(run, **PREVIOUS).names}  # fmt: skip
        squares = {}
        for label, names in models.items():
            matrix, target = design(run, names)
            values = np.linalg.lstsq(matrix, target, rcond=None)[0]
            squares[label] = {n: carried_squares(r, names, values)
                              for n, r in runs.items() if n != train}  # fmt: skip
            others = {n: float(np.sqrt(np.mean(v))) for n, v in squares[label].items()}
            results[f"{train}/{label}"] = {
                "train": train,
                "model": label,
                "terms": list(names),
                "values_arcsec": dict(zip(names, values.tolist(), strict=True)),
                "n_stars": run.n_used,
                "sky_rms_arcsec": sky_rms(matrix, target),
                "loo_rms_arcsec": loo_rms(matrix, target),
                "other_nights_rms_arcsec": others,
                "mean_other_nights_rms_arcsec": float(np.mean(list(others.values()))),
            }
        results[f"{train}/auto"]["nested_loo_rms_arcsec"] = nested_loo_rms(run)
        results[f"{train}/auto"]["other_nights_minus_auto_previous_arcsec"] = {
            n: dict(zip(("difference", "standard_error"),
                        rms_difference(squares["auto"][n], squares["auto_previous"][n]),
                        strict=True))
            for n in squares["auto"]
        }  # fmt: skip
    print(f"{'train':9} {'model':13} {'terms':>5} {'sky':>6} {'loo':>6}  other nights (IA, IE"
          " refitted)                mean")  # fmt: skip
    for r in results.values():
        other = " ".join(f"{k}:{v:5.2f}" for k, v in r["other_nights_rms_arcsec"].items())
        mean = r["mean_other_nights_rms_arcsec"]
        print(f"{r['train']:9} {r['model']:13} {len(r['terms']):5d} {r['sky_rms_arcsec']:6.2f}"
              f" {r['loo_rms_arcsec']:6.2f}  {other}  {mean:5.2f}")  # fmt: skip
    for r in results.values():
        if r["model"] == "auto":
            diffs = " ".join(
                f"{k}:{v['difference']:+.2f}+-{v['standard_error']:.2f}"
                for k, v in r["other_nights_minus_auto_previous_arcsec"].items()
            )
            print(
                f"auto terms {r['train']}: {','.join(r['terms'])} (LOO"
                f" {r['loo_rms_arcsec']:.2f}, nested LOO {r['nested_loo_rms_arcsec']:.2f})"
            )
            print(f"  other nights, auto - auto_previous: {diffs}")
    if args.auxtel:
        results["auxtel"] = auxtel()
        for night, row in results["auxtel"].items():
            tpoint = (
                f"{row['tpoint_fauto_terms']} terms LOO {row['tpoint_fauto_loo_rms_arcsec']:.2f}"
            )
            print(f"auxtel {night} ({row['n_stars']} stars): TPOINT fauto {tpoint}; "
                  + "; ".join(f"{k} {len(row[k]['terms'])} terms LOO {row[k]['loo_rms_arcsec']:.2f}"
                              f" nested {row[k]['nested_loo_rms_arcsec']:.2f}"
                              for k in ("auto", "auto_previous")))  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "pointing_next_night.json", results)
    return results


if __name__ == "__main__":
    main()
