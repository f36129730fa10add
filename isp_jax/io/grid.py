"""The measured grid (:class:`Grid`): commanded poses and readouts of any setup, radians,
and its repeated readings (:class:`Repeats`, :func:`average_repeats`).

The file format is :mod:`isp_jax.io.grid_csv`'s; :mod:`isp_jax.data` re-exports the names.
A grid is a :class:`~isp_jax.io.source.Source` (``source_kind = "grid"``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from isp_jax.errors import InputError
from isp_jax.models.setups import load_setup

__all__ = ["Grid", "Repeats", "average_repeats", "directions_from_history", "READOUT_COLUMNS",
           "SIGMA_COLUMNS"]  # fmt: skip

READOUT_COLUMNS = ("readout_az", "readout_el")
#: the per-pose standard deviations of the readouts (optional columns)
SIGMA_COLUMNS = ("sigma_az", "sigma_el")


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
        format: the input format it was read in (:data:`isp_jax.io.formats.INPUT_FORMATS`).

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
    format: str = "grid"
    #: the Source protocol (:mod:`isp_jax.io.source`): a grid of commanded poses
    source_kind: ClassVar[str] = "grid"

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
    def n_obs(self) -> int:
        """The poses (the :class:`~isp_jax.io.source.Source` protocol's observations)."""
        return self.n_poses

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

    def used_readouts(self, channels) -> np.ndarray:
        """``(n_poses, len(channels))`` bool: where each channel was measured."""
        return np.stack([self.mask(c) for c in channels], axis=1)

    def describe(self) -> dict:
        """The input's JSON (``fit.json``'s ``"input"``): format and counts."""
        return {"format": self.format, "n_poses": self.n_poses, "n_used": self.n_used}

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
        format=grid.format,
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
