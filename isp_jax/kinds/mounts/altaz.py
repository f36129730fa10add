"""The exact kinematic model of an alt-az mount, and how its terms map to TPOINT's.

The mount is :mod:`isp_jax.models.chain`'s setup ``"altaz"``: the azimuth
joint about the lab vertical (commanded with sign -1, so that azimuth runs
North = 0 -> East = 90), the elevation joint about the East axis, and the line
of sight along +y (North) in the last body. Given the raw (encoder) angles of
an observation, the chain gives the exact direction the telescope points at,
with the error terms as small rotations (radians inside, arcsec in ``theta``).

First-order mapping (the linearised chain projected on TPOINT's terms written
with the true azimuth North = 0, East = 90, :mod:`isp_jax.models.tpoint.terms`; the
coefficients are exact to 1e-9, checked in the tests)::

    IA   = -az_zero - el_tilt_z
    IE   = el_zero + los_collim_x - az_tilt_x
    CA   = el_tilt_z - los_collim_z
    NPAE = el_tilt_y - az_tilt_y
    AN   = az_tilt_x
    AW   = -az_tilt_y

The signs of IA, CA, NPAE and AW follow from the chain's azimuth joint (sign -1:
a positive ``az_zero`` turns the line of sight West, i.e. lowers A) and from
TPOINT's ``dA_S = -dA``; before the azimuth was converted with ``A_N = pi - A_S``
(it was ``A_S + pi``, a mirror image) these four had the opposite sign.

Why the mixed rows: a chain tilt ``T R T*`` is a pure tilt of the axis that
leaves the pose at zero joint angle unchanged, whereas TPOINT's AN and AW are
rigid tilts of the whole mount, which also move the zero pose (by IE and NPAE
respectively). ``el_zero`` and ``los_collim_x`` are the same rotation (both
about the elevation axis), and ``el_tilt_z`` is a combination of ``az_zero``
and ``los_collim_z``: the default free set (:data:`DEFAULT_FREE`) leaves them
out and is then equivalent, term for term, to IA, IE, CA, NPAE, AN, AW.

TF and TX (tube flexure, ``dE = -TF cos E - TX cot E``) bend the tube and are
no rigid rotation of any axis: the chain has no counterpart. They can be
freed by name beside the chain terms and are then added to the elevation, as
TPOINT does. The exact and the linear models differ at second order in the
terms: on the MMT run by about (IA in rad) x (other terms), i.e. of order
0.01 arcsec in the fitted values (measured in the tests).

The problem of a run (:func:`isp_jax.kinds.mounts.altaz_problem`) is built by
the kinematic kind, :mod:`isp_jax.kinds.kinematic`, from this module's data.
"""

from __future__ import annotations

__all__ = [
    "SETUP",
    "DEFAULT_FREE",
    "FLEXURE_TERMS",
    "LINEAR_TERMS",
    "TPOINT_FROM_CHAIN",
    "to_tpoint",
    "from_tpoint",
]

SETUP = "altaz"
DEFAULT_FREE = ("az_zero", "el_zero", "los_collim_z", "el_tilt_y", "az_tilt_x", "az_tilt_y")
FLEXURE_TERMS = ("TF", "TX")
#: the TPOINT terms fitted linearly beside the chain
LINEAR_TERMS = FLEXURE_TERMS
#: TPOINT term -> {chain term: coefficient}: the first-order mapping (module docstring)
TPOINT_FROM_CHAIN: dict[str, dict[str, float]] = {
    "IA": {"az_zero": -1.0, "el_tilt_z": -1.0},
    "IE": {"el_zero": 1.0, "los_collim_x": 1.0, "az_tilt_x": -1.0},
    "CA": {"los_collim_z": -1.0, "el_tilt_z": 1.0},
    "NPAE": {"az_tilt_y": -1.0, "el_tilt_y": 1.0},
    "AN": {"az_tilt_x": 1.0},
    "AW": {"az_tilt_y": -1.0},
}


def to_tpoint(values_arcsec: dict[str, float]) -> dict[str, float]:
    """Chain term values (arcsec, by name) -> the TPOINT terms they amount to, first order.

    TF and TX, when present, are passed through unchanged.
    """
    out = {
        name: sum(c * float(values_arcsec.get(k, 0.0)) for k, c in row.items())
        for name, row in TPOINT_FROM_CHAIN.items()
    }
    return out | {k: float(values_arcsec[k]) for k in FLEXURE_TERMS if k in values_arcsec}


def from_tpoint(values_arcsec: dict[str, float]) -> dict[str, float]:
    """TPOINT term values (arcsec) -> the :data:`DEFAULT_FREE` chain terms equivalent to them.

    The inverse of :func:`to_tpoint` on the default free set (first order);
    TF and TX are passed through unchanged.
    """
    v = {k: float(values_arcsec.get(k, 0.0)) for k in TPOINT_FROM_CHAIN}
    out = {
        "az_zero": -v["IA"],
        "el_zero": v["IE"] + v["AN"],
        "los_collim_z": -v["CA"],
        "el_tilt_y": v["NPAE"] - v["AW"],
        "az_tilt_x": v["AN"],
        "az_tilt_y": -v["AW"],
    }
    return out | {k: float(values_arcsec[k]) for k in FLEXURE_TERMS if k in values_arcsec}
