"""Units and angle helpers, defined once: radians inside, degrees and arcseconds at the edges."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from isp_jax.runtime.after_import import array_namespace

if TYPE_CHECKING:
    from jax import Array
    from jax.typing import ArrayLike

__all__ = ["ARCSEC", "ARCSEC_PER_RAD", "ARCSEC_PER_DEG", "DEG", "wrap_angle"]

#: one arcsecond in radians
ARCSEC = math.pi / 648000.0
#: arcseconds per radian
ARCSEC_PER_RAD = 648000.0 / math.pi
#: arcseconds per degree
ARCSEC_PER_DEG = 3600.0
#: one degree in radians
DEG = math.pi / 180.0


def wrap_angle(x: ArrayLike) -> Array:
    """Wrap angles (rad) into ``[-pi, pi)``; use it on azimuth residuals (numpy in, numpy
    out; a JAX array or trace in ``jax.numpy``)."""
    xp = array_namespace(x)
    return xp.mod(xp.asarray(x) + xp.pi, 2.0 * xp.pi) - xp.pi
