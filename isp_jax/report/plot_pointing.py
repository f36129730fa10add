"""Figures of a pointing run: on-sky residuals of the stars, matplotlib, Agg, PNG files.

- :func:`plot_sky_residuals`: residual arrows on a polar sky map (zenith in the
  centre, horizon at the rim, North up, East right, azimuth increasing clockwise: the
  sky seen from above, as a map), one panel per stage (before and after the fit), each
  with its arrow key;
- :func:`plot_residuals_vs_axes`: the residuals of both channels against both
  coordinates;
- :func:`plot_residual_histogram`: the histogram of the residuals of both channels;
- :func:`plot_night_terms`: a hierarchical model's nights: each night's terms beside the
  population's mean and spread.

Azimuth is the true one, counted from North through East (East = 90°), elevations in
radians in and degrees on the plots; residuals are on-sky arcsec (``dA cos E``, ``dE``,
true minus model), a positive ``dA`` pointing clockwise (North to East).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.plot_common import fixed_layout_fits, new_figure, save_png

__all__ = ["plot_sky_residuals", "plot_residuals_vs_axes", "plot_residual_histogram",
           "plot_night_terms"]  # fmt: skip


def _sky_xy(az_rad, el_rad):
    """Polar sky map: radius = zenith distance (deg), North up, azimuth clockwise."""
    zd = 90.0 - np.degrees(el_rad)
    return zd * np.sin(az_rad), zd * np.cos(az_rad)


def _arrows(az_rad, r_az, r_el):
    """On-sky residual -> map direction: +A along the circle, +E toward the zenith."""
    u = r_az * np.cos(az_rad) - r_el * np.sin(az_rad)
    v = -r_az * np.sin(az_rad) - r_el * np.cos(az_rad)
    return u, v


def _sky_frame(ax, title: str) -> None:
    for zd in (30, 60, 90):
        ring = np.linspace(0, 2 * np.pi, 181)
        ax.plot(zd * np.sin(ring), zd * np.cos(ring), color="0.8", lw=0.7)
        ax.text(zd * 0.71, zd * 0.71, f"{90 - zd}°", fontsize=7, color="0.5")
    for label, (x, y) in {"N": (0, 95), "E": (95, 0), "S": (0, -95), "W": (-95, 0)}.items():
        ax.text(x, y, label, ha="center", va="center", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlim(-100, 100)
    ax.set_ylim(-100, 100)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)


def _nice(x: float) -> float:
    """A round arrow-key length (1, 2 or 5 times a power of ten) not above ``x``."""
    power = 10.0 ** np.floor(np.log10(x))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= x) * power)


def _panel(ax, title, x, y, az, residual, skip, biggest) -> None:
    _sky_frame(ax, title)
    u, v = _arrows(az, np.asarray(residual[0]), np.asarray(residual[1]))
    q = ax.quiver(x[~skip], y[~skip], u[~skip], v[~skip], angles="xy",
                  scale_units="xy", scale=biggest / 20.0, width=0.004)  # fmt: skip
    ax.plot(x[skip], y[skip], "x", color="0.6", ms=4)
    key = _nice(biggest / 2.0)
    ax.quiverkey(q, 0.82, 0.04, key, f"{key:g} arcsec", labelpos="E", fontproperties={"size": 8})


def plot_sky_residuals(
    az_rad,
    el_rad,
    panels: dict[str, tuple[np.ndarray, np.ndarray]],
    path,
    *,
    masked=None,
    same_scale: bool = False,
) -> Path:
    """Residual arrows on the sky, one panel per entry of ``panels``.

    Args:
        az_rad, el_rad: observed azimuth (North = 0, East = 90) and elevation of
            each star, radians.
        panels: title -> ``(r_az_arcsec, r_el_arcsec)``, the on-sky residuals
            (``dA cos E`` and ``dE``), e.g. ``{"before fit": ..., "after fit": ...}``.
        path: the PNG to write.
        masked: stars not fitted, drawn as grey crosses.
        same_scale: one arrow scale for all panels; by default each panel is
            scaled to its largest arrow (the key in its corner gives the scale),
            so that the residuals after a good fit stay visible.
    """
    az, el = np.asarray(az_rad), np.asarray(el_rad)
    x, y = _sky_xy(az, el)
    skip = np.zeros(az.shape, bool) if masked is None else np.asarray(masked, bool)
    sizes = {t: float(np.nanmax(np.hypot(*p)[~skip], initial=0.0)) for t, p in panels.items()}
    overall = max(sizes.values())
    fig = new_figure(5 * len(panels), 5, margins_in=(0.05, 0.05, 0.05, 0.3), spacing=(0.04, 0))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (title, residual) in zip(axes[0], panels.items(), strict=True):
        biggest = (overall if same_scale else sizes[title]) or 1.0
        _panel(ax, title, x, y, az, residual, skip, biggest)
    return save_png(fig, path)


# ---------------------------------------------------------------- residual plots


def plot_residuals_vs_axes(x_rad, y_rad, r_x, r_y, path, *, masked=None,
                           labels=("azimuth", "elevation")) -> Path:  # fmt: skip
    """Residuals (on sky, arcsec) of both channels against both coordinates: a 2 x 2 grid.

    ``labels`` name the coordinates (``("hour angle", "declination")`` for an
    equatorial run, whose hour angle is plotted in hours, as TPOINT shows it; every other
    coordinate in degrees).
    """
    skip = np.zeros(np.shape(x_rad), bool) if masked is None else np.asarray(masked, bool)
    x_deg, y_deg = np.degrees(x_rad), np.degrees(y_rad)
    hours = labels[0] == "hour angle"
    x_unit = "h" if hours else "deg"
    x_deg = x_deg / 15.0 if hours else x_deg
    fig = new_figure(10, 7, margins_in=(0.7, 0.12, 0.5, 0.12), spacing=(0.12, 0.24))
    axes = fig.subplots(2, 2, sharey="row")
    for row, (res, name) in enumerate(((r_x, f"d{labels[0][0].upper()} cos {labels[1][0].upper()}"),
                                       (r_y, f"d{labels[1][0].upper()}"))):  # fmt: skip
        for col, (coord, label, unit) in enumerate(((x_deg, labels[0], x_unit),
                                                    (y_deg, labels[1], "deg"))):  # fmt: skip
            ax = axes[row, col]
            ax.axhline(0.0, color="0.7", lw=0.8)
            ax.plot(coord[~skip], np.asarray(res)[~skip], ".", ms=5)
            ax.plot(coord[skip], np.asarray(res)[skip], "x", color="0.6", ms=4)
            ax.set_xlabel(f"{label} ({unit})")
            ax.set_ylabel(f"{name} (arcsec)")
    fixed_layout_fits(fig)
    return save_png(fig, path)


def plot_residual_histogram(r_x, r_y, path, *, masked=None) -> Path:
    """Histogram of the on-sky residuals of both channels (fitted stars only), arcsec."""
    skip = np.zeros(np.shape(r_x), bool) if masked is None else np.asarray(masked, bool)
    fig = new_figure(6, 4, margins_in=(0.62, 0.12, 0.5, 0.12))
    ax = fig.add_subplot()
    both = np.concatenate([np.asarray(r_x)[~skip], np.asarray(r_y)[~skip]])
    bins = np.histogram_bin_edges(both, bins="auto") if both.size else 10
    ax.hist(np.asarray(r_x)[~skip], bins=bins, alpha=0.6, label="first coordinate (on sky)")
    ax.hist(np.asarray(r_y)[~skip], bins=bins, alpha=0.6, label="second coordinate")
    ax.set_xlabel("residual (arcsec)")
    ax.set_ylabel("stars")
    ax.legend(fontsize=8)
    fixed_layout_fits(fig)
    return save_png(fig, path)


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
