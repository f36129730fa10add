"""The grid CSV format: measured grids read, validated and written, for any setup.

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
to radians with one correctly rounded step (:mod:`isp_jax.io.angle_text`), and
:func:`write_grid` writes the shortest decimal that converts back to the same double, so
``read_grid_csv(write_grid(g)) == g`` bit for bit. The format's reader in the registry
:data:`isp_jax.io.formats.INPUT_FORMATS` is :class:`isp_jax.io.grid_format.GridCsv`.
"""

from __future__ import annotations

import csv
import math
import os
import re
from decimal import Decimal
from pathlib import Path

import numpy as np

from isp_jax._arguments import check_path
from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.io.angle_text import RAD_PER_UNIT, from_radians, to_radians
from isp_jax.io.grid import (
    READOUT_COLUMNS,
    SIGMA_COLUMNS,
    Grid,
    average_repeats,
    directions_from_history,
)
from isp_jax.models.setups import SETUPS, Setup, load_setup
from isp_jax.outputs import atomic_write_text

__all__ = ["read_grid_csv", "format_grid", "write_grid", "MAX_READOUT_DEG",
           "ORDER_COLUMN"]  # fmt: skip


def _canonical_unit(base: str) -> str:
    """The unit :func:`write_grid` writes a column in: arcsec for readouts, deg for commands."""
    return "arcsec" if base in (*READOUT_COLUMNS, *SIGMA_COLUMNS) else "deg"


#: a readout beyond this is almost surely a unit mistake (e.g. arcsec written as deg)
MAX_READOUT_DEG = 5.0
#: the column of a design's measurement order (``isp-jax design``), accepted and ignored
ORDER_COLUMN = "order"


# ---------------------------------------------------------------- number text


#: a plain decimal number as a person writes it (no "_", no "nan"; exponent allowed)
_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)  # not "１２"
#: decimal exponents beyond this are no angle (and would overflow Decimal's context)
_MAX_EXPONENT = 300
#: below this the decimal context itself would fail; such readouts are 0 to float64
_MIN_EXPONENT = -900_000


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
    return to_radians(text.strip(), unit)


# ---------------------------------------------------------------- the header


def _split_column(name: str, known: tuple[str, ...], *, path, line: int) -> tuple[str, str]:
    """``"readout_az_arcsec"`` -> ``("readout_az", "arcsec")``, or an InputError."""
    for unit in RAD_PER_UNIT:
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


def read_grid_csv(path: str | os.PathLike, setup: Setup | str = "paper") -> Grid:
    """Read and validate a measured grid of ``setup`` in the CSV format (module docstring).

    ``setup`` is a built-in name, a setup TOML file or a :class:`Setup`; its joint
    commands are the command columns. InputError on any bad input. (A file of another
    format is refused by :func:`isp_jax.io.formats.load_input`, which names it.)
    """
    setup = load_setup(setup)
    path = Path(check_path("path", path))
    text = read_user_text(path, "a CSV grid")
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
        cells = [from_radians(float(_column(grid, b)[i]), _canonical_unit(b)) for b in bases]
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
