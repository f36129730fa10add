"""The SVG figures (isp_jax.report.svg, plot_pointing, plot_model, plot_grid) read back as a
person reads them: markers at the data through the drawn tick labels, 1-2-5 ticks covering
the data, masked stars distinct, numpy's histogram counts, correlation colours by sign and
size, the sky plot's arrows along the residuals, a grid's lines per elevation and its
residual squares by sign and size, unmeasured poses as crosses; valid, escaped,
deterministic XML."""

from __future__ import annotations

import base64
import io
import re
from types import SimpleNamespace

import numpy as np
import pytest
from svg_reading import (
    axis_maps,
    centres,
    crosses,
    elements,
    frames,
    inside,
    metadata,
    number,
    parse,
    squares,
)

from isp_jax.report import plot_grid, plot_model, plot_pointing
from isp_jax.report.svg_scales import SEQUENTIAL, colour, data_range, nice_ticks


def _stars(n=40, seed=3):
    rng = np.random.default_rng(seed)
    az, el = rng.uniform(0, 2 * np.pi, n), np.radians(rng.uniform(15, 85, n))
    masked = np.zeros(n, bool)
    masked[[2, 11, 30]] = True
    return az, el, rng.normal(0, 3, n), rng.normal(0, 2, n), masked


@pytest.mark.parametrize("lo, hi", [(0.0, 348.0), (-9.3, 4.1), (21.6, 79.7), (1e-4, 3.2e-4),
                                    (-4321.0, 5000.0), (0.0, 12.0), (7.0, 7.0)])  # fmt: skip
def test_ticks_are_1_2_5_steps_that_cover_the_data(lo, hi):
    low, high = data_range(np.array([lo, hi]))
    ticks = nice_ticks(low, high)
    steps = np.diff(ticks)
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)
    mantissa = steps[0] / 10.0 ** np.floor(np.log10(steps[0]))
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 5.0)) < 1e-9, steps[0]
    assert 3 <= len(ticks) <= 10
    assert low - 1e-12 <= ticks[0] and ticks[-1] <= high + 1e-12  # inside the axis range
    assert ticks[0] - steps[0] < lo and ticks[-1] + steps[0] > hi  # and covering the data
    span = hi - lo
    if span > 0:  # matplotlib's 5 % margins, none beyond a limit at 0
        assert low == (0.0 if lo == 0.0 else pytest.approx(lo - 0.05 * span))
        assert high == pytest.approx(hi + 0.05 * span)


def test_markers_lie_at_the_data_through_the_axes_tick_labels(tmp_path):
    """Every star of the 2 x 2 residual plot maps back, through the tick labels drawn, to
    its coordinate and residual; the frame spans the data with 5 % margins (numpy here)."""
    az, el, r_az, r_el, masked = _stars()
    root = parse(plot_pointing.plot_residuals_vs_axes(az, el, r_az, r_el, tmp_path / "r.svg",
                                                      masked=masked))  # fmt: skip
    panels = frames(root)
    assert len(panels) == 4
    coords = (np.degrees(az), np.degrees(el))
    for k, frame in enumerate(panels):
        x_of, y_of = axis_maps(root, frame)
        x, res = coords[k % 2], (r_az, r_el)[k // 2]
        for cls, chosen in (("star", ~masked), ("masked", masked)):
            drawn = inside(centres(root, cls), frame)
            got = np.column_stack([x_of(drawn[:, 0]), y_of(drawn[:, 1])])
            want = np.column_stack([x[chosen], res[chosen]])
            order = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
            np.testing.assert_allclose(order(got), order(want), atol=0.05)
        left, top, right, bottom = frame
        for of, ends, value in ((x_of, (left, right), x), (y_of, (bottom, top), res)):
            span = np.ptp(value)
            np.testing.assert_allclose(of(np.array(ends)), [value.min() - 0.05 * span,
                                                            value.max() + 0.05 * span],
                                       atol=0.05)  # fmt: skip


def test_masked_stars_are_hollow_and_unfitted_stars_have_no_arrow(tmp_path):
    az, el, r_az, r_el, masked = _stars()
    root = parse(plot_pointing.plot_sky_residuals(az, el, {"after": (r_az, r_el)},
                                                  tmp_path / "s.svg", masked=masked))  # fmt: skip
    rings = elements(root, "circle", "masked")
    assert len(rings) == masked.sum()
    assert all(r.get("fill") == "none" and r.get("stroke") for r in rings)
    assert len(elements(root, "polygon", "arrow")) == (~masked).sum() + 1  # and the key's


def _arrow(polygon) -> tuple[np.ndarray, np.ndarray]:
    """An arrow polygon's tail (between its first and last corners) and tip (the 4th)."""
    pts = np.array([p.split(",") for p in polygon.get("points").split()], float)
    return 0.5 * (pts[0] + pts[-1]), pts[3]


def test_sky_arrows_point_along_the_on_sky_residuals(tmp_path):
    """On the map (North up, East right, zenith in the centre) +dA moves a star along its
    circle toward the East of North, +dE toward the zenith: the arrow of each star points
    so, its length proportional to the residual, its tail at the star."""
    az, el, r_az, r_el, _ = _stars()
    root = parse(plot_pointing.plot_sky_residuals(az, el, {"p": (r_az, r_el)}, tmp_path / "s.svg"))
    arrows = [_arrow(p) for p in elements(root, "polygon", "arrow")][:-1]  # the key last
    zd = 90.0 - np.degrees(el)
    # map position (y up) = zd (sin A, cos A); d/dA = zd (cos A, -sin A), d/dE = -(sin A, cos A)
    along_a = np.column_stack([np.cos(az), -np.sin(az)])
    toward_zenith = -np.column_stack([np.sin(az), np.cos(az)])
    want = r_az[:, None] * along_a + r_el[:, None] * toward_zenith
    want[:, 1] *= -1.0  # SVG's y is down
    centre, scale = _sky_box(root)
    tails = np.array([a[0] for a in arrows])
    np.testing.assert_allclose(tails, centre + scale * zd[:, None] * np.column_stack(
        [np.sin(az), -np.cos(az)]), atol=0.05)  # fmt: skip
    got = np.array([a[1] - a[0] for a in arrows])
    ratio = np.hypot(*got.T) / np.hypot(*want.T)
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-3, atol=0.02 / np.hypot(*want.T).min())
    cos = np.sum(got * want, axis=1) / np.hypot(*got.T) / np.hypot(*want.T)
    assert cos.min() > np.cos(np.radians(1.0))


def _sky_box(root):
    """The sky map's centre (px) and px per degree, from its 0° ring (the rim, 90° from
    the zenith): the centre and half the width of the widest ring."""
    lines = [line.get("points").split() for line in elements(root, "polyline")]
    rings = [np.array([p.split(",") for p in pts], float) for pts in lines if len(pts) > 100]
    rim = max(rings, key=np.ptp)
    centre = 0.5 * (rim.min(axis=0) + rim.max(axis=0))
    return centre, 0.5 * np.ptp(rim[:, 0]) / 90.0


def test_histogram_bars_are_numpys_counts_over_numpys_bins(tmp_path):
    _, _, r_az, r_el, masked = _stars()
    root = parse(plot_pointing.plot_residual_histogram(r_az, r_el, tmp_path / "h.svg",
                                                       masked=masked))  # fmt: skip
    (frame,) = frames(root)
    x_of, y_of = axis_maps(root, frame)
    edges = np.histogram_bin_edges(np.concatenate([r_az[~masked], r_el[~masked]]), bins="auto")
    bars = elements(root, "rect", "bar")
    assert len(bars) == 2 * (len(edges) - 1)
    for k, values in enumerate((r_az[~masked], r_el[~masked])):
        counts = np.histogram(values, bins=edges)[0]
        mine = bars[k * len(counts) : (k + 1) * len(counts)]
        x = np.array([float(b.get("x")) for b in mine])
        top = np.array([float(b.get("y")) for b in mine])
        bottom = top + np.array([float(b.get("height")) for b in mine])
        np.testing.assert_allclose(x_of(x), edges[:-1], atol=0.01)
        np.testing.assert_allclose(y_of(top), counts, atol=0.02)
        np.testing.assert_allclose(y_of(bottom), 0.0, atol=0.02)


def _rgb(fill: str) -> np.ndarray:
    return np.array([int(fill[k : k + 2], 16) for k in (1, 3, 5)], float)


def test_correlation_cells_are_red_positive_blue_negative_and_darker_the_larger(tmp_path):
    values = np.linspace(-1.0, 1.0, 9)
    matrix = np.tile(values, (9, 1))  # every column one value
    names = [f"T{k}" for k in range(9)]
    root = parse(plot_model.plot_correlation(names, matrix, tmp_path / "c.svg"))
    cells = elements(root, "rect", "cell")
    first_row = sorted(cells, key=lambda c: (float(c.get("y")), float(c.get("x"))))[:9]
    rgb = np.array([_rgb(c.get("fill")) for c in first_row])
    red, blue = rgb[:, 0], rgb[:, 2]
    assert np.all(red[values > 0] > blue[values > 0]) and np.all(blue[values < 0] > red[values < 0])
    lightness = rgb.sum(axis=1)
    for side in (values >= 0, values <= 0):  # lighter toward 0, darker toward +-1
        order = np.argsort(np.abs(values[side]))
        assert np.all(np.diff(lightness[side][order]) < 0)
    assert np.all(rgb[4] > 240)  # 0 is (nearly) white
    written = {t.text for t in elements(root, "text")}
    assert {f"{v:.2f}" for v in values} <= written


def test_envelope_map_stars_its_largest_value_in_its_darkest_cell(tmp_path):
    first, second = np.arange(0.0, 361.0, 30.0), np.arange(5.0, 86.0, 10.0)
    value = np.add.outer(0.1 * second, np.cos(np.radians(first)) + 1.0)
    j, i = np.unravel_index(np.argmax(value), value.shape)
    largest = {ch: {"half_width95_arcsec": float(value.max()), "az_deg": first[i], "el_deg": s}
               for ch, s in (("az", second[j]), ("el", second[0]))}  # fmt: skip
    env = SimpleNamespace(
        names=("az", "el"),
        first_deg=first,
        second_deg=second,
        half_width95={"az": value, "el": value[::-1]},
        largest=largest,
    )
    root = parse(plot_model.plot_envelope_maps(env, tmp_path / "e.svg",
                                               measured=(first[:3], second[:3])))  # fmt: skip
    panel = frames(root)[0]
    x_of, y_of = axis_maps(root, panel)
    cells = [c for c in elements(root, "rect", "cell") if float(c.get("x")) < panel[2]]
    darkest = min(cells, key=lambda c: _rgb(c.get("fill")).sum())
    cx = float(darkest.get("x")) + 0.5 * float(darkest.get("width"))
    cy = float(darkest.get("y")) + 0.5 * float(darkest.get("height"))
    assert abs(y_of(cy) - second[j]) < 5.0 and abs(x_of(cx) - first[i]) < 30.0 * 1.01
    assert len(elements(root, "polygon", "peak")) == 2
    assert len(elements(root, "circle", "star")) == 6  # the measured poses, both panels


def test_text_is_escaped_numbers_rounded_and_output_deterministic(tmp_path):
    az, el, r_az, r_el, masked = _stars()
    title = 'a <b> & "c"'
    paths = [plot_pointing.plot_sky_residuals(az, el, {title: (r_az, r_el)}, tmp_path / f"{k}.svg",
                                              masked=masked) for k in range(2)]  # fmt: skip
    text = paths[0].read_text(encoding="utf-8")
    assert text == paths[1].read_text(encoding="utf-8")
    assert title in {t.text for t in elements(parse(paths[0]), "text")}
    numbers = re.findall(r'(?:x|y|cx|cy|r|width|height)="(-?[0-9.]+)"', text)
    assert numbers and all(len(n.partition(".")[2]) <= 2 for n in numbers)
    assert 'font-family="sans-serif"' in text and "viewBox=" in text
    assert number("\u22122.5") == -2.5


def test_a_large_regular_map_is_one_unsmoothed_image_of_its_cells(tmp_path):
    """An envelope map of 61 x 41 cells: one embedded PNG, a pixel per cell, the highest
    elevation on its top row, laid exactly over the panel; its pixels the colours the
    same values get as rects, darker for a larger half-width."""
    from PIL import Image

    first, second = np.linspace(0.0, 360.0, 61), np.linspace(5.0, 85.0, 41)
    value = np.add.outer(second, 10.0 * np.cos(np.radians(first)) + 20.0)
    largest = {"half_width95_arcsec": float(value.max()), "az_deg": 0.0, "el_deg": 85.0}
    env = SimpleNamespace(names=("az", "el"), first_deg=first, second_deg=second,
                          half_width95={"az": value, "el": value},
                          largest={"az": largest, "el": largest})  # fmt: skip
    root = parse(plot_model.plot_envelope_maps(env, tmp_path / "e.svg"))
    images = elements(root, "image", "cells")
    assert len(images) == 2 and not elements(root, "rect", "cell")
    left, top, right, bottom = frames(root)[0]
    box = [float(images[0].get(k)) for k in ("x", "y", "width", "height")]
    np.testing.assert_allclose(box, [left, top, right - left, bottom - top], atol=0.011)
    uri = images[0].get("href")
    assert uri.startswith("data:image/png;base64,")
    pixels = np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))))
    assert pixels.shape == (41, 61, 3)
    want = colour(SEQUENTIAL, (value / value.max())[::-1].ravel())  # top row: el 85
    got = ["#{:02x}{:02x}{:02x}".format(*p) for p in pixels.reshape(-1, 3).tolist()]
    assert got == want
    darkness = -pixels.astype(int).sum(axis=2)[::-1]  # back to [el, az]
    order = np.argsort(value.ravel())
    assert np.all(np.diff(darkness.ravel()[order]) >= 0)


def test_a_histogram_with_a_non_finite_residual_counts_the_finite_ones(tmp_path):
    """Regression: numpy's bins of a NaN raise; the figure counts the finite residuals and
    puts its legend in the upper corner over the lower bars."""
    r_x, r_y = np.array([np.nan, -3.0, -2.9, -2.8, 1.0]), np.array([-3.0, -2.9, np.inf, 0.5, 1.0])
    root = parse(plot_pointing.plot_residual_histogram(r_x, r_y, tmp_path / "h.svg"))
    (frame,) = frames(root)
    _, y_of = axis_maps(root, frame)
    tops = [y_of(float(b.get("y"))) for b in elements(root, "rect", "bar")]
    assert round(sum(tops)) == 4 + 4
    legend = next(r for r in elements(root, "rect") if r.get("fill-opacity") == "0.8")
    assert float(legend.get("x")) > (frame[0] + frame[2]) / 2  # the tall bars are at the left


# ---------------------------------------------------------------- a grid's figures

_OMEGA = np.tile(np.arange(-20.0, 21.0, 5.0), 7)
_ALPHA = np.repeat(np.arange(-20.0, 11.0, 5.0), 9)


def _compensation(tmp_path, metadata=None):
    err = 0.01 * _OMEGA * _ALPHA
    missing = err.copy()
    missing[[3, 20]] = np.nan
    panels = {"before compensation": (err, "°"), "after η-only": (0.2 * missing, "°"),
              "after the full fit": (36.0 * np.sin(_OMEGA + _ALPHA), "arcsec")}  # fmt: skip
    path = plot_grid.plot_azimuth_compensation(_OMEGA, _ALPHA, panels, tmp_path / "a.svg",
                                               metadata=metadata)  # fmt: skip
    return parse(path), panels


def test_compensation_dots_lie_at_the_data_one_line_per_elevation(tmp_path):
    """Every pose's dot maps back, through its panel's tick labels, to its azimuth command
    and error; NaN poses have none; each panel one line per elevation; panels of one unit
    on one error axis, the other unit its own, labelled."""
    root, panels = _compensation(tmp_path)
    boxes = frames(root)
    assert len(boxes) == 3
    dots = centres(root, "pose")
    limits = []
    for frame, (value, _) in zip(boxes, panels.values(), strict=True):
        x_of, y_of = axis_maps(root, frame)
        drawn = inside(dots, frame)
        finite = np.isfinite(value)
        assert len(drawn) == finite.sum()
        got = np.array(sorted(zip(np.round(x_of(drawn[:, 0]), 6), y_of(drawn[:, 1]), strict=True)))
        want = np.array(sorted(zip(_OMEGA[finite], value[finite], strict=True)))
        np.testing.assert_allclose(got[:, 0], want[:, 0], atol=0.05)
        np.testing.assert_allclose(got[:, 1], want[:, 1], atol=0.003 * np.ptp(value[finite]))
        limits.append((y_of(frame[3]), y_of(frame[1])))
    assert len(elements(root, "polyline", "line")) == 3 * 7
    np.testing.assert_allclose(limits[0], limits[1])  # degrees: one axis
    assert abs(limits[2][1] - 36.0) < 0.2 * 36.0  # arcsec: its own, around its data
    texts = [t.text for t in elements(root, "text")]
    assert texts.count("azimuth error (°)") == 1 and texts.count("azimuth error (arcsec)") == 1


def test_compensation_legend_names_each_elevation_in_viridis_order(tmp_path):
    """The legend (first panel) lists the seven elevations under the command's label, each
    line's colour that of its dots: dark (low elevation) to light (high), monotone."""
    root, _ = _compensation(tmp_path)
    texts = {t.text for t in elements(root, "text", "legend-title")}
    assert texts == {"turntable elevation α (°)"}
    labels = [t.text for t in elements(root, "text", "legend-label")]
    assert labels == [f"{v:g}°" for v in np.unique(_ALPHA)]
    lines = elements(root, "polyline", "line")[:7]  # the first panel's, by elevation
    lightness = [_rgb(p.get("stroke")).sum() for p in lines]
    assert np.all(np.diff(lightness) > 0)
    left, top, right, bottom = frames(root)[0]
    on_first = [c for c in elements(root, "circle", "pose") if left <= float(c.get("cx")) <= right]
    y_of = axis_maps(root, frames(root)[0])[1]
    lowest = min(on_first, key=lambda c: y_of(float(c.get("cy"))))  # -1.4°: Ω 20, α -20
    assert lowest.get("fill") == lines[0].get("stroke")


def test_the_figure_records_what_it_was_drawn_from(tmp_path):
    info = {"Source": "isp-jax fit of grid.csv", "isp_jax.grid_sha256": "ab" * 32}
    root, _ = _compensation(tmp_path, metadata=info)
    assert metadata(root) == info
    assert metadata(parse(plot_grid.plot_residual_maps(_OMEGA, _ALPHA, {"az": _OMEGA},
                                                       tmp_path / "m.svg"))) == {}  # fmt: skip


def test_residual_map_squares_at_the_poses_red_positive_blue_negative(tmp_path):
    """Each measured pose's square maps back to its two commands; its colour runs from
    blue (negative) through white to red (positive), monotone in the residual, on a scale
    symmetric about 0 whose colour bar is labelled in arcsec; NaN poses are crosses
    (named), no square."""
    rng = np.random.default_rng(4)
    value = rng.normal(0.0, 3.0, _OMEGA.size)
    value[[5, 40]] = np.nan
    root = parse(plot_grid.plot_residual_maps(_OMEGA, _ALPHA, {"az": value, "el": -value},
                                              tmp_path / "m.svg"))  # fmt: skip
    boxes = frames(root)
    assert len(boxes) == 2
    at, fills = squares(root)
    missing = crosses(root)
    finite = np.isfinite(value)
    for frame, signed in zip(boxes, (value, -value), strict=True):
        x_of, y_of = axis_maps(root, frame)
        mine = [(x_of(x), y_of(y), f) for (x, y), f in zip(at, fills, strict=True)
                if frame[0] <= x <= frame[2]]  # fmt: skip
        assert len(mine) == finite.sum()
        by_pose = {(round(float(x)), round(float(y))): f for x, y, f in mine}
        assert set(by_pose) == set(
            zip(_OMEGA[finite].astype(int), _ALPHA[finite].astype(int), strict=True)
        )
        rgb = np.array([_rgb(by_pose[(int(o), int(a))])
                        for o, a in zip(_OMEGA[finite], _ALPHA[finite], strict=True)])  # fmt: skip
        v = signed[finite]
        hue = np.sign(rgb[:, 0] - rgb[:, 2])  # red or blue
        big = np.abs(v) > 0.5
        assert np.all(hue[big] == np.sign(v[big]))
        shade = hue * (765.0 - rgb.sum(axis=1))  # signed distance from white
        assert np.all(np.diff(shade[np.argsort(v)]) >= 0)
        drawn_x = inside(missing, frame)
        got = sorted(zip(np.round(x_of(drawn_x[:, 0])), np.round(y_of(drawn_x[:, 1])), strict=True))
        assert got == sorted(zip(_OMEGA[~finite], _ALPHA[~finite], strict=True))
    ticks = [number(t.text) for t in elements(root, "text", "ctick")]
    assert min(ticks) == -max(ticks) and max(ticks) <= np.nanmax(np.abs(value))
    texts = [t.text for t in elements(root, "text")]
    assert texts.count("residual (arcsec)") == 2 and texts.count("not measured") == 2
    assert "azimuth residual after the full fit" in texts


def test_a_map_of_unmeasured_poses_only_draws_their_crosses(tmp_path):
    """No finite residual: no square, a cross per pose, still a readable figure."""
    root = parse(plot_grid.plot_residual_maps(_OMEGA[:9], _ALPHA[:9], {"el": np.full(9, np.nan)},
                                              tmp_path / "m.svg"))  # fmt: skip
    assert squares(root)[0].size == 0 and len(crosses(root)) == 9
    assert len(frames(root)) == 1
