"""How the SVG figures (:mod:`isp_jax.report.svg`) turn numbers into positions, labels and
colours: numpy and the standard library only.

- :func:`data_range`: an axis range over the data with matplotlib's margins,
  :func:`nice_ticks`: the 1-2-5 ticks inside a range, :func:`tick_label` (the decimals
  the step needs, matplotlib's minus sign);
- :data:`DIVERGING` (red-blue, as matplotlib's ``RdBu_r``), :data:`SEQUENTIAL` (as
  ``magma_r``), :data:`VIRIDIS` (lines of an ordered family), :func:`colour` (quantised
  to :data:`LEVELS` levels, as matplotlib's look-up tables) and :func:`png` (an image of
  a pixel per heat-map cell);
- the palette: matplotlib's default colours (``BLUE``, ``ORANGE``, ...).
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np

from isp_jax.runtime.caches import bounded_cache

__all__ = ["data_range", "nice_ticks", "tick_label", "DIVERGING", "SEQUENTIAL", "VIRIDIS",
           "LEVELS", "colour", "rgb_levels", "png", "BLUE", "ORANGE", "GREEN", "CYAN",
           "GREY"]  # fmt: skip

#: matplotlib's default cycle and greys, so the figures read as before
BLUE, ORANGE, GREEN, CYAN, GREY = "#1f77b4", "#ff7f0e", "#2ca02c", "#17becf", "#999999"

#: ColorBrewer's RdBu (matplotlib's ``RdBu_r`` order): -1 dark blue, 0 white, +1 dark red
DIVERGING = ("#053061", "#2166ac", "#4393c3", "#92c5de", "#d1e5f0", "#f7f7f7", "#fddbc7",
             "#f4a582", "#d6604d", "#b2182b", "#67001f")  # fmt: skip
#: matplotlib's magma at nine points, reversed (``magma_r``): 0 pale yellow, 1 black
SEQUENTIAL = ("#fcfdbf", "#fec287", "#fb8861", "#e65164", "#b63679", "#832681", "#51127c",
              "#1d1147", "#000004")  # fmt: skip
#: matplotlib's viridis at nine points: 0 dark purple, 1 yellow (one line per value)
VIRIDIS = ("#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80", "#5ec962",
           "#addc30", "#fde725")  # fmt: skip

#: colour levels of a map (matplotlib's look-up tables have 256)
LEVELS = 256


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[k : k + 2], 16) for k in (1, 3, 5)], float)


@bounded_cache(16)
def _table_rgb(cmap: tuple[str, ...]) -> np.ndarray:
    """The :data:`LEVELS` colours of ``cmap`` (RGB bytes), linear between its stops."""
    stops = np.array([_rgb(c) for c in cmap])
    where, level = np.linspace(0.0, 1.0, len(cmap)), np.linspace(0.0, 1.0, LEVELS)
    rgb = np.column_stack([np.interp(level, where, stops[:, k]) for k in range(3)])
    return np.round(rgb).astype(np.uint8)


@bounded_cache(16)
def _table(cmap: tuple[str, ...]) -> tuple[str, ...]:
    return tuple("#{:02x}{:02x}{:02x}".format(*c) for c in _table_rgb(cmap).tolist())


def _levels(t) -> np.ndarray:
    """``t`` (0..1, clipped; NaN as 0) as colour levels 0..LEVELS-1."""
    t = np.nan_to_num(np.asarray(t, float), nan=0.0)
    return np.round(np.clip(t, 0.0, 1.0) * (LEVELS - 1)).astype(int)


def rgb_levels(cmap: tuple[str, ...], t) -> np.ndarray:
    """:func:`colour` as RGB bytes (``t``'s shape, then 3), NaN white."""
    t = np.asarray(t, float)
    rgb = _table_rgb(tuple(cmap))[_levels(t)]
    rgb[np.isnan(t)] = 255
    return rgb


def colour(cmap: tuple[str, ...], t) -> list[str]:
    """The colours of ``t`` (0..1, clipped; NaN white) on ``cmap``, interpolated linearly
    between its stops and quantised to :data:`LEVELS` levels, as ``#rrggbb``."""
    t = np.atleast_1d(np.asarray(t, float))
    level, table = _levels(t), _table(tuple(cmap))
    return [
        ("#ffffff" if nan else table[k])
        for k, nan in zip(level.tolist(), np.isnan(t).tolist(), strict=True)
    ]


def tick_label(value: float, step: float) -> str:
    """A tick's label with the decimals its step needs, minus as U+2212 (as matplotlib)."""
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    text = f"{0.0 if abs(value) < step * 1e-9 else value:.{decimals}f}"
    return text.replace("-", "\u2212")


def _step(span: float, count: int) -> float:
    """The 1-2-5 step giving about ``count`` intervals over ``span``."""
    raw = span / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    return next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw * (1 - 1e-9))


def data_range(*values, pad: float = 0.05) -> tuple[float, float]:
    """The axis range of ``values`` (finite ones): their extent widened by ``pad`` of it on
    each side, as matplotlib's margins, except a limit at 0 (bars, half-widths); a single
    value gets a range around it."""
    finite = np.concatenate([np.ravel(np.asarray(v, float)) for v in values] or [np.zeros(0)])
    finite = finite[np.isfinite(finite)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        half = 0.5 * max(abs(lo), 1.0)
        return lo - half, hi + half
    span = hi - lo
    return (lo if lo == 0.0 else lo - pad * span), (hi if hi == 0.0 else hi + pad * span)


def nice_ticks(lo: float, hi: float, *, count: int = 8) -> np.ndarray:
    """Ticks at the 1-2-5 step giving at most about ``count`` intervals, inside
    ``[lo, hi]`` (:func:`data_range`: they then cover the data to within a step)."""
    step = _step(float(hi) - float(lo), count)
    first, last = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    return np.arange(first, last + 1) * step


def png(rgb: np.ndarray) -> bytes:
    """An 8-bit RGB PNG of ``rgb`` ``(rows, columns, 3)``, by zlib (deterministic)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    rows, columns = rgb.shape[:2]
    raw = b"".join(b"\x00" + row.tobytes() for row in np.ascontiguousarray(rgb, np.uint8))
    head = struct.pack(">IIBBBBB", columns, rows, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(raw, 9))
            + chunk(b"IEND", b""))  # fmt: skip
