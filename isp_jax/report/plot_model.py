"""Figures of a fitted model, a grid's and a run's alike: SVG files
(:mod:`isp_jax.report.svg`, drawn in the command's process, no matplotlib).

- :func:`plot_correlation`: the correlation matrix of the fitted terms, values written in;
- :func:`plot_envelope_maps`: the 95 % half-width of the predicted error after
  compensation over the envelope (:mod:`isp_jax.report.envelope`), the measured poses
  as dots and the largest value starred.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.plot_common import command_label
from isp_jax.report.svg import Figure
from isp_jax.report.svg_scales import DIVERGING, GREEN, SEQUENTIAL, nice_ticks

__all__ = ["plot_correlation", "plot_envelope_maps"]

_CHANNELS = {"az": "azimuth", "el": "elevation"}

#: px per character of an 11 px label (generic sans-serif, an upper bound for term names)
_CHAR_PX = 7.0


def plot_correlation(names, matrix, path) -> Path:
    """The correlation matrix of the fitted terms (dimensionless, -1..1) on a diverging
    scale (red positive, blue negative, white 0); values written in up to 16 terms."""
    matrix = np.asarray(matrix, float)
    n = len(names)
    cell = max(56.0, 220.0 / max(n, 1)) if n <= 16 else max(24.0, 900.0 / n)
    side = cell * n
    name_px = _CHAR_PX * max((len(str(name)) for name in names), default=1)
    left, top, bottom = name_px + 24.0, 44.0, 0.87 * name_px + 28.0
    fig = Figure(left + side + 150.0, top + side + bottom)
    panel = fig.panel(left, top, side, side, (-0.5, n - 0.5), (n - 0.5, -0.5))
    edges = np.arange(n + 1) - 0.5
    panel.cells(edges, edges, matrix, DIVERGING, -1.0, 1.0)
    if n <= 16:
        for i in range(n):
            for j in range(n):
                paint = "#ffffff" if abs(matrix[i, j]) > 0.6 else "#000000"
                panel.text(j, i, f"{matrix[i, j]:.2f}", size=11, fill=paint)
    ticks = np.arange(n)
    panel.frame(ticks, ticks, xnames=[str(m) for m in names], ynames=[str(m) for m in names],
                rotate_x=60.0, title="Correlation of the fitted terms")  # fmt: skip
    fig.colour_bar(left + side + 24.0, top, 22.0, side, DIVERGING, -1.0, 1.0,
                   "correlation coefficient (dimensionless)")  # fmt: skip
    return fig.save(path)


def _edges(centres) -> np.ndarray:
    """Cell edges around ``centres``: the midpoints, the outer cells as wide as their
    neighbours (matplotlib's ``shading="nearest"``)."""
    c = np.asarray(centres, float)
    if c.size == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def _envelope_panel(fig, left, env, ch, measured, labels) -> None:
    value = np.asarray(env.half_width95[ch], float)
    top_value = float(np.nanmax(value)) if np.isfinite(value).any() else 1.0
    high = top_value if top_value > 0 else 1.0
    xe, ye = _edges(env.first_deg), _edges(env.second_deg)
    panel = fig.panel(left, 36.0, 400.0, 340.0, (xe[0], xe[-1]), (ye[0], ye[-1]))
    panel.cells(xe, ye, value, SEQUENTIAL, 0.0, high)
    top = env.largest[ch]
    x, y = top[f"{env.names[0]}_deg"], top[f"{env.names[1]}_deg"]
    if measured is not None:
        panel.markers(measured[0], measured[1], fill=GREEN, radius=2.5)
        panel.legend([("measured poses", "dot", GREEN)], corner="lower right")
    panel.star(x, y)
    panel.frame(nice_ticks(xe[0], xe[-1]), nice_ticks(ye[0], ye[-1]), xlabel=labels[0],
                ylabel=labels[1])  # fmt: skip
    panel.figure.text(left + 200.0, 22.0, f"{_CHANNELS[ch]}: largest "
                      f"{top['half_width95_arcsec']:.3g} arcsec at ({x:.0f}°, {y:.0f}°)",
                      size=13)  # fmt: skip
    fig.colour_bar(left + 418.0, 36.0, 22.0, 340.0, SEQUENTIAL, 0.0, high,
                   "95 % half-width of the predicted error (arcsec)")  # fmt: skip


def plot_envelope_maps(env, path, *, measured=None, labels: tuple[str, str] | None = None) -> Path:
    """The 95 % half-width maps of ``env`` into the SVG ``path``, one panel per channel
    (from 0, pale, to the channel's largest, dark).

    ``env``: anything with the attributes of :class:`isp_jax.apply.envelope.EnvelopeMap`
    that the figure reads (``names``, ``first_deg``, ``second_deg``, ``half_width95``
    (``[second, first]`` per channel), ``largest``); ``measured``: ``(first_deg,
    second_deg)`` of the measured poses, dots; ``labels``: the axis labels (default: the
    commands' names, degrees).
    """
    labels = labels or (command_label(env.names[0]), command_label(env.names[1]))
    fig = Figure(1240.0, 440.0)
    for k, ch in enumerate(("az", "el")):
        _envelope_panel(fig, 80.0 + 620.0 * k, env, ch, measured, labels)
    return fig.save(path)
