"""The calibration error model η (paper eq. 34).

Setup (paper, "Calibration error analysis"; docs/paper_errata.md, erratum 5): the
platform sits on a turntable; from the lab outward the chain is turntable
azimuth (about z), turntable elevation (about x), platform azimuth, platform
elevation, mirror. With the turntable at ``(Ω, α)`` and the platform
commanded to ``(-Ω, -α)``, the platform's azimuth axis is tilted by ``α``, so
its counter-rotation ``-Ω`` turns the mirror about the vertical by only
``2 asin(sin(Ω/2) cos α)`` (eq. 33) and leaves an azimuth error

    η = Ω - 2 asin(sin(Ω/2) cos α)                                   (eq. 34)

With the turntable's elevation axis outermost the counter-rotation cancels
exactly and there is no η.

Sign and accuracy (measured against the exact chain, ``isp_jax.models.chain``):
the ideal paper chain's azimuth readout is ``-η - Ω³ α² / 8 + ...``: with the
readout convention ``atan2(n_x, n_y)`` it reads minus η, to relative order
``Ω² / 4``; for small angles ``η ≈ Ω α² / 2``. The same chain also reads an elevation
``asin(sin α cos α (cos Ω - 1)) ≈ -α Ω² / 2`` that eq. 34 leaves out.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

from isp_jax.runtime.fusion import materialised

__all__ = ["eta", "eta_deg"]


def eta(omega: ArrayLike, alpha: ArrayLike) -> Array:
    """η of eq. 34 in radians, for turntable azimuth ``omega`` and elevation ``alpha`` (rad).

    Elementwise and broadcasting; jittable and differentiable.
    """
    omega, alpha = jnp.asarray(omega), jnp.asarray(alpha)
    # over a grid (a broadcast, or isp_jax.sweep's vmap per axis) the sine and cosine are
    # computed once per axis value, not once per point (runtime.fusion.materialised)
    half_sine, cosine = materialised(jnp.sin(0.5 * omega)), materialised(jnp.cos(alpha))
    return omega - 2.0 * _asin(half_sine * cosine)


def _asin(x: Array) -> Array:
    """``asin(x) = atan(x / sqrt((1 - x)(1 + x)))`` for ``|x| <= 1`` (NaN beyond, as asin).

    The same function to a few ulp (``tests/test_eta.py`` against numpy's ``arcsin``);
    on the CPU XLA's float64 ``asin`` is slower than this form (and than numpy's).
    """
    return jnp.arctan(x / jnp.sqrt((1.0 - x) * (1.0 + x)))


def eta_deg(omega_deg: ArrayLike, alpha_deg: ArrayLike) -> Array:
    """η of eq. 34 in degrees, for angles in degrees (a convenience at the edges)."""
    return jnp.rad2deg(eta(jnp.deg2rad(omega_deg), jnp.deg2rad(alpha_deg)))
