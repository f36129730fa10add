"""Library arguments checked where they enter: an InputError naming the argument.

The command line bounds its options before any work (:mod:`isp_jax.cli.validation`);
a Python caller reaches the functions directly, so each public entry point checks what
it is given with these: a number of the wrong type (``"60"``), a NaN or a negative
tolerance, an integer out of range, a path that is not a path (``123``). Each failure
is one :class:`~isp_jax.errors.InputError` whose message starts with the argument's name.

:data:`BOUNDS` is the one table of the commands' numeric options (by argparse ``dest``, the
library keyword of the same name): the CLI checks every parsed value against it
(:mod:`isp_jax.cli.validation`) and a workflow its keywords (:func:`check_option`), so the
command line and Python refuse the same values.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from isp_jax.errors import InputError

__all__ = ["BOUNDS", "MAX_DRAWS", "Bound", "bound_of", "check_number", "check_option", "check_path"]


def check_number(name: str, value, *, low=None, high=None, above: bool = False,
                 integer: bool = False, null: bool = False):  # fmt: skip
    """``value`` as a float (an int when ``integer``): finite, ``low <= value <= high``
    (``low < value`` when ``above``); None passes when ``null``. InputError naming ``name``."""
    if value is None and null:
        return None
    kind = "an integer" if integer else "a number"
    numeric = isinstance(value, int) if integer else isinstance(value, int | float)
    if not numeric or isinstance(value, bool):
        try:  # numpy scalars
            import numpy as np

            numeric = isinstance(value, np.integer if integer else np.integer | np.floating)
        except ImportError:
            numeric = False
    if not numeric or isinstance(value, bool):
        raise InputError(f"{name} must be {kind}, got {value!r}"[:300])
    if not integer and not math.isfinite(float(value)):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if above else value < low):
        raise InputError(f"{name} must be {'above' if above else 'at least'} {low:g}, "
                         f"got {value!r}")  # fmt: skip
    if high is not None and value > high:
        raise InputError(f"{name} must be at most {high:g}, got {value!r}"[:300])
    return int(value) if integer else float(value)


def check_path(name: str, value):
    """``value`` when it is a file name (``str`` or ``os.PathLike``); InputError otherwise."""
    if isinstance(value, str | bytes | os.PathLike):
        return value
    raise InputError(f"{name} must be a file name (str or a path), got {type(value).__name__}")


@dataclass(frozen=True)
class Bound:
    """The values a numeric option accepts: ``low <= x <= high`` (``low < x`` when
    ``above``, ``x < high`` when ``below``), finite, an integer when ``integer``."""

    low: float
    high: float
    integer: bool = False
    above: bool = False
    below: bool = False

    def admits(self, value) -> bool:
        if self.integer and not (isinstance(value, int) and not isinstance(value, bool)):
            return False
        if not isinstance(value, int | float) or not math.isfinite(value):
            return False
        low_ok = value > self.low if self.above else value >= self.low
        high_ok = value < self.high if self.below else value <= self.high
        return low_ok and high_ok

    def text(self) -> str:
        kind, shown = ("an integer", "{:,}") if self.integer else ("a number", "{:g}")
        if self.above and self.below:
            return f"{kind} between {shown.format(self.low)} and {shown.format(self.high)}"
        if self.above and self.low == 0:
            return f"a positive number, at most {shown.format(self.high)}"
        low = ("above " if self.above else "from ") + shown.format(self.low)
        return f"{kind} {low} to {shown.format(self.high)}"


_ARCSEC_10_DEG = 36_000.0  # readout noise and sigmas: beyond 10 degrees nothing is small-angle

#: bounds of the numeric options, by argparse ``dest`` (the library keyword); ``(command,
#: dest)`` entries override the plain ones for one command
BOUNDS: dict = {
    "latitude_deg": Bound(-90.0, 90.0),
    "harmonic_order": Bound(1, 12, integer=True),  # 12: about 1,900 candidate terms
    "reject": Bound(0.0, 1_000.0, above=True),
    # a false-alarm rate, 0 < alpha < 1; sweep's --alpha is an axis "DEG0:DEG1:N"
    ("apply", "alpha"): Bound(0.0, 1.0, above=True, below=True),
    "sigma_arcsec": Bound(0.0, _ARCSEC_10_DEG, above=True),
    "require_arcsec": Bound(0.0, 3_600_000.0, above=True),
    "max_steps": Bound(1, 1_000_000, integer=True),
    "walkers": Bound(1, 100_000, integer=True),
    "steps": Bound(1, 100_000_000, integer=True),
    "burn": Bound(0, 100_000_000, integer=True),
    "seed": Bound(0, 2**32 - 1, integer=True),  # numpy's legacy seeds (emcee) are 32-bit
    "checkpoint_every": Bound(1, 100_000_000, integer=True),
    "noise_arcsec": Bound(0.0, _ARCSEC_10_DEG),
    ("design", "noise_arcsec"): Bound(0.0, _ARCSEC_10_DEG, above=True),
    # a design's poses: the exchange and refinement hold an n_poses x candidates problem
    "n_poses": Bound(1, 2_000, integer=True),
    "check_poses": Bound(0, 100_000, integer=True),
    "min_spacing": Bound(0.0, 360.0),
    "target_arcsec": Bound(0.0, 3_600_000.0, above=True),
    "restarts": Bound(1, 1_000, integer=True),
    "chunk": Bound(1, 10_000_000, integer=True),
}

#: ``sample``: walkers x steps above this is refused (8 bytes per term per draw)
MAX_DRAWS = 50_000_000


def bound_of(dest: str, command: str | None = None) -> Bound | None:
    """The bound of option ``dest`` of ``command`` (its own entry first), or None."""
    return BOUNDS.get((command, dest), BOUNDS.get(dest))


def check_option(dest: str, value, *, command: str | None = None, name: str | None = None):
    """``value`` of the keyword ``dest`` checked against :data:`BOUNDS` (None passes); the
    InputError names ``name`` (default ``dest``), the message the CLI gives for the flag."""
    bound = bound_of(dest, command)
    if bound is None or value is None:
        return value
    if not bound.admits(value):
        raise InputError(f"{name or dest} must be {bound.text()}, got {value!r}"[:300])
    return value
