"""The Bayesian uncertainty report: corner and trace plots, predictive band, Markdown/HTML.

Figures are matplotlib (Agg). The corner plot is drawn here rather than with
the ``corner`` package: corner is small but not a dependency of the project,
and once ArviZ is installed it imports it eagerly (a slow import); ours also overlays
the least-squares (Laplace) Gaussian, the comparison this report is about.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from isp_jax.bayes.diagnostics import MIN_TAU_MULTIPLE
from isp_jax.outputs import atomic_write_text
from isp_jax.report.fit_report import fmt
from isp_jax.report.html import markdown_to_html
from isp_jax.report.plot_common import new_figure, save_png

__all__ = [
    "plot_corner",
    "plot_trace",
    "plot_predictive",
    "render_markdown",
    "write_posterior_report",
    "MAX_CORNER",
]

MAX_CORNER = 10  # parameters in the corner plot (the first ones; the table has all)
_MAX_TRACE_WALKERS = 16


def _levels(h: np.ndarray, masses=(0.95, 0.68)) -> list[float]:
    """Histogram heights enclosing the given probability masses (highest density)."""
    flat = np.sort(h.ravel())[::-1]
    cum = np.cumsum(flat) / max(flat.sum(), 1e-300)
    levels = [flat[min(np.searchsorted(cum, m), flat.size - 1)] for m in masses]
    return sorted(set(float(v) for v in levels if v > 0))


def _laplace_ellipse(ax, center, cov2, n_sigma_mass=(0.68, 0.95)):
    """The Laplace approximation's 68% / 95% ellipses (chi² with 2 dof)."""
    lam, vec = np.linalg.eigh(cov2)
    t = np.linspace(0, 2 * np.pi, 100)
    for mass in n_sigma_mass:
        r = math.sqrt(-2.0 * math.log(1.0 - mass))
        pts = center[:, None] + vec @ (
            r * np.sqrt(np.maximum(lam, 0))[:, None] * [np.cos(t), np.sin(t)]
        )
        ax.plot(pts[0], pts[1], color="tab:red", lw=0.8, ls="--")


def _diag_panel(ax, x, q, laplace_sd, center):
    ax.hist(x, bins=40, density=True, color="0.6", histtype="stepfilled")
    for k, ls in (("lo68", "--"), ("median", "-"), ("hi68", "--")):
        ax.axvline(q[k], color="k", lw=0.8, ls=ls)
    if np.isfinite(laplace_sd) and laplace_sd > 0:
        grid = np.linspace(*ax.get_xlim(), 200)
        pdf = np.exp(-0.5 * ((grid - center) / laplace_sd) ** 2) / (
            laplace_sd * math.sqrt(2 * np.pi)
        )
        ax.plot(grid, pdf, color="tab:red", lw=0.9, ls="--")
    ax.set_yticks([])


def _pair_panel(ax, x, y, lap_center=None, lap_cov=None):
    h, xe, ye = np.histogram2d(x, y, bins=30)
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    ax.plot(x[:: max(1, x.size // 2000)], y[:: max(1, y.size // 2000)], ".", ms=1, color="0.75")
    levels = _levels(h)
    if len(levels) >= 1 and levels[-1] < h.max():
        ax.contour(xc, yc, h.T, levels=levels + [h.max()], colors="k", linewidths=0.8)
    if lap_cov is not None:  # over the posterior's own limits: a wide Laplace is clipped
        xlim, ylim = ax.get_xlim(), ax.get_ylim()
        _laplace_ellipse(ax, lap_center, lap_cov)
        ax.set_xlim(xlim)
        ax.set_ylim(ylim)


def plot_corner(posterior, path) -> Path:
    """Corner plot: marginals (median and 68% lines) and pairs (68/95% contours), with the
    least-squares Laplace Gaussian (red dashed) over it; the first ``MAX_CORNER`` parameters."""
    n = min(len(posterior.names), MAX_CORNER)
    s, q = posterior.samples, posterior.quantiles
    lap_c, lap_cov = posterior.laplace_center, posterior.laplace_covariance
    fig = new_figure(1.7 * n + 1, 1.7 * n + 1)
    axes = fig.subplots(n, n, squeeze=False)
    for i in range(n):
        for j in range(n):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                _diag_panel(
                    ax,
                    s[:, i],
                    {k: v[i] for k, v in q.items()},
                    posterior.laplace_stderr[i],
                    lap_c[i],
                )
            else:
                cov2 = None if lap_cov is None else lap_cov[np.ix_([j, i], [j, i])]
                _pair_panel(ax, s[:, j], s[:, i], lap_c[[j, i]], cov2)
            ax.tick_params(labelsize=6)
            if i == n - 1:
                ax.set_xlabel(f"{posterior.names[j]} [{posterior.units[j]}]", fontsize=7)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(f"{posterior.names[i]} [{posterior.units[i]}]", fontsize=7)
            elif j > 0:
                ax.set_yticklabels([])
    more = f" (first {n} of {len(posterior.names)})" if n < len(posterior.names) else ""
    fig.suptitle(f"Posterior{more}; red dashed: least-squares (Laplace) Gaussian", fontsize=9)
    return save_png(fig, path)


def plot_trace(posterior, path) -> Path:
    """Trace of every parameter for up to 16 walkers (chains); burn-in shaded."""
    chain, n_burn = posterior.chain, posterior.n_burn
    n_steps, n_chains, ndim = chain.shape
    show = np.linspace(0, n_chains - 1, min(n_chains, _MAX_TRACE_WALKERS)).round().astype(int)
    fig = new_figure(8, 1.1 * ndim + 0.8)
    axes = fig.subplots(ndim, 1, sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(chain[:, show, i], lw=0.4, alpha=0.6)
        if n_burn:
            ax.axvspan(0, n_burn, color="0.85", zorder=0)
        ax.set_ylabel(f"{posterior.names[i]}\n[{posterior.units[i]}]", fontsize=6)
        ax.tick_params(labelsize=6)
    axes[-1, 0].set_xlabel("step" + (" (grey: burn-in, discarded)" if n_burn else ""))
    fig.suptitle(
        f"Trace of {len(show)} of {n_chains} {posterior.meta.get('sampler', '')} chains", fontsize=9
    )
    return save_png(fig, path)


#: how each band of :data:`isp_jax.bayes.predictive.BANDS` is drawn: label, opacity
_BAND_STYLE = {
    "predictive_95": ("predictive 95% (with noise)", 0.25),
    "predictive_68": ("predictive 68%", 0.35),
    "calibration_95": ("calibration 95% (draws of θ)", 0.6),
}


def plot_predictive(band, path) -> Path:
    """Posterior predictive band of the compensated residual over the grid, per channel
    (:func:`isp_jax.bayes.predictive.predictive_band`)."""
    names = list(band.channels)
    fig = new_figure(8, 2.4 * len(names) + 0.6)
    axes = fig.subplots(len(names), 1, squeeze=False)
    for ax, ch in zip(axes[:, 0], names, strict=True):
        channel = band.channels[ch]
        x = np.arange(channel.observed.size)
        for key, (label, alpha) in _BAND_STYLE.items():
            ax.fill_between(x, *channel.bands[key], step="mid", alpha=alpha, lw=0, label=label)
        ax.plot(x, channel.observed, "k.", ms=3, label="residual at the median")
        ax.axhline(0, color="0.4", lw=0.6)
        ax.set_ylabel(f"{ch} residual [{band.unit}]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6, ncol=2, loc="upper right")
    axes[-1, 0].set_xlabel("pose (grid order)")
    fig.suptitle("Compensated residual (observed - model) under the posterior", fontsize=9)
    return save_png(fig, path)


# ---------------------------------------------------------------- Markdown


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _sig(x, digits: int = 3) -> str:
    """``x`` to ``digits`` significant figures, or an em dash when missing / not finite."""
    if x is None or not math.isfinite(float(x)):
        return "—"
    return f"{float(x):.{digits}g}"


def _parameter_rows(posterior) -> list[list[str]]:
    rows = []
    for name, r in posterior.summary().items():
        shape = posterior.shape[name]
        verdict = "non-Gaussian" if shape.non_gaussian else "Gaussian"
        rows.append([
            f"`{name}`", r["unit"], fmt(r["median"], 3),
            f"[{fmt(r['lo68'], 3)}, {fmt(r['hi68'], 3)}]",
            f"[{fmt(r['lo95'], 3)}, {fmt(r['hi95'], 3)}]",
            _sig(r["sd"]), _sig(r["laplace_stderr"]),
            _sig(shape.width_vs_laplace), verdict,
        ])  # fmt: skip
    return rows


def _verdict_section(posterior) -> list[str]:
    """The verdict: the chain's convergence and prior dominance (``Posterior.trust_text``)."""
    text = posterior.trust_text()
    if posterior.diagnostics.converged and not posterior.prior_dominated:
        return ["## Verdict", "", text, ""]
    head, _, rest = text.partition(": " if not posterior.diagnostics.converged else ", but ")
    if posterior.diagnostics.converged:
        return ["## Verdict", "", f"**Caveat: the prior sets widths.** {head}, but {rest}", ""]
    return ["## Verdict", "", f"**{head}.** {rest[:1].upper()}{rest[1:]}", ""]


def _comparison_section(posterior) -> list[str]:
    """Posterior vs least squares, in words: where they differ and why it matters."""
    out = ["## Posterior against least squares", ""]
    shape = posterior.shape
    odd = {n: c.non_gaussian for n, c in shape.items() if c.non_gaussian}
    apart = [n for n, c in shape.items() if c.laplace_disagrees]
    prior = [n for n, c in shape.items() if c.prior_dominated]
    if odd:
        out.append(
            "**The posterior is visibly non-Gaussian** for "
            f"{len(odd)} of {len(shape)} parameters: quote the credible intervals, "
            "not the least-squares ±σ, for these:"
        )
        out += [f"- `{n}`: {', '.join(r)}" for n, r in odd.items()] + [""]
    else:
        out += [
            "The posterior is close to Gaussian for every parameter (skewness, kurtosis, "
            "tail and symmetry checks pass).",
            "",
        ]
    if apart:
        out.append(
            "The 68% width differs from the least-squares (Laplace) ±1σ by more than "
            "20%, or the least squares cannot give an error at all, for: "
            + ", ".join(f"`{n}`" for n in apart)
            + "."
        )
    else:
        out.append("The 68% widths agree with the least-squares (Laplace) ±1σ within 20%.")
    if prior:
        out.append(
            "The prior, not the data, sets the width of: "
            + ", ".join(f"`{n}`" for n in prior)
            + " (posterior sd above half the prior sd): the grid does not identify them."
        )
    return out + [""]


def _ensemble(d) -> str:
    if "moves" in d.extra:
        return f"{d.extra['moves']} moves, {d.extra['n_walkers']} walkers"
    return f"{d.n_chains} chains, {d.extra.get('n_warmup', 0)} warm-up steps each"


def _diagnostics_section(posterior) -> list[str]:
    d = posterior.diagnostics
    rows = [[f"`{n}`", _sig(d.tau[n]), _sig(d.n_eff[n], 4), fmt(d.rhat[n], 3)]
            for n in posterior.names]  # fmt: skip
    lines = [
        "## Diagnostics", "",
        f"- sampler: {d.sampler}, {_ensemble(d)}",
        f"- steps: {d.n_steps} ({d.n_burn} burn-in discarded); samples kept: "
        f"{posterior.samples.shape[0]}",
        f"- acceptance fraction: {d.acceptance:.3f}",
        f"- longest autocorrelation time τ: {d.tau_max:.1f} steps; the chain after burn-in is "
        f"{d.length_in_tau:.0f} τ long ({MIN_TAU_MULTIPLE} τ needed)",
    ]  # fmt: skip
    if "divergences" in d.extra:
        lines.append(f"- NUTS divergences: {d.extra['divergences']}")
    if "wall_s" in d.extra:
        lines.append(f"- sampling time: {d.extra['wall_s']:.1f} s")
    return lines + [""] + _table(["parameter", "τ [steps]", "n_eff", "split R-hat"], rows)


def _priors_section(posterior) -> list[str]:
    lines = ["## Priors", ""]
    lines += [
        f"- `{n}`: {p.describe()} {u}"
        for n, p, u in zip(posterior.names, posterior.priors, posterior.units, strict=True)
    ]
    noise = posterior.meta.get("noise", "known")
    said = "sampled per channel (`sigma_<channel>`)" if noise == "sampled" else "known (data sigma)"
    lines.append(f"- noise: {said}")
    return lines + [""]


def _input_section(posterior, provenance: dict) -> list[str]:
    p = posterior.problem
    lines = ["## Input", ""]
    lines += [f"- {k}: {v}" for k, v in provenance.items()]
    lines += [
        f"- model: `{p.model}`; free terms: {len(p.names)}; residuals used: {p.n_used}",
        f"- start: {posterior.meta.get('start', '')}; seed {posterior.meta.get('seed', '')}",
    ]
    if p.fixed:
        lines.append("- fixed: " + ", ".join(f"`{k}` = {v:g}" for k, v in p.fixed.items()))
    return lines + [""]


def render_markdown(posterior, figure_files: dict[str, str], provenance: dict | None = None) -> str:
    """The report as Markdown; ``figure_files`` maps a caption to a file next to it."""
    header = ["parameter", "unit", "median", "68% interval", "95% interval", "posterior sd",
              "least-squares ±1σ", "68% width / LS σ", "shape"]  # fmt: skip
    lines = ["# Bayesian uncertainty report", ""]
    lines += _verdict_section(posterior)
    lines += [
        "## Parameters",
        "",
        "Median and central 68% / 95% credible intervals of each "
        "term in its unit, beside the least-squares (Laplace) standard error.",
        "",
    ]
    lines += _table(header, _parameter_rows(posterior))
    lines += _comparison_section(posterior) + _diagnostics_section(posterior)
    lines += _priors_section(posterior) + _input_section(posterior, dict(provenance or {}))
    lines += ["## Figures", ""]
    lines += [f"![{caption}]({name})" for caption, name in figure_files.items()]
    return "\n".join(lines) + "\n"


FIGURES = {
    "corner.png": ("Corner plot: posterior marginals and pairs", plot_corner),
    "trace.png": ("Trace plots (burn-in shaded)", plot_trace),
}
PREDICTIVE = ("predictive.png", "Posterior predictive band of the compensated residual")


def write_posterior_report(posterior, out_dir, provenance: dict | None = None, *,
                           predictive) -> dict[str, Path]:  # fmt: skip
    """Write ``corner.png``, ``trace.png``, ``predictive.png`` (the band ``predictive``,
    :func:`isp_jax.bayes.predictive.predictive_band`), ``report.md`` and ``report.html``
    into ``out_dir`` (each atomically); returns name -> path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files, captions = {}, {}
    for name, (caption, plot) in FIGURES.items():
        files[name] = plot(posterior, out_dir / name)
        captions[caption] = name
    name, caption = PREDICTIVE
    files[name] = plot_predictive(predictive, out_dir / name)
    captions[caption] = name
    markdown = render_markdown(posterior, captions, provenance)
    atomic_write_text(out_dir / "report.md", markdown)
    atomic_write_text(
        out_dir / "report.html",
        markdown_to_html(markdown, title="isp-jax Bayesian uncertainty report", base_dir=out_dir),
    )
    return files | {"report.md": out_dir / "report.md", "report.html": out_dir / "report.html"}
