"""The terminal summary of every command, as scipy/statsmodels and TPOINT's ``FIT`` print one.

Each command's result dict (``fit.json``, ``posterior.json``, ``apply.json``, ``design.json``
and the like) becomes one *summary*, a plain dict with these keys (all but ``command`` and
``headline`` optional):

- ``command``, ``headline``: what ran, on what, and whether it converged;
- ``terms``: one row per term: ``name``, ``value``, ``stderr``, ``unit`` and, when a truth
  is known, ``truth`` and ``difference_sigma`` (``(value - truth) / stderr``); a posterior
  gives ``median`` and the 68 % / 95 % intervals instead;
- ``statistics``: rows of ``label``, ``value`` (or ``values`` by stage: before, η-only,
  after) and ``unit`` (residual RMS, sky RMS, popn SD);
- ``selected_terms``: the terms ``--terms auto`` chose;
- ``verdict``: ``trusted`` and the ``reasons`` (or ``text``);
- ``notes``: lines worth a user's eye (held terms, rejected stars);
- ``files``: the files written; ``report``: the report to read next.

:func:`render_summary` turns a summary into the text the command prints;
:func:`summary_json` into the strict-JSON object of ``--json``.
"""

from __future__ import annotations

import math
from pathlib import Path

from isp_jax.outputs import strict_json

__all__ = [
    "fit_summary",
    "posterior_summary",
    "apply_summary",
    "design_summary",
    "simulate_summary",
    "sweep_summary",
    "table_summary",
    "render_summary",
    "summary_json",
    "written_files",
]

#: the columns of the terms table, in order: key -> (heading, format)
TERM_COLUMNS = {
    "name": ("term", "{}"),
    "value": ("value", "{:+.4f}"),
    "stderr": ("stderr", "{:.4f}"),
    "median": ("median", "{:+.4f}"),
    "lo68": ("68% lo", "{:+.4f}"),
    "hi68": ("68% hi", "{:+.4f}"),
    "lo95": ("95% lo", "{:+.4f}"),
    "hi95": ("95% hi", "{:+.4f}"),
    "unit": ("unit", "{}"),
    "truth": ("truth", "{:+.4f}"),
    "difference_sigma": ("(value-truth)/stderr", "{:+.2f}"),
}


def written_files(out) -> list[str]:
    """The files in the result folder ``out`` (a folder) or ``[out]`` (a file); sorted."""
    path = Path(out)
    if path.is_dir():
        return sorted(str(p) for p in path.iterdir() if p.is_file())
    return [str(path)] if path.exists() else []


# ---------------------------------------------------------------- per command


def fit_summary(fit_json: dict, out=None) -> dict:
    """The summary of ``isp-jax fit`` from its ``fit.json`` (and the folder ``out``)."""
    source = (fit_json.get("input") or {}).get("path") or fit_json.get("source")
    steps = fit_json.get("iterations")
    status = f"converged after {steps} iterations"
    if not fit_json.get("converged"):
        status = f"did NOT converge ({fit_json.get('message')}; stopped after {steps})"
    setup = f", setup {fit_json['setup']}" if fit_json.get("setup") else ""
    summary = {
        "command": "fit",
        "headline": f"{fit_json.get('model')} model{setup}, input {source}: {status}",
        "terms": _fit_terms(fit_json),
        "statistics": _fit_statistics(fit_json),
        "verdict": _fit_verdict(fit_json),
        "notes": _fit_notes(fit_json),
    }
    if fit_json.get("selected_terms"):
        summary["selected_terms"] = list(fit_json["selected_terms"])
    return summary | _outputs(out, report="report.md")


def _fit_terms(fit_json: dict) -> list[dict]:
    truth = fit_json.get("truth") or {}
    values, differences = truth.get("truth_arcsec"), truth.get("difference_sigma") or {}
    rows = []
    for name, p in fit_json["parameters"].items():
        if not p["free"]:
            continue
        row = {"name": name, "value": p["value"], "stderr": p["stderr"], "unit": p["unit"]}
        if values is not None:
            row |= {"truth": values.get(name, 0.0), "difference_sigma": differences.get(name)}
        rows.append(row)
    return rows


def _fit_statistics(fit_json: dict) -> list[dict]:
    rows = []
    for key, label in (("sky_rms_arcsec", "sky RMS"), ("popn_sd_arcsec", "popn SD"),
                       ("loo_rms_arcsec", "leave-one-star-out RMS")):  # fmt: skip
        if fit_json.get(key) is not None:
            rows.append({"label": label, "value": fit_json[key], "unit": "arcsec"})
    if "n_stars" in fit_json:
        rows.append({"label": "stars fitted", "value": fit_json["n_stars"], "unit": ""})
    rows += _residual_rows(fit_json.get("residuals") or {}, ("before", "eta_only", "after"))
    if fit_json.get("residual_variance") is not None:
        rows.append({"label": "residual variance χ²/dof",
                     "value": fit_json["residual_variance"], "unit": ""})  # fmt: skip
    return rows


def _residual_rows(residuals: dict, stages: tuple[str, ...]) -> list[dict]:
    """One row per channel: the residual RMS at each stage (before, η-only, after)."""
    rows = []
    for channel, by_stage in residuals.items():
        values = {s: by_stage[s]["rms"] for s in stages if s in by_stage}
        unit = next(iter(by_stage.values())).get("unit", "arcsec") if by_stage else "arcsec"
        rows.append({"label": f"{channel} residual RMS", "values": values, "unit": unit})
    return rows


def _fit_verdict(fit_json: dict) -> dict | None:
    verdict = fit_json.get("verdict")
    if verdict is None:
        return None
    said = ((fit_json.get("identifiability") or {}).get("determined") or {}).get("text")
    return {"trusted": bool(verdict["trusted"] and fit_json.get("converged")),
            "reasons": list(verdict["reasons"]), "text": said}  # fmt: skip


def _is_harmonic(name: str) -> bool:
    # a smooth fit's summary only: the other commands' would import the kinds (20 modules)
    from isp_jax.kinds import MOUNTS
    from isp_jax.models.tpoint.harmonics import harmonic_term

    return any(harmonic_term(name, mount) is not None for mount in MOUNTS)


def _fit_notes(fit_json: dict) -> list[str]:
    notes = []
    fixed = {n: p["value"] for n, p in fit_json["parameters"].items() if not p["free"]}
    method = fit_json.get("sky_model")
    smooth = (method or {}).get("smooth")
    if smooth:  # hundreds of harmonics: counted, not listed (model.mod lists them)
        fixed = {n: v for n, v in fixed.items() if not _is_harmonic(n)}
        notes.append(f"{smooth['n_harmonics']} harmonics held at the sky model's posterior"
                     f" means (shrunk toward 0 by its prior; {smooth['effective_terms']:.1f}"
                     " effective terms)")  # fmt: skip
    if method:
        # a fit's summary only: the other commands' summaries need not import selection/
        from isp_jax.selection.auto import method_line

        notes.append(method_line(method))
    held = [f"{n} = {v:g} arcsec" for n, v in fixed.items() if v]
    zero = [n for n, v in fixed.items() if not v]
    if zero:
        held.append(f"{', '.join(zero)} at 0")
    if held:
        notes.append("held fixed (not fitted): " + "; ".join(held))
    notes += [f"dropped from the default free set (held at 0): {d['reason']}"
              for d in fit_json.get("dropped_terms") or ()]  # fmt: skip
    test = fit_json.get("lack_of_fit")
    if test is not None:  # repeated readings (isp_jax.fitting.lack_of_fit)
        noise = test.get("pure_error_noise_arcsec")
        said = f", their scatter estimates the noise at {noise:.3g} arcsec" if noise else ""
        notes.append(f"lack-of-fit test: F = {test['f']:.3g} on ({test['dof_lack_of_fit']}, "
                     f"{test['dof_pure_error']}) dof, p = {test['p_value']:.3g} "
                     f"({test['n_repeated_poses']} poses read repeatedly{said})")  # fmt: skip
    if fit_json.get("nested_loo_rms_arcsec") is not None:
        standard = fit_json.get("standard_loo_rms_arcsec")
        notes.append(
            f"out of sample: the selection redone without each star predicts it to "
            f"{fit_json['nested_loo_rms_arcsec']:.4g} arcsec RMS (nested LOO)"
            + ("" if standard is None else f", the standard terms to {standard:.4g} (LOO)")
        )
        if "paired_t" in fit_json:  # the paired test of the same stars' errors
            from isp_jax.selection.auto import within_noise_text

            notes += [n for n in [within_noise_text(fit_json)] if n]
    rejected = fit_json.get("rejected")
    if rejected:
        lines = ", ".join(str(s.get("line")) for s in rejected["stars"])
        which = f"{len(rejected['stars'])} star(s) (file lines {lines})" if lines else "no star"
        notes.append(f"rejected {which} beyond {rejected['k_sigma']:g} popn SD, then refitted")
    notes += list((fit_json.get("refresh") or {}).get("notes") or ())
    factor = fit_json.get("tpoint_sigma_factor")
    if factor:  # the one convention printed, the other named beside it
        notes.append(f"stderr: s² = χ²/dof (fit.json); TPOINT's sigmas (model.mod, s² = χ²/n) "
                     f"are {factor:.3g} times these")  # fmt: skip
    worst = (fit_json.get("worst_stars") or [])[:5]
    if worst:  # TPOINT's SLIST, the worst first (the report lists more)
        listed = ", ".join(f"star {s['star']}" + (f" (line {s['line']})" if s["line"] else "")
                           + f" {s['dr_arcsec']:.2f}" for s in worst)  # fmt: skip
        notes.append(f"worst stars (SLIST, dR arcsec): {listed}")
    candidates = fit_json.get("outlier_candidates") or []
    if candidates:
        notes.append(f"{len(candidates)} outlier candidate(s) beyond 3 popn SD (see the report)")
    truth = fit_json.get("truth")
    if truth:
        notes.append(f"truth from {truth.get('source')}")
    return notes


def posterior_summary(posterior_json: dict, out=None) -> dict:
    """The summary of ``isp-jax sample`` from its ``posterior.json``."""
    d = posterior_json["diagnostics"]
    trust = posterior_json.get("trust") or {}
    terms = [{"name": n, **{k: p.get(k) for k in ("median", "lo68", "hi68", "lo95", "hi95",
                                                   "unit")}}
             for n, p in posterior_json["parameters"].items()]  # fmt: skip
    stats = [{"label": "acceptance", "value": d.get("acceptance"), "unit": ""}]
    tau = d.get("tau") or []
    tau = [t for t in (tau.values() if isinstance(tau, dict) else tau) if _is_number(t)]
    if tau:
        stats.append({"label": "largest autocorrelation time tau", "value": max(tau),
                      "unit": "steps"})  # fmt: skip
    notes = []
    if posterior_json.get("non_gaussian"):
        notes.append("visibly non-Gaussian: " + ", ".join(posterior_json["non_gaussian"]))
    return {
        "command": "sample",
        "headline": f"{d.get('sampler')}: {d.get('n_steps')} steps x {d.get('n_chains')} "
        f"chains, {posterior_json.get('model')} model",
        "terms": terms,
        "statistics": stats,
        "verdict": {
            "trusted": bool(trust.get("trusted")),
            "reasons": [],
            "text": trust.get("text"),
        },  # fmt: skip
        "notes": notes,
    } | _outputs(out, report="report.md")


def apply_summary(apply_json: dict, out=None) -> dict:
    """The summary of ``isp-jax apply`` from its ``apply.json``."""
    stats = []
    for key, label in (("sky_rms_arcsec", "sky RMS"), ("popn_sd_arcsec", "popn SD")):
        if apply_json.get(key) is not None:
            stats.append({"label": label, "value": apply_json[key], "unit": "arcsec"})
    stats += _residual_rows(apply_json.get("residuals") or {}, ("before", "after"))
    return {
        "command": "apply",
        "headline": f"{apply_json.get('kind')} model {apply_json.get('model')} applied to "
        f"{apply_json.get('source')} ({apply_json.get('n_free')} terms, no refit)",
        "statistics": stats,
    } | _outputs(out, report="report.md")


def design_summary(design_json: dict, out=None) -> dict:
    """The summary of ``isp-jax design`` from its ``design.json``."""
    errors = design_json.get("predicted_stderr_arcsec") or {}
    terms = [{"name": n, "stderr": e, "unit": "arcsec"} for n, e in errors.items()]
    # like with like: each plan's largest term standard error, then each plan's largest
    # predicted error over the envelope
    plans = [("this plan", design_json)]
    plans += [(name, base) for name, base in (design_json.get("baselines") or {}).items() if base]
    stats = []
    rows = (
        ("largest term stderr", "predicted_stderr_arcsec"),
        ("largest predicted error over the envelope", "max_predicted_error_arcsec"),
    )
    for what, key in rows:
        for name, plan in plans:
            value = plan.get(key)
            if isinstance(value, dict):
                finite = [v for v in value.values() if v is not None]
                value = max(finite) if len(finite) == len(value) and finite else None
            stats.append({"label": f"{what}, {name} ({plan['n_poses']} poses)", "value": value,
                          "unit": "arcsec"})  # fmt: skip
    notes = []
    if design_json.get("n_check_poses"):
        notes.append(
            f"{design_json['n_check_poses']} of the poses are check poses, spread "
            "away from the others for the lack-of-fit test: read every pose twice"
        )
    return {
        "verdict": design_json.get("verdict"),
        "notes": notes,
        "command": "design",
        "headline": f"{design_json.get('criterion')}-optimal plan of {design_json.get('n_poses')} "
        f"poses, {design_json.get('model')} model, setup {design_json.get('setup')} "
        "(predicted standard errors below)",
        "terms": terms,
        "statistics": stats,
    } | _outputs(out, report="report.md")


def simulate_summary(info: dict, out=None) -> dict:
    """The summary of ``isp-jax simulate``: ``info`` has ``n_poses``, ``setup``, ``grid``,
    ``noise_arcsec``, ``seed`` and ``truth_arcsec``."""
    truth = info.get("truth_arcsec") or {}
    terms = [{"name": n, "truth": v, "unit": "arcsec"} for n, v in truth.items()]
    return {
        "command": "simulate",
        "headline": f"{info['n_poses']} SIMULATED poses of setup {info['setup']} (grid "
        f"{info['grid']}), noise {info['noise_arcsec']:g} arcsec, seed {info['seed']}",
        "terms": terms,
        "notes": [] if truth else ["every error term zero (an ideal gimbal)"],
    } | _outputs(out)


def sweep_summary(info: dict, out=None) -> dict:
    """The summary of ``isp-jax sweep``: ``info`` has ``quantity``, ``unit``, ``setup``,
    ``n_poses``, ``min`` and ``max``."""
    unit = info["unit"]
    return {
        "command": "sweep",
        "headline": f"{info['quantity']} over {info['n_poses']} poses of setup {info['setup']}",
        "statistics": [
            {"label": "minimum", "value": info["min"], "unit": unit},
            {"label": "maximum", "value": info["max"], "unit": unit},
        ],  # fmt: skip
    } | _outputs(out)


def table_summary(command: str, headline: str, statistics: list[dict], out=None,
                  notes=()) -> dict:  # fmt: skip
    """The summary of a command that writes one table (``predict``, ``correct``)."""
    return {"command": command, "headline": headline, "statistics": statistics,
            "notes": list(notes)} | _outputs(out)  # fmt: skip


def _outputs(out, report: str | None = None) -> dict:
    if out is None:
        return {}
    found = {"files": written_files(out)}
    if report is not None and (Path(out) / report).is_file():
        found["report"] = str(Path(out) / report)
    return found


# ---------------------------------------------------------------- rendering


def _cell(key: str, value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return TERM_COLUMNS[key][1].format(value)


def _terms_lines(rows: list[dict]) -> list[str]:
    keys = [k for k in TERM_COLUMNS if any(k in r for r in rows)]
    table = [[TERM_COLUMNS[k][0] for k in keys]]
    table += [[_cell(k, r.get(k)) for k in keys] for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(len(keys))]
    out = []
    for row in table:
        cells = [c.ljust(w) if k in ("name", "unit") else c.rjust(w)
                 for c, w, k in zip(row, widths, keys, strict=True)]  # fmt: skip
        out.append("  " + "  ".join(cells).rstrip())
    return out


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _number(value) -> str:
    if not _is_number(value):
        return "—" if value is None or isinstance(value, float) else str(value)
    return str(value) if isinstance(value, int) else f"{value:.4g}"


STAGE_NAMES = {"before": "before", "eta_only": "η-only", "after": "after"}


def _statistic(row: dict) -> str:
    if "values" in row:
        text = "   ".join(f"{STAGE_NAMES.get(k, k)} {_number(v)}" for k, v in row["values"].items())
        return f"{text} {row['unit']}"
    return f"{_number(row['value'])} {row['unit']}"


def _verdict_lines(verdict: dict) -> list[str]:
    if verdict["trusted"]:
        said = f" ({verdict['text']})" if verdict.get("text") else ""
        return [f"verdict: TRUSTED{said}"]
    lines = ["verdict: NOT TRUSTED"]
    lines += [f"  - {r}" for r in verdict.get("reasons") or []]
    if not verdict.get("reasons") and verdict.get("text"):
        lines.append(f"  - {verdict['text']}")
    return lines


def _files_lines(files: list[str]) -> list[str]:
    folders = {str(Path(f).parent) for f in files}
    if len(files) > 1 and len(folders) == 1:
        names = ", ".join(Path(f).name for f in files)
        return [f"files written to {folders.pop()}: {names}"]
    return [f"file written: {f}" for f in files]


def render_summary(summary: dict) -> str:
    """The text a command prints when it is done (module docstring for the keys)."""
    lines = [f"isp-jax {summary['command']}: {summary['headline']}"]
    if summary.get("terms"):
        lines += ["", *_terms_lines(summary["terms"])]
    if summary.get("statistics"):
        width = max(len(s["label"]) for s in summary["statistics"])
        lines.append("")
        lines += [f"  {s['label']:<{width}}  {_statistic(s)}".rstrip()
                  for s in summary["statistics"]]  # fmt: skip
    if summary.get("selected_terms"):
        lines += ["", f"selected terms (--terms auto): {', '.join(summary['selected_terms'])}"]
    if summary.get("notes"):
        lines += ["", *summary["notes"]]
    if summary.get("verdict"):
        lines += ["", *_verdict_lines(summary["verdict"])]
    if summary.get("files"):
        lines += ["", *_files_lines(summary["files"])]
    if summary.get("report"):
        lines.append(f"report: {summary['report']}")
    return "\n".join(lines)


def summary_json(summary: dict) -> dict:
    """``summary`` as strict JSON (non-finite numbers as ``null``)."""
    return strict_json(summary)
