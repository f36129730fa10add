"""Angles as decimal text: read with one correctly rounded step, written as the shortest
decimal that reads back to the same float64 (exact decimal arithmetic with a 50-digit pi).

The grid CSV format (:mod:`isp_jax.io.grid_csv`) and the grid specs
(:func:`isp_jax.data.parse_grid_spec`) convert through here, so a simulated grid writes
``15``, not ``14.999999999999998``.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

__all__ = ["RAD_PER_UNIT", "to_radians", "from_radians"]

_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494")
#: radians per unit, as exact-enough decimals (50+ digits)
RAD_PER_UNIT = {"rad": Decimal(1), "deg": _PI / 180, "arcsec": _PI / 648000}
_PRECISION = 60


def to_radians(text: str, unit: str) -> float:
    """Decimal ``text`` in ``unit`` -> float64 radians, correctly rounded (one rounding)."""
    with localcontext() as ctx:
        ctx.prec = _PRECISION
        return float(Decimal(text) * RAD_PER_UNIT[unit])


def from_radians(value_rad: float, unit: str) -> str:
    """The shortest decimal text in ``unit`` that :func:`to_radians` maps back to ``value_rad``."""
    if math.isnan(value_rad):
        return ""
    if unit == "rad":
        return repr(float(value_rad))
    with localcontext() as ctx:
        ctx.prec = _PRECISION
        exact = Decimal(float(value_rad)) / RAD_PER_UNIT[unit]
    # 15 significant digits already carry every decimal a person typed (float64 holds 15.9)
    for digits in range(15, 30):
        text = _format_decimal(exact, digits)
        if to_radians(text, unit) == value_rad:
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
