"""Measured grids: read, validate and write the CSV format of issue 4.

A grid file is a CSV with a header and one row per pose::

    # provenance comments (kept in Grid.comments)
    turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec
    -20,-20,-1523.1,12.4
    ...

The unit is part of each column name (``_deg``, ``_arcsec`` or ``_rad``), so
``readout_az_deg`` is as good as ``readout_az_arcsec``. The platform is
commanded to the opposite of the turntable angles unless the columns
``platform_az_*`` and ``platform_el_*`` are given (READING_NOTES, erratum 5).
Either readout column may be absent, and an empty readout cell means "not
measured" (NaN in the :class:`Grid`, masked out of fits).

Inside the library every angle is float64 radians. Decimal text is converted
to radians with one correctly rounded step (exact decimal arithmetic with a
50-digit pi), and :func:`write_grid` writes the shortest decimal that converts
back to the same double, so ``read_grid(write_grid(g)) == g`` bit for bit.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation, localcontext
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.outputs import atomic_write_text

__all__ = [
    "Grid",
    "read_grid",
    "write_grid",
    "paper_poses",
    "parse_grid_spec",
    "example_grid_path",
    "load_input",
    "sniff_format",
    "require_enough",
    "ANGLE_COLUMNS",
    "READOUT_COLUMNS",
]

ANGLE_COLUMNS = ("turntable_az", "turntable_el", "platform_az", "platform_el")
READOUT_COLUMNS = ("readout_az", "readout_el")
KNOWN_COLUMNS = ANGLE_COLUMNS + READOUT_COLUMNS
#: the unit written for each base column by :func:`write_grid`
CANONICAL_UNIT = {**dict.fromkeys(ANGLE_COLUMNS, "deg"), **dict.fromkeys(READOUT_COLUMNS, "arcsec")}

_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494")
#: radians per unit, as exact-enough decimals (50+ digits)
_RAD_PER_UNIT = {"rad": Decimal(1), "deg": _PI / 180, "arcsec": _PI / 648000}
_PRECISION = 60
#: a readout beyond this is almost surely a unit mistake (e.g. arcsec written as deg)
MAX_READOUT_DEG = 5.0
#: the most poses parse_grid_spec builds (a sweep of a million poses is already large)
MAX_SPEC_POSES = 1_000_000


@dataclass(frozen=True, eq=False)
class Grid:
    """A measured grid: commanded poses and autocollimator readouts, radians.

    Attributes:
        turntable_az, turntable_el, platform_az, platform_el: commanded joint
            angles of each pose, float64 radians, shape ``(n,)``.
        readout_az, readout_el: the autocollimator readouts, float64 radians,
            shape ``(n,)``, NaN where not measured; ``None`` when the file has
            no such column.
        source: where the grid came from (file path or a description).
        comments: the file's ``#`` comment lines, without the ``#``.
        lines: the file line of each pose (1-based), for messages.

    Two grids are equal (``==``) when they hold the same poses, readouts
    (bit for bit, NaN equal to NaN) and comments; ``source`` and ``lines``
    say where a grid was read from and are not compared.
    """

    turntable_az: np.ndarray
    turntable_el: np.ndarray
    platform_az: np.ndarray
    platform_el: np.ndarray
    readout_az: np.ndarray | None
    readout_el: np.ndarray | None
    source: str = "<memory>"
    comments: tuple[str, ...] = ()
    lines: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self):
        n = np.shape(self.turntable_az)
        for name in ANGLE_COLUMNS + READOUT_COLUMNS:
            value = getattr(self, name)
            if value is None and name in ANGLE_COLUMNS:
                raise ValueError(f"Grid.{name} is required")
            if value is not None:
                value = np.asarray(value, dtype=np.float64)
                if value.shape != n or value.ndim != 1:
                    raise ValueError(f"Grid.{name} has shape {value.shape}; expected {n}")
                object.__setattr__(self, name, value)
        if self.readout_az is None and self.readout_el is None:
            raise ValueError("a Grid needs at least one readout channel")
        lines = np.asarray(self.lines, dtype=np.int64)
        if lines.size == 0:
            lines = np.arange(1, n[0] + 1, dtype=np.int64)
        object.__setattr__(self, "lines", lines)
        object.__setattr__(self, "comments", tuple(self.comments))

    @property
    def n_poses(self) -> int:
        return int(self.turntable_az.shape[0])

    @property
    def channels(self) -> tuple[str, ...]:
        """The readout channels present, in ``("az", "el")`` order."""
        return tuple(c for c in ("az", "el") if getattr(self, f"readout_{c}") is not None)

    def readout(self, channel: str) -> np.ndarray:
        """The readout of ``channel`` (``"az"`` or ``"el"``), radians; InputError if absent."""
        if channel not in ("az", "el"):
            raise ValueError(f"channel must be 'az' or 'el', got {channel!r}")
        value = getattr(self, f"readout_{channel}")
        if value is None:
            raise InputError(f"the grid has no readout_{channel} column", path=self.source)
        return value

    def mask(self, channel: str) -> np.ndarray:
        """Boolean, True where ``channel`` was measured (all False if the column is absent)."""
        if channel not in ("az", "el"):
            raise ValueError(f"channel must be 'az' or 'el', got {channel!r}")
        value = getattr(self, f"readout_{channel}")
        if value is None:
            return np.zeros(self.n_poses, dtype=bool)
        return ~np.isnan(value)

    @property
    def n_used(self) -> int:
        """Number of measured readouts over all channels."""
        return int(sum(int(np.sum(self.mask(c))) for c in self.channels))

    def __eq__(self, other):
        if not isinstance(other, Grid):
            return NotImplemented
        if self.comments != other.comments:
            return False
        return all(_same(getattr(self, n), getattr(other, n)) for n in KNOWN_COLUMNS)

    __hash__ = None


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b, equal_nan=True))


# ---------------------------------------------------------------- number text


def _to_radians(text: str, unit: str) -> float:
    """Decimal ``text`` in ``unit`` -> float64 radians, correctly rounded (one rounding)."""
    with localcontext() as ctx:
        ctx.prec = _PRECISION
        return float(Decimal(text) * _RAD_PER_UNIT[unit])


def _from_radians(value_rad: float, unit: str) -> str:
    """The shortest decimal text in ``unit`` that :func:`_to_radians` maps back to ``value_rad``."""
    if math.isnan(value_rad):
        return ""
    if unit == "rad":
        return repr(float(value_rad))
    with localcontext() as ctx:
        ctx.prec = _PRECISION
        exact = Decimal(float(value_rad)) / _RAD_PER_UNIT[unit]
    # 15 significant digits already carry every decimal a person typed (float64 holds 15.9)
    for digits in range(15, 30):
        text = _format_decimal(exact, digits)
        if _to_radians(text, unit) == value_rad:
            return text
    raise ValueError(f"no decimal of up to 30 digits round-trips {value_rad!r}")


def _format_decimal(value: Decimal, digits: int) -> str:
    """``value`` rounded to ``digits`` significant digits, in plain (not exponent) notation."""
    with localcontext() as ctx:
        ctx.prec = digits
        rounded = +value
    text = format(rounded, "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def _parse_number(text: str, unit: str, *, path, line: int, column: str) -> float:
    """One cell -> radians, or an InputError naming the file, line and column."""
    low = text.strip().lower().lstrip("+-")
    if low in ("nan", "inf", "infinity", "snan", "qnan"):
        raise InputError(
            f"{text.strip()!r} is not a measurement; write an empty cell for a missing readout",
            path=path,
            line=line,
            column=column,
        )
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise InputError(
            f"{text.strip()!r} is not a number", path=path, line=line, column=column
        ) from None
    if not value.is_finite():
        raise InputError(f"{text!r} is not a finite number", path=path, line=line, column=column)
    return _to_radians(text.strip(), unit)


# ---------------------------------------------------------------- the header


def _split_column(name: str, *, path, line: int) -> tuple[str, str]:
    """``"readout_az_arcsec"`` -> ``("readout_az", "arcsec")``, or an InputError."""
    for unit in _RAD_PER_UNIT:
        if name.endswith("_" + unit):
            base = name[: -len(unit) - 1]
            if base in KNOWN_COLUMNS:
                return base, unit
    if name in KNOWN_COLUMNS:
        raise InputError(
            f"column {name!r} has no unit: name it {name}_deg, {name}_arcsec or {name}_rad",
            path=path,
            line=line,
            column=name,
        )
    base = name.rsplit("_", 1)[0]
    if base in KNOWN_COLUMNS:
        raise InputError(
            f"unknown unit in column {name!r}; the units are _deg, _arcsec and _rad",
            path=path,
            line=line,
            column=name,
        )
    raise InputError(
        f"unknown column {name!r}; the known columns are {', '.join(KNOWN_COLUMNS)}"
        " (each with a unit suffix _deg, _arcsec or _rad)",
        path=path,
        line=line,
        column=name,
    )


def _parse_header(cells: list[str], *, path, line: int) -> list[tuple[str, str, str]]:
    """Header cells -> ``[(column_name, base, unit), ...]`` with the required columns checked."""
    columns, seen = [], {}
    for cell in cells:
        name = cell.strip()
        if not name:
            raise InputError("empty column name in the header", path=path, line=line)
        base, unit = _split_column(name, path=path, line=line)
        if base in seen:
            raise InputError(
                f"column {name!r} repeats {seen[base]!r}", path=path, line=line, column=name
            )
        seen[base] = name
        columns.append((name, base, unit))
    _check_required(seen, path=path, line=line)
    return columns


def _check_required(seen: dict[str, str], *, path, line: int) -> None:
    for base in ("turntable_az", "turntable_el"):
        if base not in seen:
            raise InputError(
                f"missing column {base}_deg (or {base}_rad)", path=path, line=line, column=base
            )
    if ("platform_az" in seen) != ("platform_el" in seen):
        raise InputError(
            "give both platform_az_* and platform_el_* columns, or neither"
            " (then the platform is commanded to the opposite of the turntable)",
            path=path,
            line=line,
        )
    if not any(base in seen for base in READOUT_COLUMNS):
        raise InputError(
            "no readout column: give readout_az_arcsec and/or readout_el_arcsec",
            path=path,
            line=line,
        )


# ---------------------------------------------------------------- reading


def sniff_format(text: str) -> str:
    """``"tpoint"`` when ``text`` looks like a TPOINT run, else ``"grid"``.

    TPOINT files start with ``!`` comment lines and carry ``:`` option lines
    (``: ALTAZ``); a grid's comments start with ``#`` and its header has commas.
    """
    for raw in text.splitlines()[:200]:
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if stripped.startswith(":") and stripped[1:].strip()[:1].isalpha():
            return "tpoint"
        if stripped.startswith("!"):
            return "tpoint"
    return "grid"


def _data_lines(text: str, path):
    """Split ``text`` into (comments, header (line, cells), rows [(line, cells)])."""
    comments, header, rows = [], None, []
    for number, raw in enumerate(text.splitlines(), start=1):
        if raw.lstrip().startswith("#"):
            body = raw.lstrip()[1:]
            comments.append(body[1:] if body.startswith(" ") else body)
            continue
        if not raw.strip():
            continue
        cells = next(csv.reader([raw]))
        if header is None:
            header = (number, cells)
        else:
            rows.append((number, cells))
    if header is None:
        raise InputError("empty file: no header and no data rows", path=path)
    if not rows:
        raise InputError("no data rows after the header", path=path, line=header[0])
    return tuple(comments), header, rows


def _parse_rows(columns, rows, path) -> dict[str, np.ndarray]:
    """Data rows -> ``{base: radians}``; empty readout cells -> NaN, empty angles -> error."""
    values = {base: np.empty(len(rows)) for _, base, _ in columns}
    for i, (line, cells) in enumerate(rows):
        if len(cells) != len(columns):
            raise InputError(f"{len(cells)} cells for {len(columns)} columns", path=path, line=line)
        for cell, (name, base, unit) in zip(cells, columns, strict=True):
            values[base][i] = _parse_cell(cell, name, base, unit, path=path, line=line)
    return values


def _parse_cell(cell: str, name: str, base: str, unit: str, *, path, line: int) -> float:
    if cell.strip():
        return _parse_number(cell, unit, path=path, line=line, column=name)
    if base in READOUT_COLUMNS:
        return math.nan
    raise InputError(
        "empty angle cell: every pose needs its commanded angles",
        path=path,
        line=line,
        column=name,
    )


def _check_ranges(values, names, lines, path) -> None:
    """Physical ranges: elevations within +-90 deg, azimuths +-360 deg, readouts +-5 deg."""
    limits = {"az": 360.0, "el": 90.0}
    for base in ANGLE_COLUMNS:
        if base in values:
            _check_limit(values[base], limits[base[-2:]], names[base], lines, path, "")
    hint = " (almost surely a unit mistake: is this column arcsec rather than deg?)"
    for base in READOUT_COLUMNS:
        if base in values:
            _check_limit(values[base], MAX_READOUT_DEG, names[base], lines, path, hint)


def _check_limit(rad, limit_deg, column, lines, path, hint) -> None:
    deg = np.degrees(rad)
    bad = np.flatnonzero(np.abs(np.nan_to_num(deg)) > limit_deg)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{deg[i]:.6g} deg is outside [-{limit_deg:g}, {limit_deg:g}] deg{hint}",
            path=path,
            line=int(lines[i]),
            column=column,
        )


def _check_duplicates(poses: np.ndarray, lines: np.ndarray, path) -> None:
    """Two rows with the same turntable and platform angles are an error."""
    _, first, counts = np.unique(poses, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        dup = np.flatnonzero(np.all(poses == poses[first[np.argmax(counts > 1)]], axis=1))
        raise InputError(
            f"duplicate pose: lines {', '.join(str(int(lines[j])) for j in dup)}"
            " have the same turntable and platform angles",
            path=path,
            line=int(lines[dup[1]]),
        )


def read_grid(path: str | os.PathLike) -> Grid:
    """Read and validate a measured grid (module docstring); InputError on any bad input."""
    path = Path(path)
    text = read_user_text(path, "a CSV grid")
    if sniff_format(text) == "tpoint":
        raise InputError("this looks like a TPOINT file; use --format tpoint", path=path)
    comments, (header_line, header_cells), rows = _data_lines(text, path)
    columns = _parse_header(header_cells, path=path, line=header_line)
    values = _parse_rows(columns, rows, path)
    lines = np.array([line for line, _ in rows], dtype=np.int64)
    names = {base: name for name, base, _ in columns}
    _check_ranges(values, names, lines, path)
    if "platform_az" not in values:
        values["platform_az"] = -values["turntable_az"]
        values["platform_el"] = -values["turntable_el"]
    _check_duplicates(np.stack([values[b] for b in ANGLE_COLUMNS], axis=1), lines, path)
    return Grid(
        **{b: values[b] for b in ANGLE_COLUMNS},
        **{b: values.get(b) for b in READOUT_COLUMNS},
        source=str(path),
        comments=comments,
        lines=lines,
    )


# ---------------------------------------------------------------- writing


def _columns_to_write(grid: Grid) -> list[str]:
    bases = ["turntable_az", "turntable_el"]
    opposite = np.array_equal(grid.platform_az, -grid.turntable_az) and np.array_equal(
        grid.platform_el, -grid.turntable_el
    )
    if not opposite:
        bases += ["platform_az", "platform_el"]
    return bases + [b for b in READOUT_COLUMNS if getattr(grid, b) is not None]


def format_grid(grid: Grid, *, comments: tuple[str, ...] | list[str] = ()) -> str:
    """The text :func:`write_grid` writes: comments, header, one row per pose."""
    out = [f"# {c}" if c else "#" for c in (*grid.comments, *comments)]
    bases = _columns_to_write(grid)
    out.append(",".join(f"{b}_{CANONICAL_UNIT[b]}" for b in bases))
    for i in range(grid.n_poses):
        cells = (_from_radians(float(getattr(grid, b)[i]), CANONICAL_UNIT[b]) for b in bases)
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def write_grid(
    path: str | os.PathLike, grid: Grid, *, comments: tuple[str, ...] | list[str] = ()
) -> Path:
    """Write ``grid`` atomically in the CSV format (its comments, then ``comments``).

    Angles are written in degrees and readouts in arcseconds, each as the
    shortest decimal that reads back to the same float64 radians. The
    platform columns are written only when they are not the opposite of the
    turntable angles (the default a reader assumes).
    """
    path = Path(path)
    atomic_write_text(path, format_grid(grid, comments=comments))
    return path


# ---------------------------------------------------------------- poses


def paper_poses() -> tuple[np.ndarray, np.ndarray]:
    """The paper's 63 measurement poses ``(omega_rad, alpha_rad)`` (section "Experiment").

    Azimuth -20 to 20 deg step 5, elevation -20 to 10 deg step 5,
    elevation-major: for each elevation, all azimuths.
    """
    return parse_grid_spec("-20:20:5,-20:10:5")


def _parse_range(part: str, axis: str, limit: float, spec: str) -> np.ndarray:
    """``"A:B:STEP"`` (degrees, inclusive) -> the degrees of that range."""
    fields = part.split(":")
    if len(fields) != 3:
        raise InputError(f"grid spec {spec!r}: the {axis} range must be START:STOP:STEP")
    try:
        start, stop, step = (float(f) for f in fields)
    except ValueError:
        raise InputError(f"grid spec {spec!r}: {part!r} holds a non-number") from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise InputError(f"grid spec {spec!r}: {part!r} must be finite numbers")
    if step <= 0 or stop < start:
        raise InputError(f"grid spec {spec!r}: {axis} needs START <= STOP and STEP > 0")
    if max(abs(start), abs(stop)) > limit:
        raise InputError(f"grid spec {spec!r}: {axis} must lie within [-{limit:g}, {limit:g}] deg")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > MAX_SPEC_POSES:
        raise InputError(f"grid spec {spec!r}: {n} {axis} values is too many")
    return start + step * np.arange(n)


def parse_grid_spec(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """``"AZ0:AZ1:STEP,EL0:EL1:STEP"`` (degrees, inclusive) or ``"paper"`` -> poses, radians.

    Returns ``(omega_rad, alpha_rad)``, elevation-major (for each elevation,
    all azimuths), as :func:`paper_poses`.
    """
    if not isinstance(spec, str):
        raise ValueError(f"spec must be a str, got {type(spec).__name__}")
    if spec.strip().lower() == "paper":
        return paper_poses()
    parts = spec.replace(" ", "").split(",")
    if len(parts) != 2:
        raise InputError(f"grid spec {spec!r} must be 'paper' or AZ0:AZ1:STEP,EL0:EL1:STEP")
    az_deg = _parse_range(parts[0], "azimuth", 360.0, spec)
    el_deg = _parse_range(parts[1], "elevation", 90.0, spec)
    if az_deg.size * el_deg.size > MAX_SPEC_POSES:
        raise InputError(f"grid spec {spec!r}: {az_deg.size * el_deg.size} poses is too many")
    el_grid, az_grid = np.meshgrid(el_deg, az_deg, indexing="ij")
    return _deg_to_rad(az_grid.ravel()), _deg_to_rad(el_grid.ravel())


def _deg_to_rad(deg: np.ndarray) -> np.ndarray:
    """Degrees -> radians exactly as the CSV reader converts them (one rounding), so that a
    simulated grid writes 15, not 14.999999999999998 (``np.deg2rad`` rounds twice)."""
    return np.array([_to_radians(repr(float(d)), "deg") for d in deg], dtype=np.float64)


def example_grid_path() -> Path:
    """The simulated example grid embedded in the package (the paper's 63 poses)."""
    import isp_jax

    return Path(isp_jax.__file__).parent / "examples" / "paper_grid_simulated.csv"


# ---------------------------------------------------------------- entry points


def load_input(path: str | os.PathLike, format: str | None = None):
    """A measured grid (:class:`Grid`) or a TPOINT run (``PointingRun``) from ``path``.

    ``format`` is ``"grid"``, ``"tpoint"`` or ``None`` (detected from the
    file: a TPOINT run has ``!`` comments and a ``: ALTAZ`` option line).
    """
    if format not in (None, "grid", "tpoint"):
        raise InputError(f"format must be 'grid' or 'tpoint', got {format!r}")
    path = Path(path)
    if format is None:
        # Latin-1 is allowed while sniffing: a TPOINT run may be Latin-1, a grid is then
        # re-read strictly as UTF-8 by read_grid.
        format = sniff_format(read_user_text(path, "a grid or run", latin1_fallback=True))
    if format == "tpoint":
        from isp_jax.pointing.tpoint_file import read_tpoint

        return read_tpoint(path)
    return read_grid(path)


def require_enough(grid_or_n_used, n_free: int, path=None) -> None:
    """InputError unless there are at least as many usable readouts as free parameters.

    ``grid_or_n_used`` is a :class:`Grid`, anything with an ``n_used``
    attribute (a ``Problem``), or the count itself.
    """
    if hasattr(grid_or_n_used, "n_used"):
        n_used = int(grid_or_n_used.n_used)
        if path is None:
            path = getattr(grid_or_n_used, "source", None)
    else:
        n_used = int(grid_or_n_used)
    if n_used < n_free:
        raise InputError(
            f"{n_used} usable readouts for {n_free} free parameters: measure more poses"
            " or fix some terms (--free)",
            path=path,
        )
