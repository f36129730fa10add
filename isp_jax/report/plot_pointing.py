"""Figures of a pointing run: on-sky residuals of the stars, SVG files
(:mod:`isp_jax.report.svg`: numpy and the standard library, drawn in the command's process).

- :func:`plot_sky_residuals`: residual arrows on a polar sky map (zenith in the
  centre, horizon at the rim, North up, East right, azimuth increasing clockwise: the
  sky seen from above, as a map), one panel per stage (before and after the fit), each
  with its arrow key;
- :func:`plot_residuals_vs_axes`: the residuals of both channels against both
  coordinates;
- :func:`plot_residual_histogram`: the histogram of the residuals of both channels.

Masked stars (not fitted) are hollow grey rings. Azimuth is the true one, counted from
North through East (East = 90°), elevations in radians in and degrees on the plots;
residuals are on-sky arcsec (``dA cos E``, ``dE``, true minus model), a positive ``dA``
pointing clockwise (North to East).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.svg import Figure, sky_frame
from isp_jax.report.svg_scales import BLUE, GREY, ORANGE, data_range, nice_ticks

__all__ = ["plot_sky_residuals", "plot_residuals_vs_axes", "plot_residual_histogram"]

#: a sky panel's side and the room around it, px
_SKY, _GAP, _TOP, _BOTTOM = 460.0, 40.0, 46.0, 40.0


def _sky_xy(az_rad, el_rad):
    """Polar sky map: radius = zenith distance (deg), North up, azimuth clockwise."""
    zd = 90.0 - np.degrees(el_rad)
    return zd * np.sin(az_rad), zd * np.cos(az_rad)


def _arrows(az_rad, r_az, r_el):
    """On-sky residual -> map direction: +A along the circle, +E toward the zenith."""
    u = r_az * np.cos(az_rad) - r_el * np.sin(az_rad)
    v = -r_az * np.sin(az_rad) - r_el * np.cos(az_rad)
    return u, v


def _nice(x: float) -> float:
    """A round arrow-key length (1, 2 or 5 times a power of ten) not above ``x``."""
    power = 10.0 ** np.floor(np.log10(x))
    return float(max(m for m in (1.0, 2.0, 5.0) if m * power <= x) * power)


def _sky_panel(panel, title, x, y, az, residual, skip, biggest) -> None:
    """One stage's arrows: the largest ``biggest`` arcsec drawn 20 map degrees long (a
    tenth of the map), with a key of a round length in the lower right corner."""
    sky_frame(panel, title)
    scale = 20.0 / biggest
    u, v = _arrows(az, np.asarray(residual[0], float), np.asarray(residual[1], float))
    panel.arrows(x[~skip], y[~skip], scale * u[~skip], scale * v[~skip])
    panel.markers(x[skip], y[skip], fill=GREY, hollow=True)
    key = _nice(biggest / 2.0)
    panel.arrows([58.0], [-108.0], [scale * key], [0.0])
    panel.text(62.0 + scale * key, -108.0, f"{key:g} arcsec", size=12, anchor="start")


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
        path: the SVG to write.
        masked: stars not fitted, drawn as hollow grey rings.
        same_scale: one arrow scale for all panels; by default each panel is
            scaled to its largest arrow (the key in its corner gives the scale),
            so that the residuals after a good fit stay visible.
    """
    az, el = np.asarray(az_rad, float), np.asarray(el_rad, float)
    x, y = _sky_xy(az, el)
    skip = np.zeros(az.shape, bool) if masked is None else np.asarray(masked, bool)
    sizes = {t: float(np.nanmax(np.hypot(*p)[~skip], initial=0.0)) for t, p in panels.items()}
    overall = max(sizes.values())
    fig = Figure(len(panels) * (_SKY + _GAP), _TOP + _SKY + _BOTTOM)
    for k, (title, residual) in enumerate(panels.items()):
        panel = fig.panel(_GAP / 2 + k * (_SKY + _GAP), _TOP, _SKY, _SKY, (-100, 100), (-100, 100))
        biggest = (overall if same_scale else sizes[title]) or 1.0
        _sky_panel(panel, title, x, y, az, residual, skip, biggest)
    return fig.save(path)


# ---------------------------------------------------------------- residual plots

#: the residuals-against-coordinates grid: margins (left, top) and a panel's size, px
_LEFT, _HEAD, _WIDTH, _HEIGHT, _WSPACE, _HSPACE = 92.0, 16.0, 560.0, 330.0, 60.0, 80.0


def _scatter(panel, coord, res, skip) -> None:
    panel.hline(0.0)
    panel.markers(coord[~skip], res[~skip], fill=BLUE)
    panel.markers(coord[skip], res[skip], fill=GREY, hollow=True)


def plot_residuals_vs_axes(x_rad, y_rad, r_x, r_y, path, *, masked=None,
                           labels=("azimuth", "elevation")) -> Path:  # fmt: skip
    """Residuals (on sky, arcsec) of both channels against both coordinates: a 2 x 2 grid,
    each row's residual axis shared (labelled at the left).

    ``labels`` name the coordinates (``("hour angle", "declination")`` for an
    equatorial run, whose hour angle is plotted in hours, as TPOINT shows it; every other
    coordinate in degrees).
    """
    skip = np.zeros(np.shape(x_rad), bool) if masked is None else np.asarray(masked, bool)
    hours = labels[0] == "hour angle"
    x_deg = np.degrees(np.asarray(x_rad, float)) / (15.0 if hours else 1.0)
    columns = ((x_deg, labels[0], "h" if hours else "deg"),
               (np.degrees(np.asarray(y_rad, float)), labels[1], "deg"))  # fmt: skip
    first, second = labels[0][0].upper(), labels[1][0].upper()
    rows = ((np.asarray(r_x, float), f"d{first} cos {second}"),
            (np.asarray(r_y, float), f"d{second}"))  # fmt: skip
    fig = Figure(_LEFT + 2 * _WIDTH + _WSPACE + 24, _HEAD + 2 * _HEIGHT + _HSPACE + 56)
    for row, (res, name) in enumerate(rows):
        ylim = data_range(res)
        for col, (coord, label, unit) in enumerate(columns):
            xlim = data_range(coord)
            panel = fig.panel(_LEFT + col * (_WIDTH + _WSPACE), _HEAD + row * (_HEIGHT + _HSPACE),
                              _WIDTH, _HEIGHT, xlim, ylim)  # fmt: skip
            _scatter(panel, coord, res, skip)
            ylabel = f"{name} (arcsec)" if col == 0 else ""
            panel.frame(nice_ticks(*xlim), nice_ticks(*ylim), xlabel=f"{label} ({unit})",
                        ylabel=ylabel, ylabels=col == 0)  # fmt: skip
    return fig.save(path)


def _legend_corner(counts) -> str:
    """The upper corner whose third of the bins is the lower, for the legend."""
    tallest = np.max(counts, axis=0)
    third = max(1, len(tallest) // 3)
    return "upper left" if tallest[:third].max() <= tallest[-third:].max() else "upper right"


def plot_residual_histogram(r_x, r_y, path, *, masked=None) -> Path:
    """Histogram of the on-sky residuals of both channels (fitted stars only, finite
    values), arcsec: the two channels' bars over the same bins (numpy's ``"auto"`` rule on
    both together)."""
    skip = np.zeros(np.shape(r_x), bool) if masked is None else np.asarray(masked, bool)
    first, second = np.asarray(r_x, float)[~skip], np.asarray(r_y, float)[~skip]
    first, second = first[np.isfinite(first)], second[np.isfinite(second)]
    both = np.concatenate([first, second])
    edges = np.histogram_bin_edges(both, bins="auto") if both.size else np.linspace(0, 1, 11)
    counts = [np.histogram(values, bins=edges)[0] for values in (first, second)]
    xlim, ylim = data_range(edges), data_range(0.0, *counts)
    fig = Figure(780, 520)
    panel = fig.panel(80, 20, 680, 430, xlim, ylim)
    for values, paint in zip(counts, (BLUE, ORANGE), strict=True):
        panel.bars(edges, values, fill=paint, opacity=0.6)
    panel.frame(nice_ticks(*xlim), nice_ticks(*ylim), xlabel="residual (arcsec)", ylabel="stars")
    entries = [("first coordinate (on sky)", "patch", BLUE), ("second coordinate", "patch", ORANGE)]
    panel.legend(entries, corner=_legend_corner(counts))
    return fig.save(path)
