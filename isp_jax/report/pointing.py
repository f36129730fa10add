"""Reports of a pointing fit: TPOINT-style coefficient table, statistics, outliers, sky plots.

They render what the fit's numbers hold (:class:`isp_jax.workflows.fit_json.PointingNumbers`)
and compute no statistic:

- :func:`coefficient_table`: term, value, sigma (arcsec) and meaning as Markdown,
  the layout of TPOINT's ``FIT`` listing;
- :func:`stats_markdown`: sky RMS and population SD with their definitions
  (:mod:`isp_jax.pointing.sky_statistics`);
- :func:`outliers_markdown`: the stars whose on-sky residual exceeds ``threshold``
  population SDs (3 by default);
- :func:`render_pointing`: all of it for one fit, with the figures of
  :mod:`isp_jax.report.plot_pointing` (SVG, drawn here), ``model.mod`` and
  ``model.katpoint``.

Azimuth is the true one, counted from North through East (East = 90 deg; TPOINT's
South = 0 is converted on reading), elevations in radians in and degrees on the
plots; residuals are on-sky arcsec (``dA cos E``, ``dE``, true minus model), a
positive ``dA`` pointing clockwise (North to East).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.katpoint import write_katpoint
from isp_jax.io.modfile import write_mod
from isp_jax.kinds import MOUNTS, get_kind, mount_of
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.models.tpoint.terms import lookup
from isp_jax.report.plot_pointing import (
    plot_residual_histogram,
    plot_residuals_vs_axes,
    plot_sky_residuals,
)

__all__ = [
    "render_pointing",
    "selection_markdown",
    "method_markdown",
    "coefficient_table",
    "stats_markdown",
    "slist_markdown",
    "outliers_markdown",
    "masked_lines_markdown",
    "refresh_markdown",
]


def _cell(x, fmt: str) -> str:
    return "n/a" if x is None or not np.isfinite(x) else format(float(x), fmt)


def coefficient_table(
    names: Sequence[str],
    values: Sequence[float],
    sigmas: Sequence[float] | None,
    *,
    meanings: dict[str, str] | None = None,
    unit: str = "arcsec",
    tpoint: Sequence[float] | None = None,
) -> str:
    """A Markdown table ``| # | term | value | sigma | meaning |`` (TPOINT ``FIT`` layout).

    ``sigmas`` may be ``None`` (not identifiable: no meaningful standard
    errors), then the column reads ``n/a``. ``tpoint``: TPOINT's sigmas of the same terms
    (the convention of ``model.mod``), a column beside this library's.
    """
    if meanings is None:
        meanings = {}
    meanings = {**_lookup_meanings(names), **meanings}
    sig = [None] * len(names) if sigmas is None else list(sigmas)
    tp = None if tpoint is None else list(tpoint)
    rows = [
        f"| {k + 1} | {name} | {_cell(v, '+.4f')} | {_cell(s, '.4f')} | "
        + ("" if tp is None else f"{_cell(tp[k], '.4f')} | ")
        + f"{meanings.get(name, '')} |"
        for k, (name, v, s) in enumerate(zip(names, values, sig, strict=True))
    ]
    extra = "" if tp is None else f" TPOINT sigma ({unit}) |"
    head = [f"| # | term | value ({unit}) | sigma ({unit}) |{extra} meaning |",
            "|---|---|---:|---:|" + ("---:|" if tp is not None else "") + "---|"]  # fmt: skip
    return "\n".join(head + rows) + "\n"


def _lookup_meanings(names, mount: str = "altaz") -> dict[str, str]:
    """Meanings of TPOINT names (standard or harmonic, either mount) from the term tables."""
    found = {}
    for name in names:
        for m in dict.fromkeys((mount, *MOUNTS)):
            try:
                found[name] = lookup(name, m).meaning
                break
            except InputError:
                continue
    return found


def stats_markdown(stats: dict) -> str:
    """Sky RMS and population SD (arcsec) of :func:`isp_jax.pointing.sky_stats`, defined."""
    n, m = stats["n_stars"], stats["n_terms"]
    return (
        f"- Sky RMS = {_cell(stats['sky_rms_arcsec'], '.3f')} arcsec: "
        f"sqrt(sum(r_A^2 + r_E^2) / n), n = {n} stars, r_A = dA cos E on the sky\n"
        f"- Popn SD = {_cell(stats['popn_sd_arcsec'], '.3f')} arcsec: "
        f"sqrt(sum(r_A^2 + r_E^2) / (n - m)), m = {m} terms\n"
    )


#: the stars the report's SLIST-style table lists (fit.json keeps the first SLIST_JSON)
SLIST_REPORT = 20


def slist_markdown(stars: list[dict], labels: tuple[str, str], *, n: int = SLIST_REPORT) -> str:
    """The worst ``n`` stars as a Markdown table (TPOINT's ``SLIST``, sorted)."""
    x, y = (label[0].upper() for label in labels)
    head = [f"## Worst stars (TPOINT's SLIST, sorted by dR; {min(n, len(stars))} of "
            f"{len(stars)}, all in residuals.csv)", "",
            f"| star | line | {labels[0]} (deg) | {labels[1]} (deg) | d{x} cos {y} (arcsec) | "
            f"d{y} (arcsec) | dR (arcsec) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    rows = [f"| {s['star']} | {'' if s['line'] is None else s['line']} | {s['x_deg']:.3f} | "
            f"{s['y_deg']:.3f} | {s['dx_arcsec']:+.2f} | {s['dy_arcsec']:+.2f} | "
            f"{s['dr_arcsec']:.2f} |" for s in stars[:n]]  # fmt: skip
    return "\n".join([*head, *rows]) + "\n"


def outliers_markdown(candidates: list[dict], *, threshold: float = 3.0) -> str:
    """The outlier candidates as a Markdown list (or a sentence saying there are none)."""
    if not candidates:
        return f"No star is more than {threshold:g} popn SD from the model.\n"
    items = [
        f"- star {c['index'] + 1}"
        + ("" if c["line"] is None else f" (line {c['line']})")
        + f": {c['residual_arcsec']:.3f} arcsec = {c['in_sd']:.1f} popn SD"
        for c in candidates
    ]
    return "\n".join([f"Outlier candidates (> {threshold:g} popn SD):", *items]) + "\n"


def _out_of_sample_text(selection: dict) -> str:
    nested = selection.get("nested_loo_rms_arcsec")
    if nested is None:
        return ""
    standard = selection.get("standard_loo_rms_arcsec")
    return (
        f" Out of sample, the selection redone without each star predicts that star to"
        f" {nested:.4f} arcsec RMS (nested LOO)"
        + ("" if standard is None else f", against {standard:.4f} for the standard terms (LOO)")
        + "."
    )


def selection_markdown(selection: dict) -> str:
    """The ``--terms auto`` selection path as a Markdown table (fit.json ``selection_path``),
    after a paragraph stating the candidates and the stopping rule
    (:mod:`isp_jax.selection.selection`)."""
    order = selection["selection_harmonic_order"]
    products = selection.get("selection_harmonic_products", False)
    count = selection.get("selection_n_candidates")
    harmonics = f"single-factor harmonics up to multiple {order}" + (
        " and two-factor products of an azimuth and an elevation harmonic (hour angle and"
        f" declination on an equatorial mount), each up to multiple {order} (such as HSCA5CE8)"
        if products
        else " (no two-factor products)"
    )
    if selection["selection_score"] == "loo":
        threshold = selection.get("selection_threshold_se", 0.0)
        score = "scored by the exact leave-one-star-out (LOO) RMS; " + (
            "an addition is kept only when it lowers the mean squared LOO error by more than"
            f" {threshold:g} paired standard error{'' if threshold == 1 else 's'} over the"
            " stars"
            if threshold > 0
            else "any lower LOO is kept"
        )
    else:
        score = f"scored by {selection['selection_score'].upper()}; any decrease is kept"
    head = [
        "Term selection: stepwise (forward, with backward elimination after each addition)"
        f" from the base {', '.join(selection['selection_base'])} over"
        + (f" {count} candidates:" if count else "")
        + f" the standard terms, {harmonics}; {score}."
        " The search minimised the score on these stars, so the chosen model's LOO RMS is an"
        " optimistic estimate of the next night's RMS." + _out_of_sample_text(selection),
        "",
        "| step | action | term | terms | LOO RMS (arcsec) | sky RMS (arcsec) |",
        "|---:|---|---|---:|---:|---:|",
    ]
    rows = [
        f"| {p['step']} | {p['action']} | {p['term']} | {p['n_terms']} | "
        f"{_cell(p['loo_rms_arcsec'], '.4f')} | {_cell(p['sky_rms_arcsec'], '.4f')} |"
        for p in selection["selection_path"]
    ]
    return "\n".join(head + rows) + "\n"


def masked_lines_markdown(block: dict) -> list[str]:
    """The report's line on the masked lines (:func:`masked_lines`), empty when none."""
    if not block["n"]:
        return []
    text = f"Masked lines (not fitted): {block['n']}"
    if block["lines"]:
        text += f"; stars on lines {', '.join(map(str, block['lines']))}"
    if block["unread"]:
        text += (f"; lines {', '.join(str(u['line']) for u in block['unread'])} masked with "
                 "no observation in them (values not finite numbers), not read")  # fmt: skip
    return [text + ".", ""]


def refresh_markdown(block: dict) -> list[str]:
    """The report's section of a refresh (:func:`refresh_block`)."""
    how = ("the model's other terms fitted with its covariance as a Gaussian prior (shrunk "
           "toward the carried model)" if block["prior"] else
           "the model's other terms held at its values")  # fmt: skip
    scale = block.get("prior_scale") or {}
    if scale.get("method") in ("integrated", "maximum likelihood"):  # the prior scaled by k
        lo, hi = scale["k_interval"]
        if scale["method"] == "integrated":  # k and s averaged over their posterior
            interval = f"{100 * scale['level']:.0f} % posterior"
            found = "their posterior means (in log) on this night's stars"
        else:
            interval = (f"{100 * scale['level']:.0f} % profile likelihood; searched"
                        f" {scale['k_bounds'][0]:g} to {scale['k_bounds'][1]:g}"
                        + (", at its bound" if scale["at_bound"] else ""))  # fmt: skip
            found = "by marginal likelihood on this night's stars"
        how = (f"the model's other terms fitted with its covariance times k = {scale['k']:.3g}"
               f" as a Gaussian prior, k the terms' drift since the model's night ({lo:.3g} to"
               f" {hi:.3g}, {interval}), the stars weighted by s = {scale['s']:.3g} arcsec;"
               f" k and s {found}")  # fmt: skip
    lines = ["## Refresh of a carried model", "",
             f"Refitted: {', '.join(block['refit'])}; {how}.", ""]  # fmt: skip
    carried = block.get("carried_harmonics")
    scaled = (carried or {}).get("persistence")
    if carried and scaled:  # a sky model's harmonics at their scale refitted on this night
        data = "the stars alone cannot tell it"
        if scaled["rho_data"] is not None:
            data = f"the stars alone {scaled['rho_data']:.2f} ± {scaled['rho_data_se']:.2f}"
        lines[-1:-1] = [f"Carried: {carried['n']} harmonics of a sky model, their persistence"
                        f" refitted: scale rho = {scaled['rho']:.2f} ± {scaled['rho_se']:.2f}"
                        f" (prior {scaled.get('prior_mean', 1.0):g} ± {scaled['prior_width']:g};"
                        f" {data}), held at the model's"
                        f" values times rho (RMS {carried['rms_arcsec']:.3g} arcsec)"
                        + ("; the standard terms moved with it, toward their values without"
                           " the harmonics at rho = 0" if scaled.get("standard_shift_arcsec")
                           else "")
                        + "; `--refit-harmonics hold` keeps the model's values.", ""]  # fmt: skip
    elif carried:  # a sky model's harmonics: held as they are, their uncertainty not carried
        lines[-1:-1] = [f"Carried: {carried['n']} harmonics of a sky model, held at the model's"
                        f" values (RMS {carried['rms_arcsec']:.3g} arcsec; shrunk posterior"
                        " means, their uncertainty not carried). A night's harmonics may not"
                        " persist to the next: compare this refresh with the standard terms'"
                        " (`isp-jax fit --from` a model of the standard terms).", ""]  # fmt: skip
    lines += [f"- {line}" for line in [*block["reasons"], *block["notes"]]]
    return [*lines, ""]


def _harmonics_map(p, out_dir) -> str | None:
    """``sky_harmonics.svg``: what a smooth model's harmonics add, on a grid over the sky
    and at the stars (:func:`isp_jax.workflows.fit_json.harmonics_map`; None without)."""
    if p.harmonics is None:
        return None
    h = p.harmonics
    panels = {"what the harmonics add (posterior mean), arcsec on the sky": (h.d_x, h.d_y)}
    plot_sky_residuals(h.az, h.el, panels, Path(out_dir) / "sky_harmonics.svg")
    return "sky_harmonics.svg"


def method_markdown(record: dict) -> str:
    """The chosen method of ``--terms auto|smooth|fdr`` and its out-of-sample scores."""
    lines = [f"Method asked: `--terms {record['method']}`; chosen: **{record['chosen']}**."]
    if record.get("smooth_weight") == 0.0:  # auto without evidence of harmonics
        lines.append(f"REML's test of harmonics beyond the standard terms: p ="
                     f" {record['structure_test']['p_value']:.3f}; no evidence of them, so the"
                     " sky model's weight is 0 and the model is the standard terms.")  # fmt: skip
    elif record.get("smooth_weight") is not None:
        lines.append(f"REML's test of harmonics beyond the standard terms: p ="
                     f" {record['structure_test']['p_value']:.3f}; the sky model's weight"
                     f" {record['smooth_weight']:.3f} (0 where the test does not reject at"
                     " 10 %, 1 where it does, ramped across the Monte Carlo interval of its"
                     " critical value;"
                     " between, its harmonics scaled by it and the standard terms fitted"
                     " given them).")  # fmt: skip
    if record.get("nested_loo_rms_arcsec") is not None:
        lines += ["", "| out of sample (arcsec RMS) | this method | standard terms |",
                  "|---|---:|---:|",
                  f"| nested leave-one-out (the whole procedure redone without each star) |"
                  f" {record['nested_loo_rms_arcsec']:.4f} |"
                  f" {record['standard_loo_rms_arcsec']:.4f} |",
                  f"| leave-block-out ({record['blocks']} blocks in observation order) |"
                  f" {record['leave_block_out_rms_arcsec']:.4f} |"
                  f" {record['standard_leave_block_out_rms_arcsec']:.4f} |", ""]  # fmt: skip
    smooth = record.get("smooth")
    if smooth:
        clipped = ", ".join(str(c["line"]) for c in smooth["clipped"]) or "none"
        lines.append(
            f"Regularised sky model: the standard terms unpenalised, {smooth['n_harmonics']}"
            " harmonics with prior variance tau^2 (1+nA)^-sA (1+nE)^-sE, by REML: sA ="
            f" {smooth['decay_azimuth']:g}, sE = {smooth['decay_elevation']:g}, tau ="
            f" {smooth['tau_arcsec']:.3f} arcsec, noise sigma = {smooth['sigma_arcsec']:.3f}"
            f" arcsec per coordinate; {smooth['effective_terms']:.1f} effective terms (the hat"
            f" matrix's trace); its LOO RMS {smooth['loo_rms_arcsec']:.4f} arcsec; the posterior"
            f" SD of the model on the sky at the stars (RMS over them)"
            f" {smooth['posterior_sd_at_stars_arcsec']:.3f} arcsec. Stars clipped"
            f" (beyond {smooth.get('clip_sigma', 3.5):.2f} sigma, file lines): {clipped}."
            " **The harmonics' coefficients are"
            " shrunk toward 0 by the prior**: they are posterior means, held in the fit of the"
            " standard terms and written to `model.mod` as TPOINT terms; their uncertainty is"
            " not in the fit's covariance (`model.json` holds the standard terms' only)."
        )
    return "\n".join(lines) + "\n"


def _is_harmonic(name: str, mount: str) -> bool:
    return harmonic_term(name, mount) is not None


def _katpoint_note(out_dir, p, fixed, run) -> str | None:
    """``model.katpoint`` (katpoint's ``PointingModel``, :mod:`isp_jax.io.katpoint`) of an
    alt-az model whose every term has a katpoint parameter; the report's line about it."""
    if p.katpoint_missing is None:
        return None
    if p.katpoint_missing:
        return (f"No `model.katpoint`: katpoint's PointingModel has no parameter for "
                f"{', '.join(p.katpoint_missing)}.")  # fmt: skip
    every = {**dict(zip(p.names, p.values, strict=True)), **dict(fixed)}
    header = {"source": Path(str(run.source)).name, "caption": run.caption}
    write_katpoint(out_dir / p.katpoint_file, list(every), list(every.values()), header)
    return "The model is also written as katpoint's PointingModel (P1...P22): `model.katpoint`."


def _figures(run, p, out_dir: Path) -> dict[str, str]:
    """The residual figures of a pointing fit (SVG): caption -> file name."""
    mount, masked, files = mount_of(run), np.asarray(run.masked, bool), {}
    az, el = np.asarray(run.obs_az), np.asarray(run.obs_el)
    if not mount.equatorial:
        plot_sky_residuals(az, el, {"before the fit (raw offsets)": p.before,
                                    "after the fit": p.after},
                           out_dir / "sky_residuals.svg", masked=masked)  # fmt: skip
        files["On-sky residuals before and after the fit (quiver), arcsec"] = "sky_residuals.svg"
    plot_residuals_vs_axes(az, el, *p.after, out_dir / "residuals_vs_axes.svg", masked=masked,
                           labels=mount.labels)  # fmt: skip
    plot_residual_histogram(*p.after, out_dir / "residual_histogram.svg", masked=masked)
    files["Residuals against both coordinates, arcsec"] = "residuals_vs_axes.svg"
    files["Histogram of the residuals, arcsec"] = "residual_histogram.svg"
    return files


def _coefficient_lines(problem, p, mount) -> list[str]:
    """The TPOINT-style coefficient table, its two sigma conventions and the held terms."""
    tpoint_kind = get_kind(problem.model).tpoint_names
    title = "TPOINT-style coefficients" + (
        "" if tpoint_kind else " (kinematic model mapped to TPOINT names, first order)"
    )
    lines = [f"## {title}", "",
             *coefficient_table(p.names, p.values, p.sigmas, tpoint=p.mod_sigmas).splitlines(),
             "", f"sigma: this library's standard error (s² = χ²/dof, as fit.json and the "
             f"terminal); TPOINT sigma: TPOINT's convention (s² = χ²/n, {p.sigma_factor:.3g} "
             f"times larger here), as model.mod carries.", ""]  # fmt: skip
    method = problem.info.sky_model
    shown = dict(problem.fixed)
    if method and method.get("smooth"):
        shown = {k: v for k, v in shown.items() if not _is_harmonic(k, mount.name)}
        lines += [f"Held: {len(problem.fixed) - len(shown)} harmonics at the sky model's"
                  " posterior means (shrunk; listed in `model.mod` and fit.json).", ""]  # fmt: skip
    if shown:
        lines += ["Fixed: " + ", ".join(f"{k} = {v:g} arcsec" for k, v in shown.items()), ""]
    lines += [*stats_markdown(p.stats).splitlines()]
    if p.loo_rms_arcsec is not None:
        lines += [f"- Leave-one-star-out RMS = {p.loo_rms_arcsec:.3f} arcsec (exact, from the "
                  "hat matrix)"]  # fmt: skip
    return lines


def render_pointing(out_dir, result, run, p) -> tuple[dict[str, str], list[str]]:
    """The figures, ``model.mod``, ``model.katpoint`` and report sections of a pointing-run
    fit from its numbers ``p`` (:class:`isp_jax.workflows.fit_json.PointingNumbers`).

    Returns ``(figure_files, markdown_lines)``. Writes into ``out_dir``:
    ``sky_residuals.svg`` (quiver maps before/after), ``residuals_vs_axes.svg``,
    ``residual_histogram.svg``, ``model.mod`` (:func:`isp_jax.io.modfile.write_mod`:
    TPOINT names, layout and sigma convention; fit.json keeps this library's standard
    errors) and ``model.katpoint`` where katpoint has every term.
    """
    out_dir, problem, mount = Path(out_dir), result.problem, mount_of(run)
    files = _figures(run, p, out_dir)
    order = problem.info.term_order if get_kind(problem.model).tpoint_names else None
    if p.mod_file:  # TPOINT's model files have no drift terms: model.json holds those
        write_mod(out_dir / p.mod_file, p.names, p.values, p.mod_sigmas, fixed=dict(problem.fixed),
                  caption=run.caption, n_obs=p.stats["n_stars"],
                  rms_arcsec=p.stats["sky_rms_arcsec"], order=order)  # fmt: skip
    katpoint_note = _katpoint_note(out_dir, p, problem.fixed, run)
    lines = _coefficient_lines(problem, p, mount)
    if p.drifts:
        lines += ["", f"No `model.mod`: TPOINT's model files have no drift terms"
                  f" ({', '.join(p.drifts)}); `model.json` holds the model.", ""]  # fmt: skip
    else:
        lines += ["", "The model is also written as a TPOINT model file: `model.mod`.", ""]
    if katpoint_note:
        lines += [katpoint_note, ""]
    lines += [*outliers_markdown(p.outliers).splitlines(), ""]
    lines += masked_lines_markdown(p.masked)
    lines += [*slist_markdown(p.stars, mount.labels).splitlines(), ""]
    if p.refresh is not None:
        lines += refresh_markdown(p.refresh)
    method = problem.info.sky_model
    if method:
        lines += [f"## Pointing model by method (--terms {method['method']})", "",
                  *method_markdown(method).splitlines(), ""]  # fmt: skip
        chart = _harmonics_map(p, out_dir)
        if chart:
            files["What the sky model's harmonics add, over the sky (quiver), arcsec"] = chart
    selection = problem.info.selection
    if selection:
        lines += ["## Term selection (--terms auto)", "",
                  *selection_markdown(selection).splitlines(), ""]  # fmt: skip
    rejected = problem.info.rejected
    if rejected:
        lines += [
            f"## Rejected stars (> {rejected['k_sigma']:g} popn SD, masked and refitted)", "",
            *outliers_markdown(rejected["stars"], threshold=rejected["k_sigma"]).splitlines(),
            "",
        ]  # fmt: skip
    return files, lines
