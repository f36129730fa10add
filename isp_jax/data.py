"""Measured grids: read, validate and write the grid CSV format, for any setup.

A grid file is a CSV with a header and one row per pose::

    # provenance comments (kept in Grid.comments)
    turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec
    -20,-20,-1523.1,12.4
    ...

The command columns are ``<command>_<unit>`` for each joint command of the setup
(:mod:`isp_jax.models.setups`; the ``paper`` setup's are ``turntable_az``,
``turntable_el``, ``platform_az``, ``platform_el``). A command whose joint has a
``default`` may be left out: the paper setup's platform is then commanded to the
opposite of the turntable angles. The unit is part of each column name (``_deg``,
``_arcsec`` or ``_rad``), so ``readout_az_deg`` is as good as ``readout_az_arcsec``.
Either readout column may be absent, and an empty readout cell means "not
measured" (NaN in the :class:`Grid`, masked out of fits).

A per-pose readout standard deviation may be given in ``sigma_az_<unit>`` and
``sigma_el_<unit>`` columns (each measured readout then needs its σ; it weights the fit
in place of ``--sigma-arcsec``). Rows with the same commanded pose are **repeated
readings** of it: they are averaged into one pose (weighted by ``1/σ²`` when σ is given,
the mean's σ then ``(Σ 1/σ²)^-1/2``; else the plain mean, weighted ``k`` times a single
reading), and their scatter about the mean is kept (:class:`Repeats`): it estimates the
readout noise independently of any model, and the fit's lack-of-fit test
(:mod:`isp_jax.fitting.lack_of_fit`) sets the residuals against it.

A joint with backlash (its setup's ``encoder = ["backlash", ...]``) needs the direction it
last moved in at each pose: the column ``<command>_dir`` (``+1`` or ``-1``, ``0`` unknown;
no unit), or, without that column, the command history in file order (the measurement order,
:func:`directions_from_history`).

Inside the library every angle is float64 radians. Decimal text is converted
to radians with one correctly rounded step (exact decimal arithmetic with a
50-digit pi), and :func:`write_grid` writes the shortest decimal that converts
back to the same double, so ``read_grid(write_grid(g)) == g`` bit for bit.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal, localcontext
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.models.setups import SETUPS, Setup, load_setup
from isp_jax.outputs import atomic_write_text

__all__ = [
    "Grid",
    "read_grid",
    "write_grid",
    "paper_poses",
    "parse_grid_spec",
    "example_grid_path",
    "example_truth_path",
    "example_run_path",
    "EXAMPLES",
    "load_input",
    "sniff_format",
    "require_enough",
    "READOUT_COLUMNS",
    "SIGMA_COLUMNS",
    "Repeats",
    "directions_from_history",
]

READOUT_COLUMNS = ("readout_az", "readout_el")
#: the per-pose standard deviations of the readouts (optional columns)
SIGMA_COLUMNS = ("sigma_az", "sigma_el")
#: the input formats :func:`load_input` reads, name -> what it is
INPUT_FORMATS = {
    "grid": "measured grid CSV",
    "tpoint": "TPOINT run (ALTAZ or EQUAT)",
    "mmtlog": "MMT mount raw pointing log (CAT:/RAA:/TAA: blocks)",
}


def _canonical_unit(base: str) -> str:
    """The unit :func:`write_grid` writes a column in: arcsec for readouts, deg for commands."""
    return "arcsec" if base in (*READOUT_COLUMNS, *SIGMA_COLUMNS) else "deg"


_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494")
#: radians per unit, as exact-enough decimals (50+ digits)
_RAD_PER_UNIT = {"rad": Decimal(1), "deg": _PI / 180, "arcsec": _PI / 648000}
_PRECISION = 60
#: a readout beyond this is almost surely a unit mistake (e.g. arcsec written as deg)
MAX_READOUT_DEG = 5.0
#: the column of a design's measurement order (``isp-jax design``), accepted and ignored
ORDER_COLUMN = "order"
#: the most poses parse_grid_spec builds (a sweep of a million poses is already large)
MAX_SPEC_POSES = 1_000_000


@dataclass(frozen=True)
class Repeats:
    """The repeated readings of a grid's poses (module docstring), per channel.

    Attributes:
        count: channel -> the number of readings averaged into each pose (0: none).
        within: channel -> each pose's ``Σ w (y - ȳ)²`` about its mean: ``w = 1/σ²`` from
            the σ columns when ``weighted`` (then a pure number), else ``w = 1`` (rad²).
        weighted: whether the readings were weighted by their σ columns.
        lines: the file lines of each pose's readings.
    """

    count: dict[str, np.ndarray]
    within: dict[str, np.ndarray]
    weighted: bool
    lines: tuple[tuple[int, ...], ...] = ()

    def pure_error(self, channel: str, sigma_rad: float = 1.0) -> tuple[float, int]:
        """``(χ², dof)`` of the readings of ``channel`` about their poses' means, in units of
        the reading's σ (``sigma_rad`` when the file gave none): the pure error."""
        count = self.count.get(channel)
        if count is None:
            return 0.0, 0
        chi2 = float(np.sum(self.within[channel]))
        dof = int(np.sum(np.maximum(count - 1, 0)))
        return (chi2 if self.weighted else chi2 / sigma_rad**2), dof


@dataclass(frozen=True, eq=False)
class Grid:
    """A measured grid: commanded poses and readouts, radians.

    Attributes:
        commands: command name -> commanded joint angle of each pose, float64 radians,
            shape ``(n,)``, in the setup's chain order (``paper``: ``turntable_az,
            turntable_el, platform_az, platform_el``).
        readout_az, readout_el: the readouts, float64 radians, shape ``(n,)``, NaN where
            not measured; ``None`` when the file has no such column.
        source: where the grid came from (file path or a description).
        comments: the file's ``#`` comment lines, without the ``#``.
        lines: the file line of each pose (1-based), for messages.
        directions: ``<command>_dir`` -> the direction of the joint's last motion at each
            pose (+1, -1; 0 unknown), for the joints with backlash; empty otherwise.
        sigma_az, sigma_el: each pose's readout standard deviation (radians; of the mean
            of repeated readings), or None (the fit's ``sigma_arcsec``).
        repeats: the repeated readings averaged into the poses, or None (:class:`Repeats`).

    Two grids are equal (``==``) when they hold the same commands, readouts (bit for
    bit, NaN equal to NaN) and comments; ``source`` and ``lines`` are not compared.
    """

    commands: Mapping[str, np.ndarray]
    readout_az: np.ndarray | None
    readout_el: np.ndarray | None
    source: str = "<memory>"
    comments: tuple[str, ...] = ()
    lines: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    directions: Mapping[str, np.ndarray] = field(default_factory=dict)
    sigma_az: np.ndarray | None = None
    sigma_el: np.ndarray | None = None
    repeats: Repeats | None = None

    def __post_init__(self):
        if not isinstance(self.commands, Mapping) or not self.commands:
            raise InputError("Grid.commands must map command names to arrays of angles (rad)")
        commands = {str(k): _as_column(v, f"commands[{k!r}]") for k, v in self.commands.items()}
        n = next(iter(commands.values())).shape
        for name, value in commands.items():
            if value.shape != n:
                raise InputError(f"Grid.commands[{name!r}] has {value.shape[0]} poses, not {n[0]}")
            if not np.all(np.isfinite(value)):
                raise InputError(f"Grid.commands[{name!r}] holds NaN or infinite angles")
        object.__setattr__(self, "commands", commands)
        for name in READOUT_COLUMNS:
            value = getattr(self, name)
            if value is not None:
                value = _as_column(value, f"Grid.{name}")
                if value.shape != n:
                    raise InputError(f"Grid.{name} has {value.shape[0]} poses, not {n[0]}")
                if np.any(np.isinf(value)):
                    raise InputError(f"Grid.{name} holds infinite values (NaN = not measured)")
                object.__setattr__(self, name, value)
        if self.readout_az is None and self.readout_el is None:
            raise InputError("a Grid needs at least one readout channel")
        lines = np.asarray(self.lines, dtype=np.int64)
        if lines.size == 0:
            lines = np.arange(1, n[0] + 1, dtype=np.int64)
        object.__setattr__(self, "lines", lines)
        object.__setattr__(self, "comments", tuple(self.comments))
        directions = {str(k): _as_column(v, f"directions[{k!r}]")
                      for k, v in dict(self.directions).items()}  # fmt: skip
        for name, value in directions.items():
            if value.shape != n or not np.all(np.isin(value, (-1.0, 0.0, 1.0))):
                raise InputError(f"Grid.directions[{name!r}] must be +1, -1 or 0 at each of "
                                 f"the {n[0]} poses")  # fmt: skip
        object.__setattr__(self, "directions", directions)
        for name in SIGMA_COLUMNS:
            value = getattr(self, name)
            if value is None:
                continue
            value = _as_column(value, f"Grid.{name}")
            readout = getattr(self, f"readout_{name[-2:]}")
            measured = np.zeros(n, bool) if readout is None else ~np.isnan(readout)
            if value.shape != n or not np.all((value[measured] > 0) & np.isfinite(value[measured])):
                raise InputError(f"Grid.{name} must be positive and finite at every measured "
                                 "readout")  # fmt: skip
            object.__setattr__(self, name, value)

    @classmethod
    def from_poses(
        cls, setup, first, second, *, readout_az=None, readout_el=None, **kwargs
    ) -> Grid:
        """A grid of ``setup`` at envelope values ``(first, second)`` (rad; paper: (Ω, α)),
        the other commands from their defaults (:meth:`Setup.pose_commands`)."""
        setup = load_setup(setup)
        first, second = _as_column(first, "first"), _as_column(second, "second")
        if first.shape != second.shape:
            raise InputError(f"first and second: {first.size} and {second.size} poses, "
                             "not one length")  # fmt: skip
        commands = {k: np.asarray(v) for k, v in setup.pose_commands(first, second).items()}
        return cls(commands, readout_az, readout_el, **kwargs)

    def command(self, name: str) -> np.ndarray:
        """The commanded angles of ``name`` (rad); InputError naming the grid's commands."""
        if name not in self.commands:
            raise InputError(
                f"the grid has no command {name!r}; it has {', '.join(self.commands)}",
                path=self.source,
            )
        return self.commands[name]

    @property
    def n_poses(self) -> int:
        return int(next(iter(self.commands.values())).shape[0])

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

    def sigma(self, channel: str) -> np.ndarray | None:
        """The per-pose σ of ``channel`` (radians), or None when the grid has none."""
        return getattr(self, f"sigma_{channel}")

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
        if self.comments != other.comments or list(self.commands) != list(other.commands):
            return False
        if not all(_same(self.commands[k], other.commands[k]) for k in self.commands):
            return False
        if list(self.directions) != list(other.directions) or not all(
            _same(v, other.directions[k]) for k, v in self.directions.items()
        ):
            return False
        return all(_same(getattr(self, n), getattr(other, n))
                   for n in (*READOUT_COLUMNS, *SIGMA_COLUMNS))  # fmt: skip

    __hash__ = None


def _as_column(value, what: str) -> np.ndarray:
    try:
        value = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an array of numbers") from None
    if value.ndim != 1:
        raise InputError(f"{what} must be 1-D (one value per pose), got shape {value.shape}")
    return value


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a, b, equal_nan=True))


# ---------------------------------------------------------------- number text


#: a plain decimal number as a person writes it (no "_", no "nan"; exponent allowed)
_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)  # not "１２"
#: decimal exponents beyond this are no angle (and would overflow Decimal's context)
_MAX_EXPONENT = 300
#: below this the decimal context itself would fail; such readouts are 0 to float64
_MIN_EXPONENT = -900_000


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
    if not _DECIMAL.fullmatch(text.strip()):  # Decimal alone would take "1_000" and " 1 "
        raise InputError(
            f"{text.strip()!r} is not a number", path=path, line=line, column=column
        ) from None
    value = Decimal(text.strip())
    # a huge exponent is no angle; a tiny one (1e-320) is a valid number, read as ~0
    if value and not _MIN_EXPONENT <= value.adjusted() <= _MAX_EXPONENT:
        raise InputError(
            f"{text.strip()!r} is out of range for an angle", path=path, line=line, column=column
        )
    return _to_radians(text.strip(), unit)


# ---------------------------------------------------------------- the header


def _split_column(name: str, known: tuple[str, ...], *, path, line: int) -> tuple[str, str]:
    """``"readout_az_arcsec"`` -> ``("readout_az", "arcsec")``, or an InputError."""
    for unit in _RAD_PER_UNIT:
        if name.endswith("_" + unit):
            base = name[: -len(unit) - 1]
            if base in known:
                return base, unit
    if name in known:
        raise InputError(
            f"column {name!r} has no unit: name it {name}_deg, {name}_arcsec or {name}_rad",
            path=path,
            line=line,
            column=name,
        )
    base = name.rsplit("_", 1)[0]
    if base in known:
        raise InputError(
            f"unknown unit in column {name!r}; the units are _deg, _arcsec and _rad",
            path=path,
            line=line,
            column=name,
        )
    raise InputError(
        f"unknown column {name!r}; the known columns are {', '.join(known)}"
        " (each with a unit suffix _deg, _arcsec or _rad)",
        path=path,
        line=line,
        column=name,
    )


def _parse_header(cells: list[str], setup: Setup, *, path, line: int):
    """Header cells -> ``[(column_name, base, unit), ...]`` with the required columns checked."""
    known = (*setup.commands, *READOUT_COLUMNS, *SIGMA_COLUMNS)
    columns, seen = [], {}
    for cell in cells:
        name = cell.strip()
        if not name:
            raise InputError("empty column name in the header", path=path, line=line)
        if name == ORDER_COLUMN:  # a design's measurement order: read, not used
            columns.append((name, name, None))
            continue
        if name in setup.direction_commands:  # a backlash joint's direction: +1 or -1
            columns.append((name, name, "dir"))
            continue
        base, unit = _split_column(name, known, path=path, line=line)
        if base in seen:
            raise InputError(
                f"column {name!r} repeats {seen[base]!r}", path=path, line=line, column=name
            )
        seen[base] = name
        columns.append((name, base, unit))
    _check_required(seen, setup, path=path, line=line)
    return columns


def _check_required(seen: dict[str, str], setup: Setup, *, path, line: int) -> None:
    for base in setup.required_commands:
        if base not in seen:
            raise InputError(
                f"missing column {base}_deg (or {base}_rad) for setup {setup.name!r}",
                path=path,
                line=line,
                column=base,
            )
    optional = [c for c in setup.commands if c not in setup.required_commands]
    given = [c for c in optional if c in seen]
    if given and len(given) != len(optional):
        defaults = ", ".join(f"{c} = {setup.joint_of(c).default}" for c in optional)
        raise InputError(
            f"give all of the columns {', '.join(optional)} or none (then {defaults})",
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
    """``"tpoint"`` when ``text`` looks like a TPOINT run, ``"mmtlog"`` for an MMT raw
    pointing log, else ``"grid"``.

    TPOINT files start with ``!`` comment lines and carry ``:`` option lines
    (``: ALTAZ``); MMT logs are blocks of ``CAT:``, ``RAA:``, ``TAA:`` lines; a grid's
    comments start with ``#`` and its header has commas and unit-suffixed column names
    (a grid header decides: a stray ``!`` line does not make a grid a TPOINT run).
    """
    bang = False
    for raw in text.splitlines()[:200]:
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if stripped.startswith(("CAT:", "RAA:", "TAA:")):
            return "mmtlog"
        if stripped.startswith(":") and stripped[1:].strip()[:1].isalpha():
            return "tpoint"
        # TPOINT's records without its caption or option lines: blank-separated numbers
        # (an observation, the site) or END, never a comma
        if stripped.upper() == "END" or (_blank_separated_numbers(stripped)):
            bang = True
            continue
        if stripped.startswith("!"):
            bang = True
            continue
        cells = stripped.split(",")
        if len(cells) > 1 and any(c.strip().endswith(_UNIT_SUFFIXES) for c in cells):
            return "grid"
    return "tpoint" if bang else "grid"


def _blank_separated_numbers(line: str) -> bool:
    """``line`` is three or more numbers separated by blanks (no comma): a TPOINT record."""
    words = line.split()
    if "," in line or len(words) < 3:
        return False
    try:
        [float(w) for w in words if w.isascii()]
    except ValueError:
        return False
    return all(w.isascii() for w in words)


_UNIT_SUFFIXES = tuple(f"_{unit}" for unit in _RAD_PER_UNIT)


def _data_lines(text: str, path):
    """Split ``text`` into (comments, header (line, cells), rows [(line, cells)])."""
    comments, header, rows = [], None, []
    for number, raw in enumerate(text.splitlines(), start=1):
        if raw.lstrip().startswith("#"):
            body = raw.lstrip()[1:]
            if number == 1 and body.startswith(" isp-jax-output:"):
                continue  # the stamp of a file isp-jax wrote (isp_jax.outputs), not a comment
            comments.append(body[1:] if body.startswith(" ") else body)
            continue
        if not raw.strip():
            continue
        try:
            cells = next(csv.reader([raw]))
        except csv.Error as exc:  # a cell beyond csv's field limit (131,072 characters)
            raise InputError(f"not a CSV row: {exc}", path=path, line=number) from None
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
            if unit == "dir":
                if cell.strip() not in ("1", "+1", "-1", "0"):
                    raise InputError(f"{cell!r} is not a direction: +1, -1 (0: unknown)",
                                     path=path, line=line, column=name)  # fmt: skip
                values[base][i] = float(cell)
                continue
            if unit is None:  # the order column: a number or empty
                try:
                    values[base][i] = float(cell) if cell.strip() else math.nan
                except ValueError:
                    raise InputError(f"{cell!r} is not a number", path=path, line=line,
                                     column=name) from None  # fmt: skip
                continue
            values[base][i] = _parse_cell(cell, name, base, unit, path=path, line=line)
    return values


def _parse_cell(cell: str, name: str, base: str, unit: str, *, path, line: int) -> float:
    if cell.strip():
        return _parse_number(cell, unit, path=path, line=line, column=name)
    if base in (*READOUT_COLUMNS, *SIGMA_COLUMNS):
        return math.nan
    raise InputError(
        "empty angle cell: every pose needs its commanded angles",
        path=path,
        line=line,
        column=name,
    )


def _check_ranges(values, names, lines, path, setup: Setup) -> None:
    """Physical ranges: each command within its joint's ``range_deg``; readouts of a mirror
    (an autocollimator) within +-5 deg, of a line of sight within +-360 / +-90 deg."""
    for j in setup.joints:
        if j.command in values:
            _check_limit(values[j.command], j.range_deg, names[j.command], lines, path, "")
    if setup.target == "mirror":
        # an autocollimator sees a few degrees at most; a line of sight reads any direction
        limits = {b: (-MAX_READOUT_DEG, MAX_READOUT_DEG) for b in READOUT_COLUMNS}
        hint = " (almost surely a unit mistake: is this column arcsec rather than deg?)"
    else:
        limits, hint = {"readout_az": (-360.0, 360.0), "readout_el": (-90.0, 90.0)}, ""
    for base in READOUT_COLUMNS:
        if base in values:
            _check_limit(values[base], limits[base], names[base], lines, path, hint)


def _check_limit(rad, limits_deg, column, lines, path, hint) -> None:
    low, high = limits_deg
    deg = np.nan_to_num(np.degrees(rad))
    bad = np.flatnonzero((deg < low) | (deg > high))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{deg[i]:.6g} deg is outside [{low:g}, {high:g}] deg{hint}",
            path=path,
            line=int(lines[i]),
            column=column,
        )


def read_grid(path: str | os.PathLike, setup: Setup | str = "paper") -> Grid:
    """Read and validate a measured grid of ``setup`` (module docstring).

    ``setup`` is a built-in name, a setup TOML file or a :class:`Setup`; its joint
    commands are the command columns. InputError on any bad input.
    """
    setup = load_setup(setup)
    from isp_jax._arguments import check_path

    path = Path(check_path("path", path))
    text = read_user_text(path, "a CSV grid")
    if sniff_format(text) == "mmtlog":
        raise InputError("this looks like an MMT raw pointing log; read it with "
                         "load_input(path, format='mmtlog') (the command line's --format "
                         "mmtlog)", path=path)  # fmt: skip
    if sniff_format(text) == "tpoint":
        raise InputError("this looks like a TPOINT file; read it with load_input(path, "
                         "format='tpoint') (the command line's --format tpoint)",
                         path=path)  # fmt: skip
    comments, (header_line, header_cells), rows = _data_lines(text, path)
    columns = _parse_header(header_cells, setup, path=path, line=header_line)
    values = _parse_rows(columns, rows, path)
    lines = np.array([line for line, _ in rows], dtype=np.int64)
    names = {base: name for name, base, _ in columns}
    _check_ranges(values, names, lines, path, setup)
    commands = setup.complete_commands({c: values[c] for c in setup.commands if c in values})
    directions = {
        j.direction_command: values.get(j.direction_command,
                                        directions_from_history(commands[j.command]))
        for j in setup.joints if j.direction_command
    }  # fmt: skip
    sigmas = _checked_sigmas(values, names, lines, path)
    grid = Grid(
        commands,
        *(values.get(b) for b in READOUT_COLUMNS),
        source=str(path),
        comments=comments,
        lines=lines,
        directions=directions,
        **sigmas,
    )
    return average_repeats(grid)


def _checked_sigmas(values, names, lines, path) -> dict[str, np.ndarray]:
    """The σ columns: each beside its readout column, positive and finite where it was
    measured (an InputError naming the line and column otherwise)."""
    out = {}
    for base in SIGMA_COLUMNS:
        if base not in values:
            continue
        readout = values.get(f"readout_{base[-2:]}")
        if readout is None:
            raise InputError(f"a sigma column without its readout column readout_{base[-2:]}"
                             "_arcsec", path=path, column=names[base])  # fmt: skip
        sigma = values[base]
        bad = np.flatnonzero(~np.isnan(readout) & ~(np.isfinite(sigma) & (sigma > 0)))
        if bad.size:
            raise InputError("a measured readout needs its sigma, positive and finite",
                             path=path, line=int(lines[bad[0]]), column=names[base])  # fmt: skip
        out[base] = sigma
    return out


def _pose_groups(grid: Grid) -> list[np.ndarray]:
    """The rows of each distinct commanded pose (with its directions), first seen first."""
    poses = np.stack([*grid.commands.values(), *grid.directions.values()], axis=1)
    _, index, inverse = np.unique(poses, axis=0, return_index=True, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    order = np.argsort(index, kind="stable")
    return [np.flatnonzero(inverse == g) for g in order]


def average_repeats(grid: Grid) -> Grid:
    """``grid`` with the repeated readings of each pose (rows with the same commands)
    averaged into one pose, the scatter kept in :attr:`Grid.repeats` (module docstring);
    ``grid`` itself when no pose repeats."""
    groups = _pose_groups(grid)
    if len(groups) == grid.n_poses:
        return grid
    weighted = any(grid.sigma(c) is not None for c in grid.channels)
    if weighted and not all(grid.sigma(c) is not None for c in grid.channels):
        raise InputError("repeated poses with a sigma column for one readout only: give "
                         "sigma_az and sigma_el, or neither", path=grid.source)  # fmt: skip
    first = np.array([g[0] for g in groups])
    readouts, sigmas, count, within = {}, {}, {}, {}
    for c in grid.channels:
        y, s = grid.readout(c), grid.sigma(c)
        mean, sig = np.full(len(groups), np.nan), np.full(len(groups), np.nan)
        count[c], within[c] = np.zeros(len(groups), np.int64), np.zeros(len(groups))
        for k, rows in enumerate(groups):
            rows = rows[~np.isnan(y[rows])]
            if rows.size == 0:
                continue
            # azimuths about the first reading: a line of sight near +-180 deg averages right
            values = y[rows[0]] + _wrap(y[rows] - y[rows[0]]) if c == "az" else y[rows]
            w = 1.0 / s[rows] ** 2 if weighted else np.ones(rows.size)
            mean[k] = np.sum(w * values) / np.sum(w)
            sig[k] = np.sum(w) ** -0.5 if weighted else np.nan
            count[c][k], within[c][k] = rows.size, np.sum(w * (values - mean[k]) ** 2)
        readouts[f"readout_{c}"], sigmas[f"sigma_{c}"] = mean, (sig if weighted else None)
    lines = tuple(tuple(int(grid.lines[r]) for r in rows) for rows in groups)
    repeats = Repeats(count, within, weighted, lines)
    n_readings = grid.n_poses
    return Grid(
        {k: v[first] for k, v in grid.commands.items()},
        readouts.get("readout_az"),
        readouts.get("readout_el"),
        source=grid.source,
        comments=(
            *grid.comments,
            f"{n_readings} rows averaged into {len(groups)} poses (repeated readings)",
        ),  # fmt: skip
        lines=grid.lines[first],
        directions={k: v[first] for k, v in grid.directions.items()},
        sigma_az=sigmas.get("sigma_az"),
        sigma_el=sigmas.get("sigma_el"),
        repeats=repeats,
    )


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


def directions_from_history(command: np.ndarray) -> np.ndarray:
    """The direction a joint last moved in to reach each pose, from its commands in the
    order measured: the sign of the change from the pose before; where it did not move,
    the direction before; the first pose takes the direction of the first move (a joint
    that never moves: 0, the middle of its dead band)."""
    step = np.sign(np.diff(np.asarray(command, dtype=np.float64)))
    moves = np.flatnonzero(step)
    if moves.size == 0:
        return np.zeros(len(command))
    out = np.empty(len(command))
    out[0] = step[moves[0]]
    for i, s in enumerate(step, start=1):
        out[i] = s if s != 0 else out[i - 1]
    return out


# ---------------------------------------------------------------- writing


def _setup_of(grid: Grid, setup) -> Setup | None:
    """The setup to write ``grid`` for: the given one, or the built-in one with its commands."""
    if setup is not None:
        return load_setup(setup)
    return next((s for s in SETUPS.values() if s.commands == tuple(grid.commands)), None)


def _columns_to_write(grid: Grid, setup: Setup | None) -> list[str]:
    bases = list(grid.commands)
    if setup is not None:
        optional = [c for c in setup.commands if c not in setup.required_commands]
        if optional and all(setup.is_default(c, grid.commands) for c in optional):
            bases = [c for c in bases if c not in optional]
    return bases + [b for b in (*READOUT_COLUMNS, *SIGMA_COLUMNS) if getattr(grid, b) is not None]


def _column(grid: Grid, base: str) -> np.ndarray:
    measured = (*READOUT_COLUMNS, *SIGMA_COLUMNS)
    return getattr(grid, base) if base in measured else grid.commands[base]


def _direction_text(value: float) -> str:
    return {1.0: "+1", -1.0: "-1"}.get(float(value), "0")


def format_grid(grid: Grid, *, comments: tuple[str, ...] | list[str] = (), setup=None) -> str:
    """The text :func:`write_grid` writes: comments, header, one row per pose."""
    out = [f"# {c}" if c else "#" for c in (*grid.comments, *comments)]
    bases = _columns_to_write(grid, _setup_of(grid, setup))
    dirs = list(grid.directions)
    out.append(",".join([*(f"{b}_{_canonical_unit(b)}" for b in bases), *dirs]))
    for i in range(grid.n_poses):
        cells = [_from_radians(float(_column(grid, b)[i]), _canonical_unit(b)) for b in bases]
        cells += [_direction_text(grid.directions[d][i]) for d in dirs]
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def write_grid(
    path: str | os.PathLike,
    grid: Grid,
    *,
    comments: tuple[str, ...] | list[str] = (),
    setup: Setup | str | None = None,
) -> Path:
    """Write ``grid`` atomically in the CSV format (its comments, then ``comments``).

    Angles are written in degrees and readouts in arcseconds, each as the shortest
    decimal that reads back to the same float64 radians. Commands that all equal their
    joints' defaults in ``setup`` (default: the built-in setup with the grid's commands;
    the paper's platform at the opposite of the turntable) are left out, as a reader
    would fill them in.
    """
    path = Path(path)
    atomic_write_text(path, format_grid(grid, comments=comments, setup=setup))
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


def grid_spec_axes(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """``"AZ0:AZ1:STEP,EL0:EL1:STEP"`` -> the two axes' values (degrees, inclusive)."""
    parts = spec.replace(" ", "").split(",")
    if len(parts) != 2:
        raise InputError(f"grid spec {spec!r} must be 'paper' or AZ0:AZ1:STEP,EL0:EL1:STEP")
    az_deg = _parse_range(parts[0], "azimuth", 360.0, spec)
    el_deg = _parse_range(parts[1], "elevation", 90.0, spec)
    if az_deg.size * el_deg.size > MAX_SPEC_POSES:
        raise InputError(f"grid spec {spec!r}: {az_deg.size * el_deg.size} poses is too many")
    return az_deg, el_deg


def parse_grid_spec(spec: str) -> tuple[np.ndarray, np.ndarray]:
    """``"AZ0:AZ1:STEP,EL0:EL1:STEP"`` (degrees, inclusive) or ``"paper"`` -> poses, radians.

    Returns ``(omega_rad, alpha_rad)``, elevation-major (for each elevation,
    all azimuths), as :func:`paper_poses`.
    """
    if not isinstance(spec, str):
        raise InputError(f"spec must be a str, got {type(spec).__name__}")
    if spec.strip().lower() == "paper":
        return paper_poses()
    az_deg, el_deg = grid_spec_axes(spec)
    el_grid, az_grid = np.meshgrid(el_deg, az_deg, indexing="ij")
    return _deg_to_rad(az_grid.ravel()), _deg_to_rad(el_grid.ravel())


def _deg_to_rad(deg: np.ndarray) -> np.ndarray:
    """Degrees -> radians exactly as the CSV reader converts them (one rounding), so that a
    simulated grid writes 15, not 14.999999999999998 (``np.deg2rad`` rounds twice)."""
    return np.array([_to_radians(repr(float(d)), "deg") for d in deg], dtype=np.float64)


#: the embedded SIMULATED examples (``experiments/make_example_grid.py``): name -> what it shows
EXAMPLES = {
    "paper_grid": "the paper's 63 poses with 2 arcsec of autocollimator noise (the default)",
    "paper_table2": "the paper's 63 poses with 720 arcsec of noise imitating Table 2",
}


#: the package's embedded examples (``isp_jax/examples/``)
_EXAMPLES_DIR = Path(__file__).parent / "examples"


def example_grid_path(name: str = "paper_grid") -> Path:
    """An embedded simulated example grid (the paper's 63 poses), ``NAME_simulated.csv``.

    ``"paper_grid"`` (default): realistic noise, a fit recovers its truth;
    ``"paper_table2"``: the imitation of the paper's Table 2 (0.2° of noise).
    Its truth is :func:`example_truth_path` ``(name)``.
    """
    if name not in EXAMPLES:
        raise InputError(f"example: expected one of {sorted(EXAMPLES)}, got {name!r}")
    return _EXAMPLES_DIR / f"{name}_simulated.csv"


def example_run_path() -> Path:
    """The real TPOINT run shipped with the package: the MMT's run of 2021-08-21
    (``mmt_k_and_e_20210821.dat``, from MMTObservatory/pytelpoint, BSD licence beside it),
    the one the pointing guide and tutorial fit; it is found wherever isp_jax is installed."""
    return _EXAMPLES_DIR / "mmt_k_and_e_20210821.dat"


def example_truth_path(grid_path: str | os.PathLike | None = None) -> Path:
    """The truth JSON beside an example grid: ``NAME_simulated.csv`` -> ``NAME_truth.json``."""
    path = Path(example_grid_path() if grid_path is None else grid_path)
    return path.with_name(path.stem.removesuffix("_simulated") + "_truth.json")


# ---------------------------------------------------------------- entry points


def load_input(path: str | os.PathLike, format: str | None = None, setup="paper"):
    """A measured grid (:class:`Grid`) or a pointing run (``PointingRun``) from ``path``.

    ``format`` is a name of :data:`INPUT_FORMATS` (``"grid"``, ``"tpoint"``, ``"mmtlog"``)
    or ``None``: detected from the file (:func:`sniff_format`).
    """
    if format is not None and format not in INPUT_FORMATS:
        raise InputError(f"format must be one of {', '.join(INPUT_FORMATS)}, got {format!r}")
    from isp_jax._arguments import check_path

    path = Path(check_path("path", path))
    if format is None:
        # Latin-1 is allowed while sniffing: a TPOINT run may be Latin-1, a grid is then
        # re-read strictly as UTF-8 by read_grid.
        format = sniff_format(read_user_text(path, "a grid or run", latin1_fallback=True))
    if format == "tpoint":
        from isp_jax.io.tpoint_file import read_tpoint

        return read_tpoint(path)
    if format == "mmtlog":
        from isp_jax.io.mmt_log import read_mmt_log

        return read_mmt_log(path)
    return read_grid(path, setup)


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
