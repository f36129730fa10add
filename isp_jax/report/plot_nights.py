"""The figure of a hierarchical model's nights (``isp-jax sample A.dat B.dat ...``):
matplotlib, Agg, PNG. Each night's terms beside the population's mean and spread
(:func:`plot_night_terms`); the fit's own figures are SVG (:mod:`isp_jax.report.plot_pointing`).
"""

from __future__ import annotations

from pathlib import Path

from isp_jax.report.plot_common import new_figure, save_png

__all__ = ["plot_night_terms"]


def plot_night_terms(result: dict, path) -> Path:
    """Each night's terms (median and 68 % interval) beside the population's mean, +-1 and
    +-2 spreads, one panel per term, arcsec. ``result``: the ``posterior.json`` of a
    hierarchical model (:func:`isp_jax.selection.hierarchical.posterior_json`; plain
    dicts, lists and numbers)."""
    terms = result["terms"]
    cols = min(4, len(terms))
    rows = -(-len(terms) // cols)
    fig = new_figure(2.6 * cols, 2.2 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, term in zip(axes, terms, strict=False):
        pop = result["population"][term]
        mu, tau = pop["mean"]["median"], pop["spread"]["median"]
        ax.axhspan(mu - 2 * tau, mu + 2 * tau, color="tab:blue", alpha=0.12, lw=0)
        ax.axhspan(mu - tau, mu + tau, color="tab:blue", alpha=0.22, lw=0)
        ax.axhline(mu, color="tab:blue", lw=1)
        for n, night in enumerate(result["nights"]):
            t = night["terms"][term]
            lo, hi = t["ci68"]
            ax.errorbar([n + 1], [t["median"]], yerr=[[t["median"] - lo], [hi - t["median"]]],
                        fmt="o", color="k", ms=3, capsize=2)  # fmt: skip
        ax.set_title(term, fontsize=9)
        ax.set_xlabel("night", fontsize=8)
        ax.set_ylabel("arcsec", fontsize=8)
        ax.set_xticks(range(1, len(result["nights"]) + 1))
    for ax in axes[len(terms) :]:
        ax.set_visible(False)
    fig.suptitle("each night's terms (68 %) and the population: mean, +-1 and +-2 spreads",
                 fontsize=9)  # fmt: skip
    return save_png(fig, path)
