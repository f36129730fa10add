"""A small SVG figure layer, numpy and the standard library only: the fit's figures drawn in
the command's own process, without importing matplotlib (the largest part of a pointing
fit's process before).

- :class:`Figure`: the document (sized in px, ``viewBox``), its text, colour bars, panels
  and metadata (what it was drawn from); :meth:`Figure.save` writes it;
- :class:`Panel`: a rectangle of the figure with linear x and y ranges: markers, lines,
  arrows (quiver), bars, heat-map cells, squares at points and crosses (a grid's poses
  and its unmeasured ones), a legend, and its frame with ticks, tick labels,
  axis labels, grid lines and title; :func:`sky_frame`: the polar sky map's rings and
  spokes instead of a frame (ticks, colours: :mod:`isp_jax.report.svg_scales`);
- :class:`SvgFile`: a written figure's path that a notebook shows (``_repr_svg_``).

The output is deterministic: coordinates are rounded to 0.01 px, text is escaped, fonts
are the generic ``sans-serif``. Elements a test reads carry a ``class``: ``frame`` (a
panel's rectangle), ``xtick``/``ytick`` (tick labels), ``star``/``masked`` (markers),
``arrow`` (a quiver polygon: tail, head, tip), ``bar``, ``cell`` (a heat map's rect) or
``cells`` (its image), ``peak``, ``line`` (a polyline of data), ``pose`` (a grid's pose:
a dot on a line, or a square coloured by its value), ``missing`` (a cross), ``legend``.
The metadata is ``<isp:entry key="...">`` elements (namespace :data:`METADATA_NS`) in the
``<metadata>``.
"""

from __future__ import annotations

import base64
import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from isp_jax.report.svg_scales import BLUE, CYAN, colour, nice_ticks, png, rgb_levels, tick_label

__all__ = ["Figure", "Panel", "sky_frame", "SvgFile", "METADATA_NS"]

#: the most heat-map cells drawn as rects (more, on a regular grid: one image)
MAX_RECTS = 1024

#: the namespace of the figure's metadata entries
METADATA_NS = "urn:isp-jax:figure"


def _n(value: float) -> str:
    """A coordinate rounded to 0.01 px, without trailing zeros (``-0`` written ``0``)."""
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _even(px) -> bool:
    """Edges (px) evenly spaced to 0.05 px: cells a PNG's pixels can be."""
    steps = np.diff(np.asarray(px, float))
    return bool(steps.size) and float(np.ptp(steps)) <= 0.05


def _text(x, y, text, *, size=13.0, anchor="middle", fill="#000000", rotate=None,
          baseline="central", cls=None, weight=None) -> str:  # fmt: skip
    attrs = f'x="{_n(x)}" y="{_n(y)}" font-size="{_n(size)}" text-anchor="{anchor}"'
    attrs += f' dominant-baseline="{baseline}"' if baseline else ""
    attrs += "" if fill == "#000000" else f' fill="{fill}"'
    attrs += f' font-weight="{weight}"' if weight else ""
    attrs += f' transform="rotate({_n(rotate)} {_n(x)} {_n(y)})"' if rotate else ""
    attrs += f' class="{cls}"' if cls else ""
    return f"<text {attrs}>{html.escape(str(text), quote=False)}</text>"


class Figure:
    """An SVG document ``width`` x ``height`` px; elements are appended in drawing order.
    ``metadata``: text entries (key -> value) written into the document's ``<metadata>``."""

    def __init__(self, width: float, height: float, metadata: dict[str, str] | None = None):
        self.width, self.height = float(width), float(height)
        self.parts: list[str] = []
        self.metadata = dict(metadata or {})

    def add(self, element: str) -> None:
        self.parts.append(element)

    def text(self, x, y, text, **style) -> None:
        """``text`` at ``(x, y)`` px: ``size``, ``anchor``, ``fill``, ``rotate`` (degrees,
        clockwise), ``baseline``, ``weight``, ``cls``."""
        self.add(_text(x, y, text, **style))

    def panel(self, left, top, width, height, xlim, ylim) -> Panel:
        """A :class:`Panel` at ``(left, top)`` px of ``width`` x ``height`` px showing
        ``xlim`` x ``ylim`` in data units."""
        return Panel(self, left, top, width, height, xlim, ylim)

    def colour_bar(self, left, top, width, height, cmap, lo, hi, label, *, ticks=None) -> None:
        """A vertical colour bar of ``cmap`` over ``lo..hi`` (bottom to top), its ticks at
        the right and ``label`` beside them, rotated."""
        strips = 128
        edges = np.linspace(top + height, top, strips + 1)
        fills = colour(cmap, (np.arange(strips) + 0.5) / strips)
        for k, fill in enumerate(fills):  # slightly overlapped: no hairline between strips
            self.add(f'<rect x="{_n(left)}" y="{_n(edges[k + 1])}" width="{_n(width)}" '
                     f'height="{_n(edges[k] - edges[k + 1] + 0.6)}" fill="{fill}"/>')  # fmt: skip
        self.add(f'<rect x="{_n(left)}" y="{_n(top)}" width="{_n(width)}" height="{_n(height)}"'
                 ' fill="none" stroke="#000000" stroke-width="0.8"/>')  # fmt: skip
        ticks = nice_ticks(lo, hi, count=8) if ticks is None else ticks
        step = float(np.min(np.diff(ticks))) if len(ticks) > 1 else 1.0
        widest = 0
        for t in ticks:
            y = top + height * (1.0 - (t - lo) / (hi - lo))
            self.add(f'<line x1="{_n(left + width)}" y1="{_n(y)}" x2="{_n(left + width + 4)}" '
                     f'y2="{_n(y)}" stroke="#000000" stroke-width="0.8"/>')  # fmt: skip
            text = tick_label(t, step)
            widest = max(widest, len(text))
            self.text(left + width + 7, y, text, size=12, anchor="start", cls="ctick")
        x = left + width + 14 + 7.2 * widest
        self.text(x, top + height / 2, label, size=13, rotate=-90)

    def svg(self) -> str:
        """The document's text."""
        head = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{_n(self.width)}" '
                f'height="{_n(self.height)}" viewBox="0 0 {_n(self.width)} {_n(self.height)}" '
                'font-family="sans-serif">')  # fmt: skip
        background = f'<rect width="{_n(self.width)}" height="{_n(self.height)}" fill="#ffffff"/>'
        return "\n".join([head, *self._metadata(), background, *self.parts, "</svg>"]) + "\n"

    def _metadata(self) -> list[str]:
        if not self.metadata:
            return []
        entries = "".join(f'<isp:entry key="{html.escape(str(k))}">'
                          f"{html.escape(str(v), quote=False)}</isp:entry>"
                          for k, v in self.metadata.items())  # fmt: skip
        return [f'<metadata xmlns:isp="{METADATA_NS}">{entries}</metadata>']

    def save(self, path) -> Path:
        """Write the document to ``path`` (UTF-8); the path."""
        path = Path(path)
        path.write_text(self.svg(), encoding="utf-8")
        return path


def _points(xy) -> str:
    return " ".join(f"{_n(x)},{_n(y)}" for x, y in xy)


class Panel:
    """A rectangle of a :class:`Figure` with linear axes: data ``xlim`` x ``ylim`` mapped
    onto ``width`` x ``height`` px at ``(left, top)``, y upward."""

    def __init__(self, figure, left, top, width, height, xlim, ylim):
        self.figure = figure
        self.left, self.top, self.width, self.height = map(float, (left, top, width, height))
        self.xlim, self.ylim = tuple(map(float, xlim)), tuple(map(float, ylim))

    def x(self, value) -> np.ndarray:
        """Data x -> px."""
        lo, hi = self.xlim
        return self.left + (np.asarray(value, float) - lo) / (hi - lo) * self.width

    def y(self, value) -> np.ndarray:
        """Data y -> px (upward)."""
        lo, hi = self.ylim
        return self.top + (1.0 - (np.asarray(value, float) - lo) / (hi - lo)) * self.height

    def add(self, element: str) -> None:
        self.figure.add(element)

    def text(self, x, y, text, **style) -> None:
        """``text`` at data ``(x, y)`` (style as :meth:`Figure.text`)."""
        self.figure.text(float(self.x(x)), float(self.y(y)), text, **style)

    def markers(self, x, y, *, fill=BLUE, hollow=False, radius=3.0, fills=None, cls=None) -> None:
        """Round markers at data ``(x, y)``: filled (``fills``: one colour each), or
        ``hollow`` rings (masked stars)."""
        cls = cls or ("masked" if hollow else "star")
        style = f'fill="none" stroke="{fill}" stroke-width="1.1"' if hollow else None
        fills = [fill] * np.size(x) if fills is None else fills
        for px, py, f in zip(self.x(x).ravel(), self.y(y).ravel(), fills, strict=True):
            paint = style or f'fill="{f}"'
            self.add(f'<circle class="{cls}" cx="{_n(px)}" cy="{_n(py)}" r="{_n(radius)}" '
                     f"{paint}/>")  # fmt: skip

    def star(self, x, y, *, fill=CYAN, radius=9.0) -> None:
        """A five-pointed star at data ``(x, y)``, edged black (a map's largest value)."""
        cx, cy = float(self.x(x)), float(self.y(y))
        angles = np.pi / 2 + np.arange(10) * np.pi / 5
        r = np.where(np.arange(10) % 2 == 0, radius, 0.4 * radius)
        corners = zip(cx + r * np.cos(angles), cy - r * np.sin(angles), strict=True)
        self.add(f'<polygon class="peak" points="{_points(corners)}" fill="{fill}" '
                 'stroke="#000000" stroke-width="0.8"/>')  # fmt: skip

    def polyline(self, x, y, *, stroke="#000000", width=1.0, cls=None) -> None:
        xy = zip(self.x(x), self.y(y), strict=True)
        attrs = f' class="{cls}"' if cls else ""
        self.add(f'<polyline{attrs} points="{_points(xy)}" fill="none" stroke="{stroke}" '
                 f'stroke-width="{_n(width)}"/>')  # fmt: skip

    def squares(self, x, y, fills, *, side=16.0, stroke="#4d4d4d") -> None:
        """Squares ``side`` px wide centred on data ``(x, y)``, one fill each, edged thinly
        (a grid's poses coloured by a value)."""
        h = side / 2.0
        for px, py, f in zip(self.x(x).ravel(), self.y(y).ravel(), fills, strict=True):
            self.add(f'<rect class="pose" x="{_n(px - h)}" y="{_n(py - h)}" width="{_n(side)}" '
                     f'height="{_n(side)}" fill="{f}" stroke="{stroke}" '
                     'stroke-width="0.5"/>')  # fmt: skip

    def crosses(self, x, y, *, size=8.0, stroke="#666666") -> None:
        """Crosses ``size`` px wide at data ``(x, y)`` (poses not measured)."""
        h = size / 2.0
        for px, py in zip(self.x(x).ravel(), self.y(y).ravel(), strict=True):
            self.add(f'<path class="missing" d="M{_n(px - h)} {_n(py - h)}L{_n(px + h)} '
                     f'{_n(py + h)}M{_n(px - h)} {_n(py + h)}L{_n(px + h)} {_n(py - h)}" '
                     f'stroke="{stroke}" stroke-width="1.3"/>')  # fmt: skip

    def hline(self, y, *, stroke="#b3b3b3", width=1.0) -> None:
        self.polyline(self.xlim, [y, y], stroke=stroke, width=width)

    def arrows(self, x, y, dx, dy, *, width=2.4, fill="#000000") -> None:
        """Quiver arrows from data ``(x, y)`` by data ``(dx, dy)``: a shaft ``width`` px
        wide, a head 3 widths wide and 4.5 long (as matplotlib's quiver), the whole arrow
        shrunk where it is shorter than its head."""
        x0, y0 = self.x(x), self.y(y)
        x1, y1 = self.x(np.asarray(x) + dx), self.y(np.asarray(y) + dy)
        for ax, ay, bx, by in zip(x0, y0, x1, y1, strict=True):
            length = math.hypot(bx - ax, by - ay)
            if length < 1e-3:
                continue
            ux, uy = (bx - ax) / length, (by - ay) / length
            scale = min(1.0, length / (4.5 * width))
            w, head, half = 0.5 * width * scale, 4.5 * width * scale, 1.5 * width * scale
            nx, ny = bx - ux * head, by - uy * head  # where the head starts
            corners = [(ax - uy * w, ay + ux * w), (nx - uy * w, ny + ux * w),
                       (nx - uy * half, ny + ux * half), (bx, by),
                       (nx + uy * half, ny - ux * half), (nx + uy * w, ny - ux * w),
                       (ax + uy * w, ay - ux * w)]  # fmt: skip
            self.add(f'<polygon class="arrow" points="{_points(corners)}" fill="{fill}"/>')

    def bars(self, edges, heights, *, fill=BLUE, opacity=1.0) -> None:
        """Histogram bars over ``edges`` (n + 1) of ``heights`` (n), from 0."""
        edges, heights = np.asarray(edges, float), np.asarray(heights, float)
        x, base = self.x(edges), float(self.y(0.0))
        paint = f'fill="{fill}"' + ("" if opacity == 1.0 else f' fill-opacity="{_n(opacity)}"')
        for k, h in enumerate(heights):
            top = float(self.y(h))
            self.add(f'<rect class="bar" x="{_n(x[k])}" y="{_n(top)}" width='
                     f'"{_n(x[k + 1] - x[k])}" height="{_n(base - top)}" {paint}/>')  # fmt: skip

    def cells(self, x_edges, y_edges, values, cmap, lo, hi) -> None:
        """Heat-map cells: ``values[j, i]`` fills ``x_edges[i..i+1]`` x ``y_edges[j..j+1]``
        in ``cmap`` over ``lo..hi`` (NaN white). Up to :data:`MAX_RECTS` cells, or on
        unevenly spaced edges, each row's runs of one colour are rects (a test reads their
        fills); more cells on a regular grid are one embedded PNG of a pixel per cell,
        drawn unsmoothed (an envelope map: 3721 cells would be 400 kB of rects)."""
        values = np.asarray(values, float)
        x, y = self.x(x_edges), self.y(y_edges)
        if values.size > MAX_RECTS and _even(x) and _even(y):
            self._raster(x, y, values, cmap, lo, hi)
            return
        for j, row in enumerate(values):
            fills = colour(cmap, (row - lo) / (hi - lo))
            i = 0
            while i < len(row):
                end = i + 1
                while end < len(row) and fills[end] == fills[i]:
                    end += 1
                top, bottom = sorted((y[j], y[j + 1]))
                self.add(f'<rect class="cell" x="{_n(x[i])}" y="{_n(top)}" '
                         f'width="{_n(x[end] - x[i])}" height="{_n(bottom - top)}" '
                         f'fill="{fills[i]}" shape-rendering="crispEdges"/>')  # fmt: skip
                i = end

    def _raster(self, x, y, values, cmap, lo, hi) -> None:
        rgb = rgb_levels(cmap, (values - lo) / (hi - lo))
        rgb = rgb[::-1] if y[-1] < y[0] else rgb  # the image's first row is the top one
        rgb = rgb[:, ::-1] if x[-1] < x[0] else rgb
        uri = "data:image/png;base64," + base64.b64encode(png(rgb)).decode("ascii")
        left, top = min(x[0], x[-1]), min(y[0], y[-1])
        self.add(f'<image class="cells" x="{_n(left)}" y="{_n(top)}" '
                 f'width="{_n(abs(x[-1] - x[0]))}" height="{_n(abs(y[-1] - y[0]))}" '
                 f'preserveAspectRatio="none" style="image-rendering:pixelated" '
                 f'href="{uri}"/>')  # fmt: skip

    def _corner(self, corner, width, height) -> tuple[float, float]:
        left = self.left + 8 if "left" in corner else self.left + self.width - 8 - width
        top = self.top + 8 if "upper" in corner else self.top + self.height - 8 - height
        return left, top

    def legend(self, entries, *, corner="upper left", title="", avoid=None) -> None:
        """A boxed legend of ``entries`` ``(label, kind, colour)`` (kind ``"patch"``,
        ``"dot"``, ``"line"`` (a line through a dot) or ``"cross"``) in a corner of the
        panel, under an optional ``title``; ``corner="best"``: the corner whose box covers
        the fewest of the data points ``avoid`` ``(x, y)``."""
        head = 18 if title else 0
        widest = max(6.4 * max(len(label) for label, _, _ in entries) + 34, 6.4 * len(title) + 16)
        width, height = widest, 8 + head + 18 * len(entries)
        if corner == "best":
            px, py = self.x(avoid[0]), self.y(avoid[1])

            def covered(name):
                x0, y0 = self._corner(name, width, height)
                return int(np.sum((px >= x0) & (px <= x0 + width) & (py >= y0)
                                  & (py <= y0 + height)))  # fmt: skip

            corners = ("upper right", "upper left", "lower left", "lower right")
            corner = min(corners, key=covered)  # the first of the least covered
        left, top = self._corner(corner, width, height)
        self.add(f'<rect class="legend" x="{_n(left)}" y="{_n(top)}" width="{_n(width)}" '
                 f'height="{_n(height)}" fill="#ffffff" fill-opacity="0.8" stroke="#cccccc" '
                 'rx="3"/>')  # fmt: skip
        if title:
            self.figure.text(left + width / 2, top + 13, title, size=11, cls="legend-title")
        for k, (label, kind, paint) in enumerate(entries):
            y, mid = top + head + 13 + 18 * k, left + 17
            if kind == "patch":
                self.add(f'<rect x="{_n(left + 8)}" y="{_n(y - 5)}" width="18" height="10" '
                         f'fill="{paint}" fill-opacity="0.6"/>')  # fmt: skip
            elif kind == "cross":
                self.add(f'<path d="M{_n(mid - 4)} {_n(y - 4)}L{_n(mid + 4)} {_n(y + 4)}'
                         f'M{_n(mid - 4)} {_n(y + 4)}L{_n(mid + 4)} {_n(y - 4)}" '
                         f'stroke="{paint}" stroke-width="1.3"/>')  # fmt: skip
            else:
                if kind == "line":
                    self.add(f'<line x1="{_n(left + 7)}" y1="{_n(y)}" x2="{_n(left + 27)}" '
                             f'y2="{_n(y)}" stroke="{paint}" stroke-width="1.3"/>')  # fmt: skip
                self.add(f'<circle cx="{_n(mid)}" cy="{_n(y)}" r="3" fill="{paint}"/>')
            self.figure.text(left + 32, y, label, size=11, anchor="start", cls="legend-label")

    def frame(self, xticks, yticks, *, xlabel="", ylabel="", title="", grid=False,
              xnames=None, ynames=None, ylabels=True, rotate_x=0.0) -> None:  # fmt: skip
        """The panel's box, its ticks (labelled by :func:`tick_label`, or by ``xnames`` /
        ``ynames`` for categories), optional grid lines, axis labels and title."""
        f, left, top, right, bottom = self.figure, self.left, self.top, self.left + self.width, \
            self.top + self.height  # fmt: skip
        xs, ys = self.x(xticks), self.y(yticks)
        if grid:
            for px in xs:
                self.add(f'<line x1="{_n(px)}" y1="{_n(top)}" x2="{_n(px)}" y2="{_n(bottom)}" '
                         'stroke="#dddddd" stroke-width="0.8"/>')  # fmt: skip
            for py in ys:
                self.add(f'<line x1="{_n(left)}" y1="{_n(py)}" x2="{_n(right)}" y2="{_n(py)}" '
                         'stroke="#dddddd" stroke-width="0.8"/>')  # fmt: skip
        self.add(f'<rect class="frame" x="{_n(left)}" y="{_n(top)}" width="{_n(self.width)}" '
                 f'height="{_n(self.height)}" fill="none" stroke="#000000"/>')  # fmt: skip
        xstep = float(np.min(np.diff(xticks))) if len(xticks) > 1 else 1.0
        ystep = float(np.min(np.diff(yticks))) if len(yticks) > 1 else 1.0
        for k, px in enumerate(xs):
            self.add(f'<line x1="{_n(px)}" y1="{_n(bottom)}" x2="{_n(px)}" y2="{_n(bottom + 5)}" '
                     'stroke="#000000" stroke-width="0.8"/>')  # fmt: skip
            label = tick_label(xticks[k], xstep) if xnames is None else xnames[k]
            if rotate_x:
                f.text(px + 4, bottom + 10, label, size=11, anchor="end", rotate=-rotate_x,
                       cls="xtick")  # fmt: skip
            else:
                f.text(px, bottom + 16, label, size=12, cls="xtick")
        for k, py in enumerate(ys):
            self.add(f'<line x1="{_n(left - 5)}" y1="{_n(py)}" x2="{_n(left)}" y2="{_n(py)}" '
                     'stroke="#000000" stroke-width="0.8"/>')  # fmt: skip
            if ylabels:
                label = tick_label(yticks[k], ystep) if ynames is None else ynames[k]
                f.text(left - 8, py, label, size=12 if ynames is None else 11, anchor="end",
                       cls="ytick")  # fmt: skip
        if xlabel:
            f.text((left + right) / 2, bottom + 38, xlabel, size=13)
        if ylabel:
            widest = max((len(tick_label(t, ystep)) for t in yticks), default=1) if ylabels else 0
            f.text(left - 16 - 7.2 * widest, (top + bottom) / 2, ylabel, size=13, rotate=-90)
        if title:
            f.text((left + right) / 2, top - 12, title, size=14)


def sky_frame(panel: Panel, title: str) -> None:
    """The polar sky map of a panel spanning -100..100 (zenith distance, degrees): rings
    at elevations 60, 30 and 0 degrees labelled, spokes every 45 degrees of azimuth, N
    up, E right, S, W, and the title above."""
    ring = np.linspace(0.0, 2.0 * np.pi, 181)
    for zd in (30, 60, 90):
        panel.polyline(zd * np.sin(ring), zd * np.cos(ring), stroke="#cccccc", width=0.9)
        panel.text(zd * 0.71, zd * 0.71, f"{90 - zd}°", size=11, fill="#808080", anchor="start")
    for az in np.radians(np.arange(0, 360, 45)):
        panel.polyline([0.0, 90 * np.sin(az)], [0.0, 90 * np.cos(az)], stroke="#e6e6e6",
                       width=0.8)  # fmt: skip
    for label, (x, y) in {"N": (0, 95), "E": (95, 0), "S": (0, -95), "W": (-95, 0)}.items():
        panel.text(x, y, label, size=14)
    panel.figure.text(panel.left + panel.width / 2, panel.top - 12, title, size=15)


@dataclass(frozen=True)
class SvgFile:
    """A written SVG figure: its ``path`` (``os.fspath`` of it too), shown inline by a
    notebook (IPython calls ``_repr_svg_``)."""

    path: Path

    def __fspath__(self) -> str:
        return str(self.path)

    def _repr_svg_(self) -> str:
        return self.path.read_text(encoding="utf-8")
