"""The grid CSV format's reader object, :class:`GridCsv` (registered in :mod:`isp_jax.io.formats`).

Detecting a format asks every reader about a file's lines, so the readers are imported
with the registry; this one is light: it reads a grid through
:func:`isp_jax.io.grid_csv.read_grid_csv`, loaded when a grid is read (a pointing run's
fit loads none of the grid machinery).
"""

from __future__ import annotations

from isp_jax.io.format_base import SURE, InputFormat

__all__ = ["GridCsv", "ANGLE_UNITS"]

#: the units of a grid's angle columns (``<name>_<unit>``), those of
#: :data:`isp_jax.io.angle_text.RAD_PER_UNIT`
ANGLE_UNITS = ("rad", "deg", "arcsec")
_UNIT_SUFFIXES = tuple(f"_{unit}" for unit in ANGLE_UNITS)


class GridCsv(InputFormat):
    """The grid CSV format (:mod:`isp_jax.io.grid_csv`): a header of unit-suffixed columns
    decides."""

    name = "grid"
    help = "measured grid CSV"

    def sniff_line(self, line: str) -> int:
        cells = line.split(",")
        return SURE if len(cells) > 1 and any(c.strip().endswith(_UNIT_SUFFIXES)
                                              for c in cells) else 0  # fmt: skip

    def read(self, path, setup="paper"):
        from isp_jax.io.grid_csv import read_grid_csv  # lazy: module docstring

        return read_grid_csv(path, setup)
