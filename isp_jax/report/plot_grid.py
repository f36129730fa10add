"""Figures over a grid of poses (two commands of a setup).

- :func:`plot_azimuth_compensation`: the azimuth error of every pose before
  compensation, after the η-only compensation (eq. 34) and after the full fit, against
  the first command, one line per value of the second (the paper's Figure 8);
- :func:`plot_residual_maps`: the residual of each channel over the two commands, on a
  symmetric diverging colour scale;
- :func:`plot_surface`: a quantity over a regular grid of the two commands
  (``isp-jax sweep``, Figure 7).

The first two, a fit's and ``isp-jax apply``'s, are SVG (:mod:`isp_jax.report.svg`,
numpy and the standard library, drawn in the command's process); the sweep's surface is
a matplotlib PNG. Every function takes plain numpy arrays, strings and a path, and
returns the path; the axes are labelled by the caller's names of the setup's commands
(:func:`isp_jax.report.plot_common.command_label`) and every value axis has its unit. The
correlation and envelope figures, a run's as a grid's, are SVG too
(:mod:`isp_jax.report.plot_model`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.plot_common import command_label, new_figure, save_png
from isp_jax.report.svg import Figure
from isp_jax.report.svg_scales import DIVERGING, VIRIDIS, colour, data_range, nice_ticks, tick_label

__all__ = [
    "plot_azimuth_compensation",
    "plot_residual_maps",
    "plot_surface",
]

_PAPER_LABELS = (command_label("turntable_az", "paper"), command_label("turntable_el", "paper"))
_CHANNELS = {"az": "azimuth", "el": "elevation"}

#: the most values of the second command named in the legend (more: evenly chosen ones)
_LEGEND_LINES = 8

#: the compensation figure's panel (px, one panel alone wider) and the room above it
#: (figure title, panel titles)
_WIDTH, _ALONE, _HEIGHT, _TOP = 300.0, 520.0, 280.0, 62.0


def _title_size(text: str, width: float, size: float = 14.0) -> float:
    """A title's font size (px) that keeps ``text`` within ``width`` px (sans-serif
    characters are at most about 0.6 of their size wide)."""
    return min(size, width / (0.6 * max(len(text), 1)))


def _value_range(values) -> tuple[float, float]:
    """The error axis of ``values`` (finite ones) and 0, with 5 % margins on both sides
    (the zero line is drawn)."""
    finite = np.concatenate([np.ravel(v) for v in values])
    finite = finite[np.isfinite(finite)]
    lo, hi = float(finite.min(initial=0.0)), float(finite.max(initial=0.0))
    return data_range(np.array([lo, hi])) if hi > lo else data_range(np.array([0.0]))


def _tick_px(ticks) -> float:
    """The width (px) of the widest of a value axis's tick labels, 12 px sans-serif."""
    step = float(np.min(np.diff(ticks))) if len(ticks) > 1 else 1.0
    return 7.2 * max((len(tick_label(t, step)) for t in ticks), default=1)


def _lines_per_value(panel, first, second, value):
    """``value`` against ``first``, one line per distinct ``second`` (NaN: not measured),
    coloured along viridis; the legend's entries and the points drawn (markers and points
    along the lines, for the legend to avoid)."""
    levels = np.unique(second[np.isfinite(second)])
    entries, drawn = [], []
    for k, level in enumerate(levels):
        (paint,) = colour(VIRIDIS, k / max(len(levels) - 1, 1))
        on = (second == level) & np.isfinite(value)
        order = np.argsort(first[on])
        x, y = first[on][order], value[on][order]
        if x.size > 1:
            panel.polyline(x, y, stroke=paint, width=1.3, cls="line")
        panel.markers(x, y, fills=[paint] * x.size, radius=2.6, cls="pose")
        entries.append((f"{level:g}°", "line", paint))
        t = np.linspace(0.0, 1.0, 6)[:, None]
        drawn.append(np.column_stack([x, y]))
        drawn.append(np.column_stack([(x[:-1] + t * np.diff(x)).ravel(),
                                      (y[:-1] + t * np.diff(y)).ravel()]))  # fmt: skip
    if len(entries) > _LEGEND_LINES:  # the first, the last and evenly between
        keep = np.unique(np.round(np.linspace(0, len(entries) - 1, _LEGEND_LINES)).astype(int))
        entries = [entries[k] for k in keep]
    return entries, np.concatenate(drawn or [np.zeros((0, 2))])


def plot_azimuth_compensation(
    first_deg,
    second_deg,
    panels: dict[str, tuple[np.ndarray, str]],
    path,
    *,
    labels: tuple[str, str] = _PAPER_LABELS,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Azimuth error before / after compensation over the grid (as the paper's Figure 8).

    Args:
        first_deg, second_deg: the two envelope commands of each pose, degrees (the paper
            setup: turntable azimuth Ω and elevation α).
        panels: title -> ``(error per pose, unit)`` (NaN where not measured), e.g.
            ``{"before compensation": (before, "°"), "after the full fit": (after,
            "arcsec")}``. Panels of one unit share their error axis, so the improvement
            is read directly; a panel in another unit gets its own axis.
        path: the SVG to write.
        labels: the axis labels of the two commands (the second titles the legend, in the
            first panel).
        metadata: text written into the SVG's metadata (what the figure was drawn from).
    """
    first, second = np.asarray(first_deg, float), np.asarray(second_deg, float)
    values = {t: np.asarray(v, float) for t, (v, _) in panels.items()}
    units = {t: unit for t, (_, unit) in panels.items()}
    ranges = {u: _value_range([values[t] for t in values if units[t] == u]) for u in units.values()}
    xlim = data_range(first)
    # a unit's first panel carries its axis label: room for it left of the tick labels
    labelled = {units[t]: t for t in reversed(list(values))}
    width = _ALONE if len(values) == 1 else _WIDTH
    lefts, left = [], 0.0
    for title in values:
        widest = _tick_px(nice_ticks(*ranges[units[title]]))
        left += widest + (40.0 if labelled[units[title]] == title else 22.0)
        lefts.append(left)
        left += width
    fig = Figure(left + 24.0, _TOP + _HEIGHT + 58.0, metadata=metadata)
    heading = "Azimuth readout error over the grid, before and after compensation"
    fig.text(fig.width / 2, 20.0, heading, size=_title_size(heading, fig.width - 20.0, 15.0))
    for k, (title, value) in enumerate(values.items()):
        unit = units[title]
        ylim = ranges[unit]
        panel = fig.panel(lefts[k], _TOP, width, _HEIGHT, xlim, ylim)
        xticks, yticks = nice_ticks(*xlim), nice_ticks(*ylim)
        ylabel = f"azimuth error ({unit})" if labelled[unit] == title else ""
        panel.frame(xticks, yticks, xlabel=labels[0], ylabel=ylabel, grid=True)
        panel.hline(0.0, stroke="#808080", width=0.8)
        entries, drawn = _lines_per_value(panel, first, second, value)
        fig.text(lefts[k] + width / 2, _TOP - 12.0, title, size=_title_size(title, width))
        if k == 0 and entries:
            panel.legend(entries, corner="best", title=labels[1], avoid=drawn.T)
    return fig.save(path)


def _square_side(panel, first, second) -> float:
    """The side (px) of a pose's square: 0.6 of the closest spacing of the poses along
    either axis, 5 to 20 px."""
    spacing = []
    for px in (panel.x(np.unique(first)), panel.y(np.unique(second))):
        steps = np.abs(np.diff(px))
        spacing += steps[steps > 0.5].tolist()
    return float(np.clip(0.6 * min(spacing, default=40.0), 5.0, 20.0))


def _padded(values, width_px: float, half_px: float) -> tuple[float, float]:
    """An axis range over ``values`` with 5 % margins, wider where a square of
    ``half_px`` half-side at the edge would cross the frame."""
    lo, hi = data_range(values)
    centre_lo, centre_hi = float(np.min(values)), float(np.max(values))
    span = centre_hi - centre_lo
    if span <= 0:
        return lo, hi
    margin = max(centre_lo - lo, half_px * span / max(width_px - 2 * half_px, 1.0))
    return centre_lo - margin, centre_hi + margin


def _map_panel(fig, left, first, second, value, title, labels, unit) -> None:
    on = np.isfinite(value)
    limit = float(np.max(np.abs(value[on]))) if on.any() else 1.0
    limit = limit if limit > 0 else 1.0
    width, height = 400.0, 340.0
    xlim, ylim = _padded(first, width, 12.0), _padded(second, height, 12.0)
    panel = fig.panel(left, 40.0, width, height, xlim, ylim)
    side = _square_side(panel, first, second)
    panel.squares(first[on], second[on], colour(DIVERGING, (value[on] + limit) / (2 * limit)),
                  side=side)  # fmt: skip
    if (~on).any():  # named under the colour bar, where no pose is hidden by it
        panel.crosses(first[~on], second[~on], size=0.6 * side)
        note = left + width + 40.0, 40.0 + height + 38.0
        panel.add(f'<path d="M{note[0] - 4:.2f} {note[1] - 4:.2f}l8 8m-8 0l8 -8" '
                  'stroke="#666666" stroke-width="1.3"/>')  # fmt: skip
        fig.text(note[0] + 9.0, note[1], "not measured", size=12, anchor="start")
    panel.frame(nice_ticks(*xlim), nice_ticks(*ylim), xlabel=labels[0], ylabel=labels[1])
    fig.text(left + width / 2, 28.0, title, size=_title_size(title, width))
    fig.colour_bar(left + width + 18.0, 40.0, 20.0, height, DIVERGING, -limit, limit,
                   f"residual ({unit})")  # fmt: skip


def plot_residual_maps(
    first_deg,
    second_deg,
    residuals: dict[str, np.ndarray],
    path,
    *,
    labels: tuple[str, str] = _PAPER_LABELS,
    what: str = "residual after the full fit",
) -> Path:
    """Residual maps (observed minus fitted model) of each channel over the grid, arcsec:
    a square per pose on a diverging scale symmetric about 0 (red positive, blue
    negative), one colour bar per channel.

    Args:
        first_deg, second_deg: the two envelope commands of each pose, degrees.
        residuals: channel (``"az"``, ``"el"``) -> residual per pose, arcsec (NaN where
            not measured, drawn as a cross).
        path: the SVG to write.
        labels: the axis labels of the two commands.
        what: the panels' title after the channel's name (``isp-jax apply``: the residual
            of a saved model, not refitted).
    """
    first, second = np.asarray(first_deg, float), np.asarray(second_deg, float)
    fig = Figure(620.0 * len(residuals), 440.0)
    for k, (channel, value) in enumerate(residuals.items()):
        title = f"{_CHANNELS.get(channel, channel)} {what}"
        _map_panel(fig, 80.0 + 620.0 * k, first, second, np.asarray(value, float), title, labels,
                   "arcsec")  # fmt: skip
    return fig.save(path)


def plot_surface(
    path,
    first_deg,
    second_deg,
    surface,
    *,
    label: str,
    title: str,
    labels: tuple[str, str] = _PAPER_LABELS,
    marks=None,
    marks_label: str = "measured poses",
) -> Path:
    """A colour map of ``surface[second, first]`` with a colour bar labelled ``label``.

    Signed surfaces get a diverging scale centred on zero. ``labels``: the axis labels
    of the two commands; ``marks``: ``(first_deg, second_deg)`` of poses to overlay,
    named ``marks_label`` in the legend.
    """
    fig = new_figure(6.4, 4.4)
    ax = fig.add_subplot()
    low, high = float(np.min(surface)), float(np.max(surface))
    if low < 0.0 < high:
        limit = max(-low, high)
        style = {"cmap": "RdBu_r", "vmin": -limit, "vmax": limit}
    else:
        style = {"cmap": "viridis"}
    mesh = ax.pcolormesh(first_deg, second_deg, surface, shading="nearest", **style)
    fig.colorbar(mesh, ax=ax, label=label)
    if marks is not None:
        ax.plot(*marks, "k.", ms=3, label=marks_label)
        ax.legend(loc="lower right", fontsize=7)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title, fontsize=10, wrap=True)
    return save_png(fig, path)
