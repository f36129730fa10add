"""The forward model of a saved calibration: commands -> readout, for every model kind.

Each kind writes its forward model once (:mod:`isp_jax.kinds`); this module looks the
kind up by its name, as a :class:`~isp_jax.apply.calibration.Calibration` stores it:
``readout(theta, commands) -> (az, el)`` in radians, ``theta`` the free terms in arcsec
(the fixed ones baked in). Where terms are evaluated at the pointed position (TPOINT's
``true = raw + d(true)``, the linear terms beside a mount's chain) the readout is the
fixed point of the forward model (:data:`isp_jax.kinds.base.FIXED_POINT_STEPS`
iterations). :func:`ideal_readout` is the same setup with every error zero (the
commands themselves for a telescope).
"""

from __future__ import annotations

from isp_jax.kinds import get_kind, mount_of
from isp_jax.kinds.base import FIXED_POINT_STEPS

__all__ = ["FIXED_POINT_STEPS", "readout_fn", "plain_readout_fn", "ideal_readout",
           "tpoint_commands"]  # fmt: skip


def readout_fn(kind: str, setup, free: tuple, fixed: tuple, mount="altaz", latitude_rad=0.0):
    """The jitted ``readout(theta, commands) -> (az, el)`` of one model structure (cached).

    ``fixed`` is a tuple of ``(name, arcsec)`` pairs; ``setup`` a ``Setup`` (or None for a
    kind without one).
    """
    return get_kind(kind).readout_fn(setup, tuple(free), tuple(fixed), mount, latitude_rad)


def plain_readout_fn(kind: str, setup, free: tuple, fixed: tuple, mount="altaz",
                     latitude_rad=0.0):  # fmt: skip
    """:func:`readout_fn` uncompiled, in the array namespace of its inputs (numpy for numpy:
    a linear kind's readouts without JAX)."""
    return get_kind(kind).plain_readout_fn(setup, tuple(free), tuple(fixed), mount,
                                           latitude_rad)  # fmt: skip


def ideal_readout(kind: str, setup, commands, mount="altaz"):
    """The readout of the same setup without errors (radians): what a perfect gimbal reads."""
    return get_kind(kind).ideal(setup, commands, mount)


def tpoint_commands(mount: str) -> tuple[str, str]:
    """The command names of a mount's models: ``("az", "el")`` or ``("ha", "dec")``."""
    return mount_of(mount).commands
