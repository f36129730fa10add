"""Pose and target tables for ``isp-jax predict`` and ``isp-jax correct``: read and laid out.

A table is a CSV file of numbers with a header of ``<name>_deg`` (``_rad``, ``_arcsec``)
columns, ``#`` comment lines allowed (the text is read by :mod:`isp_jax._textfile`).
:func:`read_angle_table` returns the columns in radians; :func:`poses_from_spec` turns
a grid spec (``AZ0:AZ1:STEP,EL0:EL1:STEP`` or ``paper``, :func:`isp_jax.data.parse_grid_spec`)
into the model's commands.

The columns ``predict`` and ``correct`` write besides angles (:data:`KNOWN_EXTRA`: the
per-row flags and the bands' columns) are skipped, so that either command's output is
a valid input of the other: the loop ``correct -> predict`` needs no hand edits.
:func:`pose_table` reads such a table for ``predict``: the rows ``correct`` could not
solve (status ``no_solution`` or ``invalid_target``, empty command cells) are kept, to be
passed through without a prediction; an empty cell elsewhere is an InputError.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.apply.calibration import Calibration
from isp_jax.data import parse_grid_spec
from isp_jax.errors import InputError

__all__ = ["read_angle_table", "poses_from_spec", "pose_table", "PoseTable", "flag_column",
           "KNOWN_EXTRA", "UNSOLVED"]  # fmt: skip

#: the non-angle columns of predict's and correct's outputs, skipped when read back
KNOWN_EXTRA = ("status", "extrapolated", "in_field") + tuple(
    f"error_{ch}_{side}{level}" for ch in ("az", "el") for side in ("lo", "hi")
    for level in ("95", "68")
)  # fmt: skip

#: correct's statuses of rows without solved commands (their command cells are empty)
UNSOLVED = ("no_solution", "invalid_target")

_UNITS = {"deg": math.pi / 180.0, "rad": 1.0, "arcsec": math.pi / 648000.0}


def _header(cells, path, line) -> list[tuple[str, float]]:
    out = []
    for cell in cells:
        name, _, unit = cell.strip().rpartition("_")
        if unit not in _UNITS or not name:
            what = "columns are <name>_deg, <name>_rad or <name>_arcsec"
            raise InputError(what, path=path, line=line, column=cell.strip())
        out.append((name, _UNITS[unit]))
    if len({n for n, _ in out}) != len(out):
        raise InputError("a column appears twice", path=path, line=line)
    return out


def read_angle_table(path: str | os.PathLike, *, ignore=KNOWN_EXTRA) -> dict[str, np.ndarray]:
    """The angle columns of a CSV file, name (without the unit) -> radians.

    Columns named in ``ignore`` (full names; default :data:`KNOWN_EXTRA`) are skipped. Empty cells
    are NaN; non-numbers are InputErrors naming the line and column.
    """
    path = Path(path)
    text = read_user_text(path, "a CSV table", latin1_fallback=False)
    rows = [(k, line) for k, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]  # fmt: skip
    if not rows:
        raise InputError("empty table: a header line and one row per pose", path=path)
    head_line, head = rows[0]
    cells = [c.strip() for c in head.split(",")]
    keep = [i for i, c in enumerate(cells) if c not in ignore]
    columns = _header([cells[i] for i in keep], path, head_line)
    values = {name: [] for name, _ in columns}
    for number, line in rows[1:]:
        parts = [c.strip() for c in line.split(",")]
        if len(parts) != len(cells):
            raise InputError(f"{len(parts)} cells, the header has {len(cells)}", path=path,
                             line=number)  # fmt: skip
        for (name, scale), i in zip(columns, keep, strict=True):
            try:
                x = float(parts[i]) if parts[i] else math.nan
            except ValueError:
                raise InputError(f"{parts[i]!r} is not a number", path=path, line=number,
                                 column=cells[i]) from None  # fmt: skip
            values[name].append(x * scale)
    if not rows[1:]:
        raise InputError("the table has a header but no rows", path=path)
    return {k: np.asarray(v, dtype=np.float64) for k, v in values.items()}


def poses_from_spec(model: Calibration, spec: str) -> dict[str, np.ndarray]:
    """The model's commands over a grid spec: its setup's envelope commands (paper: the
    turntable's (Ω, α), the platform at its defaults); a telescope's two axes."""
    first, second = parse_grid_spec(spec)
    if model.setup is None:
        return dict(zip(model.commands, (first, second), strict=True))
    commands = model.setup.pose_commands(first, second)
    return {k: np.asarray(v, dtype=np.float64) for k, v in commands.items()}


@dataclass(frozen=True)
class PoseTable:
    """The poses of a table or spec for ``predict`` (:func:`pose_table`).

    Attributes:
        commands: every command of the model, radians, one value per row (NaN in the
            rows not predicted).
        predicted: boolean per row: the rows with every command given.
        status: ``correct``'s status per row when the table is its output, else None.
    """

    commands: dict[str, np.ndarray]
    predicted: np.ndarray
    status: np.ndarray | None = None


def flag_column(values, shape) -> np.ndarray:
    """``true``/``false`` text cells of a flag, all empty when ``values`` is None (unknown)."""
    if values is None:
        return np.full(shape, "", dtype=object)
    return np.where(np.asarray(values, bool), "true", "false").astype(object)


def _rows(path) -> list[tuple[int, str]]:
    """``(line number, text)`` of the header and data lines of a table."""
    text = read_user_text(Path(path), "a CSV table", latin1_fallback=False)
    return [(k, line) for k, line in enumerate(text.splitlines(), 1)
            if line.strip() and not line.lstrip().startswith("#")]  # fmt: skip


def read_status(path: str | os.PathLike) -> np.ndarray | None:
    """The ``status`` column of a table (the output of ``correct``), None without one."""
    rows = _rows(path)
    head = [c.strip() for c in rows[0][1].split(",")]
    if "status" not in head:
        return None
    i = head.index("status")
    return np.asarray([line.split(",")[i].strip() for _, line in rows[1:]], dtype=object)


def _check_ranges(model: Calibration, commands: dict, path=None) -> None:
    """InputError for a command outside its joint's range (as the grid reader refuses it);
    a telescope's elevation (declination) within +-90 deg."""
    if model.setup is not None:
        limits = {j.command: tuple(j.range_deg) for j in model.setup.joints}
    else:
        limits = {model.commands[-1]: (-90.0, 90.0)}
    for name, (low, high) in limits.items():
        deg = np.degrees(np.asarray(commands.get(name, ()), dtype=np.float64))
        bad = np.flatnonzero(np.isfinite(deg) & ((deg < low) | (deg > high)))
        if bad.size:
            raise InputError(f"{name} = {deg[bad[0]]:.6g} deg (row {int(bad[0]) + 1}) is "
                             f"outside [{low:g}, {high:g}] deg", path=path)  # fmt: skip


def pose_table(model: Calibration, spec_or_path: str) -> PoseTable:
    """The poses of ``spec_or_path`` for ``predict`` (module docstring): a grid spec, or a
    CSV file with <command>_deg columns, where the rows of ``correct``'s output that it
    could not solve (:data:`UNSOLVED`, empty command cells) are kept but not predicted."""
    if not Path(spec_or_path).is_file():
        commands = poses_from_spec(model, spec_or_path)
        _check_ranges(model, commands)
        n = np.size(next(iter(commands.values())))
        return PoseTable(commands, np.ones(n, dtype=bool))
    table = read_angle_table(spec_or_path)
    wanted = {k: v for k, v in table.items() if k in model.commands}
    if not wanted:
        raise InputError(f"no command columns; this model reads "
                         f"{', '.join(c + '_deg' for c in model.commands)}",
                         path=spec_or_path)  # fmt: skip
    given = np.all([np.isfinite(v) for v in wanted.values()], axis=0)
    status = read_status(spec_or_path)
    passed = np.zeros_like(given) if status is None else np.isin(status, UNSOLVED)
    bad = ~given & ~passed
    if np.any(bad):
        row = int(np.flatnonzero(bad)[0])
        column = next(k for k, v in wanted.items() if not np.isfinite(v[row]))
        line = _rows(spec_or_path)[row + 1][0]
        why = "" if status is None else f" (status {status[row]!r}, not one of correct's "
        why += "" if status is None else f"unsolved {', '.join(UNSOLVED)})"
        raise InputError(f"empty or non-finite cell{why}", path=spec_or_path, line=line,
                         column=f"{column}_deg")  # fmt: skip
    _check_ranges(model, wanted, spec_or_path)
    predicted = given & ~passed
    commands = {c: np.full(given.shape, np.nan) for c in model.commands}
    if np.any(predicted):
        done = model.complete({k: v[predicted] for k, v in wanted.items()})
        for c, v in done.items():
            commands[c][predicted] = v
    for c, v in wanted.items():  # the unsolved rows keep the commands they were given
        commands[c][~predicted] = v[~predicted]
    return PoseTable(commands, predicted, status)
