"""TPOINT's standard equatorial terms (TPOINT manual, "Equatorial" and "General" terms).

Coordinates: hour angle ``H`` (positive West, ``H = LST - RA``) and
declination ``D``; ``phi`` is the site latitude. Arcsec, ``true = raw + d``,
``dH`` along the hour-angle coordinate (the offset on the sky is ``dH cos D``)::

    IH    dH = -IH                              hour-angle index error
    ID    dD = -ID                              declination index error
    CH    dH = -CH sec D                        east-west collimation error
    NP    dH = -NP tan D                        non-perpendicularity of the H and D axes
    MA    dH = -MA cos H tan D,  dD = +MA sin H polar axis misaligned in azimuth
    ME    dH = +ME sin H tan D,  dD = +ME cos H polar axis misaligned in elevation
    TF    dH = +TF cos phi sin H sec D,
          dD = +TF (cos phi cos H sin D - sin phi cos D)     tube flexure ~ sin ZD
    TX    TF's corrections divided by cos ZD                  tube flexure ~ tan ZD
    FO    dD = +FO cos H                        fork flexure
    DAF   dH = -DAF (cos phi cos H + sin phi tan D)          declination axis flexure
    HCES  dH = +HCES sin H sec D                hour-angle encoder centring, sine
    HCEC  dH = +HCEC cos H sec D                hour-angle encoder centring, cosine
    DCES  dD = +DCES sin D                      declination encoder centring, sine
    DCEC  dD = +DCEC cos D                      declination encoder centring, cosine

``cos ZD = sin phi sin D + cos phi cos D cos H``. TF and TX are the alt-az
tube flexure (``dE = -TF cos E``, ``dE = -TX cot E``) carried into (H, D):
the tests check that equivalence geometrically.

Imports only jax and :mod:`isp_jax.models.tpoint.terms` (the models layer).
"""

from __future__ import annotations

from isp_jax.models.tpoint.term_base import TpointTerm, namespace

__all__ = ["EQUAT_TERMS", "DEFAULT_EQUAT_TERMS"]


def _z(d, xp):
    return xp.zeros_like(d)


def _tf(h, d, phi, xp):
    return xp.cos(phi) * xp.sin(h) / xp.cos(d), (
        xp.cos(phi) * xp.cos(h) * xp.sin(d) - xp.sin(phi) * xp.cos(d)
    )


def _tx(h, d, phi, xp):
    cos_zd = xp.sin(phi) * xp.sin(d) + xp.cos(phi) * xp.cos(d) * xp.cos(h)
    dh, dd = _tf(h, d, phi, xp)
    return dh / cos_zd, dd / cos_zd


def _eq(name, meaning, equation, fn) -> TpointTerm:
    """``fn(h, d, phi, xp)`` in the array namespace of its inputs (numpy for numpy arrays,
    ``jax.numpy`` inside the compiled programs)."""

    def basis(h, d, phi=0.0, xp=None):
        return fn(h, d, phi, namespace(h, d, phi) if xp is None else xp)

    return TpointTerm(name, meaning, equation, basis, "equat")


EQUAT_TERMS: dict[str, TpointTerm] = {
    t.name: t
    for t in (
        _eq("IH", "hour-angle index (encoder zero) error", "dH = -IH",
            lambda h, d, phi, xp: (-xp.ones_like(d), _z(d, xp))),
        _eq("ID", "declination index (encoder zero) error", "dD = -ID",
            lambda h, d, phi, xp: (_z(d, xp), -xp.ones_like(d))),
        _eq("CH", "east-west collimation error", "dH = -CH sec D",
            lambda h, d, phi, xp: (-1.0 / xp.cos(d), _z(d, xp))),
        _eq("NP", "non-perpendicularity of the polar and declination axes", "dH = -NP tan D",
            lambda h, d, phi, xp: (-xp.tan(d), _z(d, xp))),
        _eq("MA", "polar axis misaligned in azimuth", "dH = -MA cos H tan D, dD = +MA sin H",
            lambda h, d, phi, xp: (-xp.cos(h) * xp.tan(d), xp.sin(h))),
        _eq("ME", "polar axis misaligned in elevation", "dH = +ME sin H tan D, dD = +ME cos H",
            lambda h, d, phi, xp: (xp.sin(h) * xp.tan(d), xp.cos(h))),
        _eq("TF", "tube flexure (Hooke's law, proportional to sin ZD)",
            "dH = +TF cos phi sin H sec D, dD = +TF (cos phi cos H sin D - sin phi cos D)", _tf),
        _eq("TX", "tube flexure proportional to tan ZD", "TF's corrections / cos ZD", _tx),
        _eq("FO", "fork flexure", "dD = +FO cos H",
            lambda h, d, phi, xp: (_z(d, xp), xp.cos(h))),
        _eq("DAF", "declination axis flexure", "dH = -DAF (cos phi cos H + sin phi tan D)",
            lambda h, d, phi, xp: (-(xp.cos(phi) * xp.cos(h) + xp.sin(phi) * xp.tan(d)),
                                   _z(d, xp))),
        _eq("HCES", "hour-angle encoder centring error, sine", "dH = +HCES sin H sec D",
            lambda h, d, phi, xp: (xp.sin(h) / xp.cos(d), _z(d, xp))),
        _eq("HCEC", "hour-angle encoder centring error, cosine", "dH = +HCEC cos H sec D",
            lambda h, d, phi, xp: (xp.cos(h) / xp.cos(d), _z(d, xp))),
        _eq("DCES", "declination encoder centring error, sine", "dD = +DCES sin D",
            lambda h, d, phi, xp: (_z(d, xp), xp.sin(d))),
        _eq("DCEC", "declination encoder centring error, cosine", "dD = +DCEC cos D",
            lambda h, d, phi, xp: (_z(d, xp), xp.cos(d))),
    )
}  # fmt: skip
DEFAULT_EQUAT_TERMS = ("IH", "ID", "CH", "NP", "MA", "ME", "TF")
