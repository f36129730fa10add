"""The ``paper`` model: η of eq. 34 plus the classic additive gimbal terms.

The paper compensates the azimuth readout with η alone (eq. 34, Table 2).
This model keeps η as the geometric part and adds the terms a metrologist
fits next ("misalignment error, nonperpendicularity, initialization error",
the paper's closing remark), in the textbook tan/sec form of a two-axis
gimbal. All error terms are small angles; inside the library they are
radians, at the edges arcseconds.

Azimuth readout (rad), for a pose with turntable ``(Ω, α)`` and platform
elevation command ``E``::

    δ_A = s·η(Ω, α) + az_zero + az_nonorth·tan(E) + az_collim·sec(E)

- ``s = AZ_SIGN = -1``: the autocollimator reads azimuth as
  ``atan2(n_x, n_y)``, which turns opposite to a positive (right-handed, +z)
  rotation of the mirror, and the residual η of eq. 34 is a *positive*
  rotation left over from the turntable's ``+Ω``; so the readout is ``-η``
  (checked against the exact chain of the ideal paper setup in
  ``tests/test_paper_model.py``).
- ``E`` is the **platform's** elevation command (``-α`` in the paper's
  counter-rotated poses): the tan/sec terms describe the platform's own
  gimbal, whose line of sight sits at ``E`` above its azimuth base.

Elevation readout (rad)::

    δ_E = el_zero

Equation 34 has no elevation part (the paper calls the coupling "minute");
the exact chain shows it is not (about 1.1° at Ω = 20°, α = -20°), so this
model predicts the elevation channel only when one of its elevation terms
is free or fixed, and then with that caveat. Use the ``kinematic`` model for
a faithful elevation channel.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from isp_jax.models.eta import eta

__all__ = [
    "AZ_SIGN",
    "PAPER_TERMS",
    "PAPER_TERM_CHANNEL",
    "paper_term_names",
    "predict_az",
    "predict_el",
]

# Sign of η in the azimuth readout (see the module docstring).
AZ_SIGN = -1.0

# name -> (one-line meaning, equation); order is the display order.
PAPER_TERMS: dict[str, tuple[str, str]] = {
    "az_zero": (
        "azimuth zero offset (encoder/initialisation error of the azimuth readout)",
        "δ_A += az_zero",
    ),
    "az_nonorth": (
        "non-orthogonality of the platform's elevation axis to its azimuth axis",
        "δ_A += az_nonorth·tan(E), E = platform elevation command",
    ),
    "az_collim": (
        "collimation error: mirror normal not perpendicular to the elevation axis",
        "δ_A += az_collim·sec(E), E = platform elevation command",
    ),
    "el_zero": (
        "elevation zero offset of the readout (encoder/initialisation error)",
        "δ_E += el_zero",
    ),
}

# Which readout channel each term acts on.
PAPER_TERM_CHANNEL: dict[str, str] = {
    "az_zero": "az",
    "az_nonorth": "az",
    "az_collim": "az",
    "el_zero": "el",
}


def paper_term_names() -> tuple[str, ...]:
    """The paper model's term names, in display order."""
    return tuple(PAPER_TERMS)


def _term(terms_rad: Mapping[str, ArrayLike], name: str) -> Array:
    return jnp.asarray(terms_rad.get(name, 0.0))


def predict_az(
    terms_rad: Mapping[str, ArrayLike],
    omega_rad: ArrayLike,
    alpha_rad: ArrayLike,
    platform_el_rad: ArrayLike,
) -> Array:
    """Azimuth readout (rad) of the paper model: ``s·η(Ω, α)`` (eq. 34) plus the terms.

    ``terms_rad`` maps term names to values in radians; absent terms are 0.
    Elementwise over the poses; jittable and differentiable.
    """
    e = jnp.asarray(platform_el_rad)
    return (
        AZ_SIGN * eta(omega_rad, alpha_rad)
        + _term(terms_rad, "az_zero")
        + _term(terms_rad, "az_nonorth") * jnp.tan(e)
        + _term(terms_rad, "az_collim") / jnp.cos(e)
    )


def predict_el(terms_rad: Mapping[str, ArrayLike], platform_el_rad: ArrayLike) -> Array:
    """Elevation readout (rad) of the paper model: ``el_zero`` at every pose."""
    e = jnp.asarray(platform_el_rad)
    return jnp.zeros_like(e) + _term(terms_rad, "el_zero")
