"""Figures over a grid of poses (two commands of a setup): matplotlib, Agg, PNG files.

- :func:`plot_azimuth_compensation`: the azimuth error of every pose before
  compensation, after the η-only compensation (eq. 34) and after the full fit, against
  the first command, one line per value of the second (the paper's Figure 8);
- :func:`plot_residual_maps`: the residual of each channel over the two commands, on a
  symmetric diverging colour scale;
- :func:`plot_surface`: a quantity over a regular grid of the two commands
  (``isp-jax sweep``, Figure 7).

Every function takes plain numpy arrays, strings and a path, and returns the path; the
axes are labelled by the caller's names of the setup's commands
(:func:`isp_jax.report.plot_common.command_label`) and every value axis has its unit. The
correlation and envelope figures, a run's as a grid's, are SVG
(:mod:`isp_jax.report.plot_model`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.report.plot_common import command_label, new_figure, pyplot, save_png

__all__ = [
    "plot_azimuth_compensation",
    "plot_residual_maps",
    "plot_surface",
]

_PAPER_LABELS = (command_label("turntable_az", "paper"), command_label("turntable_el", "paper"))
_CHANNELS = {"az": "azimuth", "el": "elevation"}


def _lines_per_value(ax, first, second, value, *, legend: bool) -> None:
    """``value`` against ``first``, one line per distinct ``second`` (NaN: not measured)."""
    cmap = pyplot().get_cmap("viridis")
    levels = np.unique(second)
    for k, level in enumerate(levels):
        on = (second == level) & np.isfinite(value)
        order = np.argsort(first[on])
        colour = cmap(k / max(len(levels) - 1, 1))
        label = f"{level:g}°" if legend else None
        ax.plot(first[on][order], value[on][order], "o-", ms=3, lw=1, color=colour, label=label)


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
        path: the PNG to write.
        labels: the axis labels of the two commands (the second titles the legend).
        metadata: text written into the PNG (what the figure was drawn from).
    """
    first, second = np.asarray(first_deg, float), np.asarray(second_deg, float)
    fig = new_figure(max(3.2 * len(panels) + 0.5, 6.5), 3.6)
    axes = np.atleast_1d(fig.subplots(1, len(panels), squeeze=False)[0])
    by_unit: dict[str, object] = {}
    for k, (ax, (title, (value, unit))) in enumerate(zip(axes, panels.items(), strict=True)):
        _lines_per_value(ax, first, second, np.asarray(value, float), legend=k == 0)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_title(title, fontsize=10, wrap=True)
        ax.set_xlabel(labels[0])
        ax.grid(alpha=0.3)
        if unit in by_unit:
            ax.sharey(by_unit[unit])
        else:
            by_unit[unit] = ax
            ax.set_ylabel(f"azimuth error ({unit})")
    axes[0].legend(fontsize=7, title=labels[1], title_fontsize=7)
    fig.suptitle("Azimuth readout error over the grid, before and after compensation",
                 fontsize=11)  # fmt: skip
    return save_png(fig, path, metadata)


def _map_panel(ax, first, second, value, title, labels, unit) -> None:
    on = np.isfinite(value)
    limit = float(np.max(np.abs(value[on]))) if on.any() else 1.0
    limit = limit if limit > 0 else 1.0
    scatter = ax.scatter(
        first[on], second[on], c=value[on], cmap="RdBu_r", vmin=-limit, vmax=limit,
        marker="s", s=170, edgecolors="0.3", linewidths=0.4,
    )  # fmt: skip
    if (~on).any():
        ax.scatter(first[~on], second[~on], marker="x", c="0.4", s=30, label="not measured")
        ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=10, wrap=True)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.figure.colorbar(scatter, ax=ax, label=f"residual ({unit})")


def plot_residual_maps(
    first_deg,
    second_deg,
    residuals: dict[str, np.ndarray],
    path,
    *,
    labels: tuple[str, str] = _PAPER_LABELS,
    what: str = "residual after the full fit",
) -> Path:
    """Residual maps (observed minus fitted model) of each channel over the grid, arcsec.

    Args:
        first_deg, second_deg: the two envelope commands of each pose, degrees.
        residuals: channel (``"az"``, ``"el"``) -> residual per pose, arcsec (NaN where
            not measured, drawn as a cross).
        path: the PNG to write.
        labels: the axis labels of the two commands.
        what: the panels' title after the channel's name (``isp-jax apply``: the residual
            of a saved model, not refitted).
    """
    first, second = np.asarray(first_deg, float), np.asarray(second_deg, float)
    fig = new_figure(4.9 * len(residuals) + 0.3, 3.9)
    axes = np.atleast_1d(fig.subplots(1, len(residuals), squeeze=False)[0])
    for ax, (channel, value) in zip(axes, residuals.items(), strict=True):
        title = f"{_CHANNELS.get(channel, channel)} {what}"
        _map_panel(ax, first, second, np.asarray(value, float), title, labels, "arcsec")
    return save_png(fig, path)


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
