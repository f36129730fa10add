"""Figures of a grid fit: matplotlib with the Agg backend, PNG files, labelled axes with units.

- :func:`plot_azimuth_compensation`: the azimuth error over the grid before
  compensation, after the η-only compensation (eq. 34) and after the full
  fit, against the turntable azimuth Ω, one line per turntable elevation α
  (the paper's Figure 8 and Table 2 show the first two).
- :func:`plot_residual_maps`: the full fit's residual of each channel over
  the (Ω, α) grid, arcsec, on a symmetric diverging colour scale.
- :func:`plot_correlation`: the correlation matrix of the free terms.

Every function takes plain numpy arrays and a path and returns the path; the
figure is closed after saving so long runs do not accumulate memory.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_azimuth_compensation", "plot_residual_maps", "plot_correlation"]

_DPI = 130


def _save(fig, path) -> Path:
    path = Path(path)
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _lines_per_elevation(ax, omega_deg, alpha_deg, value, *, label_each: bool) -> None:
    """Plot ``value`` against Ω, one line per distinct α (NaN = not measured, skipped)."""
    cmap = plt.get_cmap("viridis")
    alphas = np.unique(alpha_deg)
    for k, a in enumerate(alphas):
        on = (alpha_deg == a) & np.isfinite(value)
        order = np.argsort(omega_deg[on])
        colour = cmap(k / max(len(alphas) - 1, 1))
        label = f"α = {a:g}°" if label_each else None
        ax.plot(omega_deg[on][order], value[on][order], "o-", ms=3, lw=1, color=colour, label=label)


def plot_azimuth_compensation(
    omega_deg, alpha_deg, panels: dict[str, np.ndarray], path, *, unit: str = "°"
) -> Path:
    """Azimuth error before / after compensation over the grid (as the paper's Figure 8).

    Args:
        omega_deg, alpha_deg: turntable azimuth Ω and elevation α of each pose, degrees.
        panels: title -> azimuth error of each pose in ``unit`` (NaN where not
            measured), e.g. ``{"before compensation": ..., "after η-only (eq. 34)": ...}``.
            All panels share one error axis so the improvement is read directly.
        path: the PNG to write.
    """
    omega_deg, alpha_deg = np.asarray(omega_deg, float), np.asarray(alpha_deg, float)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.8), sharey=True)
    axes = np.atleast_1d(axes)
    for k, (ax, (title, value)) in enumerate(zip(axes, panels.items(), strict=True)):
        _lines_per_elevation(ax, omega_deg, alpha_deg, np.asarray(value, float), label_each=k == 0)
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("turntable azimuth Ω (°)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"azimuth error ({unit})")
    axes[0].legend(fontsize=7, title="turntable elevation", title_fontsize=7)
    fig.suptitle("Azimuth readout error over the grid, before and after compensation", fontsize=11)
    return _save(fig, path)


def _map_panel(ax, omega_deg, alpha_deg, value, title, unit):
    on = np.isfinite(value)
    limit = float(np.max(np.abs(value[on]))) if on.any() else 1.0
    limit = limit if limit > 0 else 1.0
    scatter = ax.scatter(
        omega_deg[on], alpha_deg[on], c=value[on], cmap="RdBu_r", vmin=-limit, vmax=limit,
        marker="s", s=170, edgecolors="0.3", linewidths=0.4,
    )  # fmt: skip
    if (~on).any():
        ax.scatter(omega_deg[~on], alpha_deg[~on], marker="x", c="0.4", s=30, label="not measured")
        ax.legend(fontsize=7, loc="lower right")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("turntable azimuth Ω (°)")
    ax.set_ylabel("turntable elevation α (°)")
    ax.figure.colorbar(scatter, ax=ax, label=f"residual ({unit})")


def plot_residual_maps(omega_deg, alpha_deg, residuals: dict[str, np.ndarray], path) -> Path:
    """Residual maps (observed minus fitted model) of each channel over the grid, arcsec.

    Args:
        omega_deg, alpha_deg: turntable azimuth and elevation of each pose, degrees.
        residuals: channel name (``"az"``, ``"el"``) -> residual per pose in arcsec
            (NaN where not measured, drawn as a cross).
        path: the PNG to write.
    """
    omega_deg, alpha_deg = np.asarray(omega_deg, float), np.asarray(alpha_deg, float)
    names = {"az": "azimuth", "el": "elevation"}
    fig, axes = plt.subplots(
        1, len(residuals), figsize=(5.6 * len(residuals), 4.2), layout="constrained"
    )
    for ax, (channel, value) in zip(np.atleast_1d(axes), residuals.items(), strict=True):
        title = f"{names.get(channel, channel)} residual after the full fit"
        _map_panel(ax, omega_deg, alpha_deg, np.asarray(value, float), title, "arcsec")
    return _save(fig, path)


def plot_correlation(names, matrix, path) -> Path:
    """The correlation matrix of the fitted terms (dimensionless, -1..1), values written in."""
    matrix = np.asarray(matrix, float)
    n = len(names)
    size = 2.5 + 0.55 * n
    fig, ax = plt.subplots(figsize=(size + 1.2, size))
    image = ax.imshow(matrix, cmap="RdBu_r", vmin=-1.0, vmax=1.0)
    ax.set_xticks(range(n), names, rotation=60, ha="right", fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    if n <= 16:
        for i in range(n):
            for j in range(n):
                colour = "white" if abs(matrix[i, j]) > 0.6 else "black"
                ax.text(j, i, f"{matrix[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color=colour)  # fmt: skip
    fig.colorbar(image, ax=ax, label="correlation coefficient (dimensionless)")
    ax.set_title("Correlation of the fitted terms", fontsize=10)
    return _save(fig, path)
