"""Library arguments checked where they enter: an InputError naming the argument.

The command line bounds its options before any work (:mod:`isp_jax.cli.validation`);
a Python caller reaches the functions directly, so each public entry point checks what
it is given with these: a number of the wrong type (``"60"``), a NaN or a negative
tolerance, an integer out of range, a path that is not a path (``123``). Each failure
is one :class:`~isp_jax.errors.InputError` whose message starts with the argument's name.
"""

from __future__ import annotations

import math
import os

from isp_jax.errors import InputError

__all__ = ["check_number", "check_path"]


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
