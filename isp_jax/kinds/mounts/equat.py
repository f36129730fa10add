"""The exact kinematic model of an equatorial (polar) mount, and how its terms map to TPOINT's.

The mount is :mod:`isp_jax.models.chain`'s setup ``"equat"``, written in the
equatorial frame of the site: z along the celestial pole, y toward the meridian
point of the equator, x toward the West point. The hour-angle joint turns about
z (commanded with sign -1, so that the hour angle grows westward), the
declination joint about the West axis, and the line of sight is +y in the last
body; the chain's readout ``(atan2(n_x, n_y), asin n_z)`` is then the hour
angle and the declination. This is the alt-az chain with (A, E) replaced by
(H, D), and the first-order rule of :mod:`isp_jax.models.chain` (G) reads
``dH = -w_z + tan D (w_x sin H + w_y cos H)``, ``dD = w_x cos H - w_y sin H``
for a small rotation ``w`` of the equatorial frame. Against TPOINT's
equatorial terms (:mod:`isp_jax.models.tpoint.equatorial_terms`) that gives ME for a
rotation about the West axis (``w_x = ME``) and MA for one about the meridian
axis (``w_y = -MA``), and, term for term (coefficients exact to 1e-10 arcsec
per arcsec, checked in the tests)::

    IH = ha_zero + dec_tilt_z
    ID = ha_tilt_x - dec_zero - los_collim_x
    CH = los_collim_z - dec_tilt_z
    NP = ha_tilt_y - dec_tilt_y
    ME = ha_tilt_x
    MA = -ha_tilt_y

The mixed rows have the alt-az model's reason (``T R T*`` is a pure axis tilt,
TPOINT's MA and ME tilt the whole mount); ``ID`` carries the opposite sign of
``IE`` because TPOINT writes ``dD = -ID`` but ``dE = +IE``. ``ha_tilt_x`` and
``ha_tilt_y`` tilt the hour-angle (polar) axis in the equatorial frame: a
positive ``ha_tilt_x`` lowers the mount's pole toward the horizon (ME > 0: the
mount's pole below the true pole), a positive ``ha_tilt_y`` moves it West
(MA > 0: the mount's pole East of the true pole, "to the right" seen from a
northern site). In the local frame of the site these are a tilt of the polar
axis in elevation by ``-ME`` and in azimuth by ``MA / cos(latitude)`` (East
positive; :func:`polar_axis_offsets`): the site latitude of the run enters only
there, and in the flexure terms.

Terms that are no rigid rotation of an axis (TF, TX, FO, DAF and the encoder
centring terms HCES, HCEC, DCES, DCEC: :data:`LINEAR_TERMS`) may be freed by
name beside the chain terms and are added to (H, D) at the observed position,
with the run's latitude, as TPOINT does.

The problem of a run (:func:`isp_jax.kinds.mounts.equat_problem`) is built by
the kinematic kind, :mod:`isp_jax.kinds.kinematic`, from this module's data.
"""

from __future__ import annotations

import numpy as np

from isp_jax.errors import InputError

__all__ = [
    "SETUP",
    "DEFAULT_FREE",
    "LINEAR_TERMS",
    "TPOINT_FROM_CHAIN",
    "to_tpoint",
    "from_tpoint",
    "polar_axis_offsets",
]

SETUP = "equat"
DEFAULT_FREE = ("ha_zero", "dec_zero", "los_collim_z", "dec_tilt_y", "ha_tilt_x", "ha_tilt_y")
#: TPOINT equatorial terms that are no rigid rotation: fitted linearly beside the chain
LINEAR_TERMS = ("TF", "TX", "FO", "DAF", "HCES", "HCEC", "DCES", "DCEC")
#: TPOINT term -> {chain term: coefficient}: the first-order mapping (module docstring)
TPOINT_FROM_CHAIN: dict[str, dict[str, float]] = {
    "IH": {"ha_zero": 1.0, "dec_tilt_z": 1.0},
    "ID": {"ha_tilt_x": 1.0, "dec_zero": -1.0, "los_collim_x": -1.0},
    "CH": {"los_collim_z": 1.0, "dec_tilt_z": -1.0},
    "NP": {"ha_tilt_y": 1.0, "dec_tilt_y": -1.0},
    "MA": {"ha_tilt_y": -1.0},
    "ME": {"ha_tilt_x": 1.0},
}


def to_tpoint(values_arcsec: dict[str, float]) -> dict[str, float]:
    """Chain term values (arcsec, by name) -> the TPOINT terms they amount to, first order.

    The :data:`LINEAR_TERMS` present are passed through unchanged.
    """
    out = {
        name: sum(c * float(values_arcsec.get(k, 0.0)) for k, c in row.items())
        for name, row in TPOINT_FROM_CHAIN.items()
    }
    return out | {k: float(values_arcsec[k]) for k in LINEAR_TERMS if k in values_arcsec}


def from_tpoint(values_arcsec: dict[str, float]) -> dict[str, float]:
    """TPOINT term values (arcsec) -> the :data:`DEFAULT_FREE` chain terms equivalent to them.

    The inverse of :func:`to_tpoint` on the default free set (first order); the
    :data:`LINEAR_TERMS` present are passed through unchanged.
    """
    v = {k: float(values_arcsec.get(k, 0.0)) for k in TPOINT_FROM_CHAIN}
    out = {
        "ha_zero": v["IH"],
        "dec_zero": v["ME"] - v["ID"],
        "los_collim_z": v["CH"],
        "dec_tilt_y": -v["MA"] - v["NP"],
        "ha_tilt_x": v["ME"],
        "ha_tilt_y": -v["MA"],
    }
    return out | {k: float(values_arcsec[k]) for k in LINEAR_TERMS if k in values_arcsec}


def polar_axis_offsets(ma_arcsec, me_arcsec, latitude_rad) -> tuple[float, float]:
    """The mount pole's offsets from the true pole in the site's frame: ``(dA, dE)``, arcsec.

    ``dA`` is the azimuth offset (East positive, ``MA / cos(latitude)``), ``dE``
    the elevation offset (``-ME``); first order, from the module docstring.
    """
    cos_phi = float(np.cos(latitude_rad))
    if abs(cos_phi) < 1e-9:
        raise InputError("at a geographic pole the polar axis has no azimuth")
    return float(ma_arcsec) / cos_phi, -float(me_arcsec)
