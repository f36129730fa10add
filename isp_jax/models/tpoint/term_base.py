"""The type of a TPOINT term, shared by the standard, harmonic and equatorial tables."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from isp_jax.runtime.after_import import array_namespace

__all__ = ["TpointTerm", "namespace"]


def namespace(*arrays):
    """The array module of a term's inputs: numpy for numpy arrays and numbers (the
    columns of a run, hundreds of candidates in term selection, without JAX dispatch
    per operation, and without importing JAX), ``jax.numpy`` for JAX arrays and traces
    (inside the compiled programs): :func:`isp_jax.runtime.after_import.array_namespace`."""
    return array_namespace(*arrays)


@dataclass(frozen=True)
class TpointTerm:
    """One TPOINT term: its name, meaning, and its corrections per arcsec of value.

    ``basis(x_rad, y_rad, latitude_rad, xp=None)`` returns the corrections ``(dX, dY)``
    (arcsec, ``dX`` along the first coordinate, not yet times ``cos Y``) of a
    term of value 1 arcsec, in the array namespace ``xp`` (default :func:`namespace`
    of the inputs). For an alt-az mount ``(x, y)`` is the azimuth
    (counted from North) and the elevation, for an equatorial mount the hour
    angle and the declination. ``mount`` is ``"altaz"`` or ``"equat"``.
    """

    name: str
    meaning: str
    equation: str
    basis: Callable
    mount: str = "altaz"
