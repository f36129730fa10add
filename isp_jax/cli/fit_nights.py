"""``isp-jax fit A.dat B.dat ...``: one pointing model of several nights.

The terms are shared by every night except ``--per-night`` (default IA, IE), fitted per
night (:func:`isp_jax.selection.nights.fit_pooled`). Writes, replacing ``--out`` whole:
``fit.json`` (:func:`isp_jax.selection.nights.pooled_json`), ``report.md`` and a
self-contained ``report.html`` (the terms with their standard errors, each night, the
verdict) and, for each night, the night's whole model (shared terms, then the night's
own) as ``model_<k>_<name>.json`` (with its covariance: ``isp-jax apply`` and
``predict`` read it) and as a TPOINT file ``model_<k>_<name>.mod`` (TPOINT's sigma
convention). Exit 3 when a term is not determined.
"""

from __future__ import annotations

from pathlib import Path

from isp_jax.errors import InputError, NotTrustedError

__all__ = ["run_nights"]


def _refuse(args) -> None:
    """The single-night options that have no meaning for several nights: InputError."""
    given = [opt for opt, value in (
        ("--from", getattr(args, "from_model", None)), ("--refit", getattr(args, "refit", None)),
        ("--prior-from-model", getattr(args, "prior_from_model", False)),
        ("--refit-prior", getattr(args, "refit_prior", None)),
        ("--fix", args.fix), ("--free", args.free), ("--reject", args.reject),
        ("--mask", args.mask), ("--robust", args.robust),
        ("--truth", getattr(args, "truth", None)),
    ) if value]  # fmt: skip
    if given:
        raise InputError(f"{', '.join(given)}: for one night; several nights take --terms and"
                         " --per-night")  # fmt: skip
    from isp_jax.cli.validation import check_several_nights

    check_several_nights(args, "fitted")


def _term_rows(result: dict) -> list[dict]:
    """The summary's terms: the shared ones, then each night's own (``IA (night 2)``)."""
    rows = [{"name": n, "value": t["value"], "stderr": t["stderr"], "unit": t["unit"]}
            for n, t in result["shared_terms"].items()]  # fmt: skip
    for k, night in enumerate(result["nights"]):
        rows += [{"name": f"{n} (night {k + 1})", "value": t["value"], "stderr": t["stderr"],
                  "unit": t["unit"]} for n, t in night["terms"].items()]  # fmt: skip
    return rows


def _night_model(stage: Path, k: int, path, run, pooled, names) -> str:
    """Night ``k``'s whole model as ``model.json`` (its covariance included); the name."""
    from isp_jax.apply.calibration import Calibration
    from isp_jax.apply.modelfile import write_model

    terms = pooled.terms(k)
    rows = 2 * sum(pooled.n_stars)  # the pooled fit's residuals and its degrees of freedom
    dof = rows - len(pooled.shared) - len(pooled.n_stars) * len(pooled.per_night)
    noise = {"sigma_arcsec": pooled.sigma_arcsec, "dof": dof, "statistic": "sky_rms",
             "n_residuals": rows, "population": None}  # fmt: skip
    calibration = Calibration(
        kind="tpoint", setup=None, names=tuple(names), values=[terms[n] for n in names],
        covariance=pooled.night_covariance(k), mount=getattr(run, "mount", "altaz"),
        latitude_rad=float(getattr(run, "latitude_rad", 0.0)),
        statistics={"sigma_arcsec": pooled.sigma_arcsec, "sky_rms_arcsec": pooled.sky_rms_arcsec,
                    "n_obs": pooled.n_stars[k]},
        provenance={"source": str(path), "from": "isp-jax fit (several nights, pooled)",
                    "centres": dict(pooled.centres)},
        noise=noise,
    )  # fmt: skip
    name = f"model_{k + 1}_{Path(path).stem}.json"
    write_model(stage / name, calibration)
    return name


def _write_report(stage: Path, result: dict) -> None:
    """``report.md`` and ``report.html`` of a pooled fit: verdict, terms, nights, files."""
    from isp_jax.outputs import atomic_write_text
    from isp_jax.report.html import markdown_to_html

    verdict = result["verdict"]
    lines = [
        "# Pooled fit of several nights",
        "",
        "**Verdict: TRUSTED**" if verdict["trusted"] else "**Verdict: NOT TRUSTED**",
        "",
    ]
    lines += [f"- {r}" for r in verdict["reasons"]] + ([""] if verdict["reasons"] else [])
    lines += [f"{len(result['sources'])} nights, {result['n_stars']} stars; sky RMS "
              f"{result['sky_rms_arcsec']:.3f} arcsec, per-coordinate scatter "
              f"{result['sigma_arcsec']:.3f} arcsec.", "", "## Shared terms", "",
              "| term | value | stderr | unit |", "|---|---|---|---|"]  # fmt: skip
    lines += [f"| {n} | {t['value']:+.4f} | {t['stderr']:.4f} | {t['unit']} |"
              for n, t in result["shared_terms"].items()]  # fmt: skip
    lines += ["", "## Each night", "", "| night | source | stars | term | value | stderr | "
              "model |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for k, night in enumerate(result["nights"]):
        for n, t in night["terms"].items():
            lines.append(f"| {k + 1} | `{Path(night['source']).name}` | {night['n_stars']} | "
                         f"{n} | {t['value']:+.4f} | {t['stderr']:.4f} | "
                         f"`{night['model_json']}` |")  # fmt: skip
    lines += ["", "Standard errors from the pooled least squares, scaled by its residual "
              "variance; the `.mod` files carry TPOINT's sigma convention.", ""]  # fmt: skip
    markdown = "\n".join(lines) + "\n"
    atomic_write_text(stage / "report.md", markdown)
    atomic_write_text(stage / "report.html", markdown_to_html(markdown, title="isp-jax fit "
                                                               "(several nights)"))  # fmt: skip


def run_nights(args) -> int:
    """Fit ``args.input`` (several pointing runs) as one model (module docstring)."""
    from isp_jax.cli.validation import read_nights
    from isp_jax.io.modfile import tpoint_sigmas, write_mod
    from isp_jax.models.tpoint.drift import split_drift
    from isp_jax.outputs import atomic_write_json, check_output_dir, staged_output_dir
    from isp_jax.selection.nights import fit_pooled, pooled_json

    _refuse(args)
    check_output_dir(args.out)
    runs = read_nights(args)
    pooled = fit_pooled(runs, args.terms, getattr(args, "per_night", None) or "IA,IE")
    result = pooled_json(pooled, args.input, require_arcsec=args.require_arcsec or 60.0,
                         runs=runs)  # fmt: skip
    n_total = sum(pooled.n_stars)
    n_params = len(pooled.shared) + len(runs) * len(pooled.per_night)
    with staged_output_dir(args.out) as stage:
        for k, (path, night) in enumerate(zip(args.input, result["nights"], strict=True)):
            terms = {**result["shared_terms"], **night["terms"]}
            names = list(terms)
            night["model_json"] = _night_model(stage, k, path, runs[k], pooled, names)
            if any(split_drift(n) for n in names):  # TPOINT's files have no drift terms
                night["model_file"] = None
                continue
            sigmas = tpoint_sigmas([t["stderr"] for t in terms.values()], n_total, n_params)
            name = f"model_{k + 1}_{Path(path).stem}.mod"
            write_mod(stage / name, names, [terms[n]["value"] for n in names], sigmas,
                      caption=runs[k].caption, n_obs=night["n_stars"],
                      rms_arcsec=pooled.sky_rms_arcsec)  # fmt: skip
            night["model_file"] = name
        atomic_write_json(stage / "fit.json", result)
        _write_report(stage, result)
    from isp_jax.cli.options import print_summary
    from isp_jax.report.summary import table_summary

    headline = (f"fit of {len(runs)} nights ({n_total} stars): {len(pooled.shared)} shared "
                f"terms, per night {', '.join(pooled.per_night)}")  # fmt: skip
    stats = [{"label": "sky RMS", "value": pooled.sky_rms_arcsec, "unit": "arcsec"}]
    summary = table_summary("fit", headline, stats, args.out) | {
        "terms": _term_rows(result), "verdict": result["verdict"],
        "report": str(Path(args.out) / "report.md")}  # fmt: skip
    print_summary(args, summary)
    if not result["verdict"]["trusted"]:
        raise NotTrustedError(f"NOT TRUSTED: {result['verdict']['reasons'][0]}; results "
                              f"written to {args.out}")  # fmt: skip
    return 0
