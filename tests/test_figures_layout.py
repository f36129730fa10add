"""The matplotlib figures' layout (isp_jax.report.plot_grid, a grid's maps): every title,
axis label and tick label lies inside the PNG, clear of every plot area and of every other
such text, for one to three panels and values from 1e-7 to 1e4. (The SVG figures:
tests/test_svg_figures.py and, in a browser, tests/test_browser.py.)"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from isp_jax.report import plot_grid as figures

OMEGA = np.tile(np.arange(-20.0, 21.0, 5.0), 7)
ALPHA = np.repeat(np.arange(-20.0, 11.0, 5.0), 9)
ERR = 0.01 * OMEGA * ALPHA
MISSING = np.where(np.isin(np.arange(63), [3, 20, 40]), np.nan, ERR)


CASES = {
    "azimuth, three panels, arcsec": lambda p: figures.plot_azimuth_compensation(
        OMEGA, ALPHA, {"before compensation": (1500 * ERR, "arcsec"),
                       "after η-only (eq. 34)": (MISSING, "arcsec"),
                       "after the full fit (kinematic model)": (1e-3 * ERR, "arcsec")}, p),
    "azimuth, degrees and arcsec": lambda p: figures.plot_azimuth_compensation(
        OMEGA, ALPHA, {"before compensation": (ERR, "°"), "after η-only (eq. 34)": (ERR, "°"),
                       "after the full fit (kinematic model)": (3.6 * ERR, "arcsec")}, p),
    "azimuth, one panel": lambda p: figures.plot_azimuth_compensation(
        OMEGA, ALPHA, {"before": (MISSING, "°")}, p),
    "azimuth, offset text": lambda p: figures.plot_azimuth_compensation(
        OMEGA, ALPHA, {"a title as wide as the panel is": (1e-7 * ERR, "°"),
                       "after": (1e-7 * ERR, "°")}, p),
    "residuals, one channel, missing": lambda p: figures.plot_residual_maps(
        OMEGA, ALPHA, {"az": MISSING}, p),
    "residuals, two channels": lambda p: figures.plot_residual_maps(
        OMEGA, ALPHA, {"az": 1234.5 * MISSING, "el": -0.0123 * ERR}, p),
}  # fmt: skip


@pytest.fixture
def drawn(monkeypatch):
    """The figures the module closes, kept with their canvas (drawn) for inspection."""
    kept, close = [], plt.close

    def keep(fig=None):
        kept.append((fig, fig.canvas))  # closing detaches the Agg canvas
        close(fig)

    monkeypatch.setattr(plt, "close", keep)
    return kept


def _texts(fig):
    """(owner, text) of each title, axis label, offset text and drawn tick label."""
    texts = [("figure", t) for t in fig.texts]
    for k, ax in enumerate(fig.axes):
        texts += [(k, ax.title), (k, ax.xaxis.label), (k, ax.yaxis.label)]
        for axis in (ax.xaxis, ax.yaxis) if ax.axison else ():  # an axis off draws no ticks
            low, high = sorted(axis.get_view_interval())
            slack = 1e-9 * max(high - low, 1.0)
            on = [t for t in axis.get_major_ticks() if low - slack <= t.get_loc() <= high + slack]
            texts += [((k, axis.axis_name), t.label1) for t in on]
            texts += [((k, axis.axis_name), t.label2) for t in on]
            texts.append((k, axis.offsetText))
    return [(owner, t) for owner, t in texts if t.get_visible() and t.get_text()]


def _problems(fig, canvas) -> list[str]:
    """What is clipped or overlapping in the drawn ``fig`` (empty when nothing is)."""
    renderer = canvas.get_renderer()
    boxes = [(owner, t.get_text(), t.get_window_extent(renderer)) for owner, t in _texts(fig)]
    plot_areas = [ax.get_window_extent(renderer) for ax in fig.axes]
    found = []
    for k, (owner, text, box) in enumerate(boxes):
        inside = fig.bbox.x0 <= box.x0 and box.x1 <= fig.bbox.x1
        if not (inside and fig.bbox.y0 <= box.y0 and box.y1 <= fig.bbox.y1):
            found.append(f"{text!r} runs off the figure")
        if any(box.shrunk(0.95, 0.95).overlaps(area) for area in plot_areas):
            found.append(f"{text!r} lies on a plot area")
        for other_owner, other, other_box in boxes[k + 1 :]:
            # tick labels of one axis are spaced by matplotlib (the boxes of rotated labels
            # overlap while the labels do not)
            if not (isinstance(owner, tuple) and owner == other_owner) and box.overlaps(other_box):
                found.append(f"{text!r} overlaps {other!r}")
    return found


@pytest.mark.parametrize("case", CASES)
def test_no_text_is_clipped_or_overlaps(case, tmp_path, drawn):
    path = CASES[case](tmp_path / "figure.png")
    ((fig, canvas),) = drawn
    assert len(_texts(fig)) > 10
    assert _problems(fig, canvas) == []
    pixels = np.asarray(Image.open(path).convert("L"))
    assert pixels.shape == (int(fig.bbox.height), int(fig.bbox.width))  # this figure
    border = np.concatenate([pixels[:4].ravel(), pixels[-4:].ravel(),
                             pixels[:, :4].ravel(), pixels[:, -4:].ravel()])  # fmt: skip
    assert border.min() == 255  # a blank border: nothing drawn runs off the edge


def test_the_check_finds_a_label_on_its_tick_labels_and_a_clipped_title(tmp_path, drawn):
    figures.plot_residual_maps(OMEGA, ALPHA, {"az": ERR}, tmp_path / "m.png")
    ((fig, canvas),) = drawn
    assert _problems(fig, canvas) == []
    fig.axes[0].yaxis.set_label_coords(-0.02, 0.5)
    fig.axes[0].set_title("a title far too long to fit in the figure " * 3, y=1.0, wrap=False)
    canvas.draw()
    found = _problems(fig, canvas)
    assert any("turntable elevation" in f and "overlaps" in f for f in found)
    assert any("far too long" in f and "runs off" in f for f in found)
