"""TPOINT's standard alt-az pointing terms: the formulas, nothing else.

TPOINT writes the terms (``tests/data/README.md``; arcsec, the
correction takes the raw position to the true one, ``true = raw + d``) with
its azimuth ``A_S`` counted from South through East (counter-clockwise seen
from above)::

    dA_S = -IA - AN sin A_S tan E - AW cos A_S tan E - CA sec E - NPAE tan E
    dE   = +IE - AN cos A_S + AW sin A_S - TF cos E - TX cot E

This library counts azimuth from North through East (clockwise, the compass):
``A = pi - A_S`` (:func:`isp_jax.io.tpoint_file.south_to_north_azimuth`).
Hence ``sin A_S = sin A``, ``cos A_S = -cos A``, and an azimuth correction
changes sign, ``dA = -dA_S`` (true minus raw, and ``A`` grows where ``A_S``
falls); elevation corrections are unchanged. Substituting::

    dA = +IA + AN sin A tan E - AW cos A tan E + CA sec E + NPAE tan E
    dE = +IE + AN cos A + AW sin A - TF cos E - TX cot E

and these are the equations coded below. They are fitted on the sky: the
azimuth residual is multiplied by ``cos E`` (a great-circle offset), so the
``tan E`` and ``sec E`` factors become ``sin E`` and 1 and stay finite at the
zenith. The terms are evaluated at the observed (true) position. On the MMT
run (``mmt_k_and_e_20210821.dat``) this choice reproduces the published
eight-term coefficients to 0.004 arcsec (0.003 of their standard errors);
evaluating the terms at the raw position moves them by up to 0.06 arcsec
(AN), and fitting the azimuth coordinate instead of the sky by up to 0.9.

This module is the "models" layer of the pointing package: it imports only
numpy, :mod:`isp_jax.errors` and :mod:`isp_jax.units` (each formula is written once
for numpy and ``jax.numpy``, :func:`~isp_jax.models.tpoint.term_base.namespace`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from isp_jax.errors import InputError
from isp_jax.models.tpoint.drift import drift_term, split_drift
from isp_jax.models.tpoint.equatorial_terms import DEFAULT_EQUAT_TERMS, EQUAT_TERMS
from isp_jax.models.tpoint.harmonics import harmonic_corrections, harmonic_term
from isp_jax.models.tpoint.term_base import TpointTerm, namespace
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.shared_trig import SharedTrig
from isp_jax.units import ARCSEC

__all__ = [
    "TpointTerm",
    "TPOINT_TERMS",
    "ALTAZ_TERMS",
    "ALTAZ_EXTRA_TERMS",
    "MOUNT_TERMS",
    "DEFAULT_TERMS",
    "lookup",
    "split_fixed",
    "parse_terms",
    "corrections",
    "ARCSEC",
]


def _zero(el, xp):
    return xp.zeros_like(el)


def _one(el, xp):
    return xp.ones_like(el)


def _altaz(name, meaning, equation, fn) -> TpointTerm:
    """``fn(a, e, xp)`` in the array namespace of its inputs (numpy for numpy arrays:
    the columns of a run without JAX dispatch; ``jax.numpy`` inside the fits), or in the
    ``xp`` given (:class:`~isp_jax.runtime.shared_trig.SharedTrig`, :func:`corrections`)."""

    def basis(a, e, phi=0.0, xp=None):
        return fn(a, e, namespace(a, e) if xp is None else xp)

    return TpointTerm(name, meaning, equation, basis)


#: TPOINT's standard alt-az terms (TPOINT manual, "Altazimuth" terms), azimuth from North
#: through East here (``A = pi - A_S``, ``dA = -dA_S``; module docstring)
ALTAZ_TERMS: dict[str, TpointTerm] = {
    t.name: t
    for t in (
        _altaz("IA", "azimuth index (encoder zero) error", "dA = +IA (dA_S = -IA)",
               lambda a, e, xp: (_one(e, xp), _zero(e, xp))),
        _altaz("IE", "elevation index (encoder zero) error", "dE = +IE",
               lambda a, e, xp: (_zero(e, xp), _one(e, xp))),
        _altaz("CA", "left-right collimation error (line of sight vs elevation axis)",
               "dA = +CA sec E (dA_S = -CA sec E)",
               lambda a, e, xp: (1.0 / xp.cos(e), _zero(e, xp))),
        _altaz("NPAE", "non-perpendicularity of the azimuth and elevation axes",
               "dA = +NPAE tan E (dA_S = -NPAE tan E)", lambda a, e, xp: (xp.tan(e), _zero(e, xp))),
        _altaz("AN", "azimuth axis tilt towards North (misalignment N-S)",
               "dA = +AN sin A tan E, dE = +AN cos A (A from North through East)",
               lambda a, e, xp: (xp.sin(a) * xp.tan(e), xp.cos(a))),
        _altaz("AW", "azimuth axis tilt towards West (misalignment E-W)",
               "dA = -AW cos A tan E, dE = +AW sin A (A from North through East)",
               lambda a, e, xp: (-xp.cos(a) * xp.tan(e), xp.sin(a))),
        _altaz("TF", "tube flexure (Hooke's law, proportional to cos E)",
               "dE = -TF cos E", lambda a, e, xp: (_zero(e, xp), -xp.cos(e))),
        _altaz("TX", "tube flexure proportional to cot E", "dE = -TX cot E",
               lambda a, e, xp: (_zero(e, xp), -1.0 / xp.tan(e))),
        # Centring errors of the azimuth circle: TPOINT writes dA_S = +ACEC cos A_S and
        # dA_S = +ACES sin A_S; with A = pi - A_S and dA = -dA_S they become +cos A, -sin A.
        _altaz("ACEC", "azimuth encoder centring error, cosine component",
               "dA_S = +ACEC cos A_S, i.e. dA = +ACEC cos A (A from North)",
               lambda a, e, xp: (xp.cos(a), _zero(e, xp))),
        _altaz("ACES", "azimuth encoder centring error, sine component",
               "dA_S = +ACES sin A_S, i.e. dA = -ACES sin A (A from North)",
               lambda a, e, xp: (-xp.sin(a), _zero(e, xp))),
        _altaz("ECEC", "elevation encoder centring error, cosine component",
               "dE = +ECEC cos E", lambda a, e, xp: (_zero(e, xp), xp.cos(e))),
        _altaz("ECES", "elevation encoder centring error, sine component",
               "dE = +ECES sin E", lambda a, e, xp: (_zero(e, xp), xp.sin(e))),
    )
}  # fmt: skip
#: TPOINT's further alt-az terms, kept out of ``--terms auto``'s candidates (each repeats a
#: standard term's column): ``TX10``, the name TPOINT writes for ``TX`` in real AuxTel models
#: (tests/data/README-auxtel.md), and the Nasmyth rotator displacements ``NRX``
#: (horizontal) and ``NRY`` (vertical). A displacement of the rotator axis from the
#: elevation axis turns with the elevation on the sky: ``(dA cos E, dE) = R(-E) (NRX, NRY)``
#: (A from North through East, ``R`` the rotation matrix), i.e. ``dA_S = -NRX,
#: dE = -NRX sin E`` and ``dA_S = -NRY tan E, dE = +NRY cos E``. Pinned on TPOINT's
#: manual model of the AuxTel run of 2020-02-19 (``: ROTNR``, 18 stars,
#: tests/data/auxtel_20200219*): its seven coefficients are reproduced within 0.011
#: sigma; the opposite sign of NRX misses by 0.15 sigma and of NRY by 0.7
#: (``tests/test_tpoint_nasmyth.py``). No ``: ROTNL`` model with them was available: the
#: same definition is used for either side.
ALTAZ_EXTRA_TERMS: dict[str, TpointTerm] = {
    t.name: t
    for t in (
        _altaz("TX10", "tube flexure proportional to cot E (TPOINT's TX10, as TX)",
               "dE = -TX10 cot E", lambda a, e, xp: (_zero(e, xp), -1.0 / xp.tan(e))),
        _altaz("NRX", "Nasmyth rotator displacement, horizontal",
               "dA = +NRX, dE = -NRX sin E (dA_S = -NRX)",
               lambda a, e, xp: (_one(e, xp), -xp.sin(e))),
        _altaz("NRY", "Nasmyth rotator displacement, vertical",
               "dA = +NRY tan E, dE = +NRY cos E (dA_S = -NRY tan E)",
               lambda a, e, xp: (xp.tan(e), xp.cos(e))),
    )
}  # fmt: skip
#: every alt-az term by name (the two tables above); see :func:`lookup` for all terms
TPOINT_TERMS = {**ALTAZ_TERMS, **ALTAZ_EXTRA_TERMS}
DEFAULT_TERMS = ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
#: where the coordinate letters of a generic harmonic are legal, by mount
MOUNTS = ("altaz", "equat")
#: each mount's standard terms by name, and its default terms
#: the standard terms of each mount (``--terms auto``'s candidates)
STANDARD_TERMS = {"altaz": ALTAZ_TERMS, "equat": EQUAT_TERMS}
#: every term of each mount by name (the standard ones and TPOINT's further alt-az terms)
MOUNT_TERMS = {"altaz": TPOINT_TERMS, "equat": EQUAT_TERMS}
MOUNT_DEFAULT_TERMS = {"altaz": DEFAULT_TERMS, "equat": DEFAULT_EQUAT_TERMS}


def lookup(name: str, mount: str = "altaz") -> TpointTerm:
    """The term called ``name`` (a standard term of ``mount``, a generic harmonic, or the
    drift ``NAME:COVARIATE`` of one, :mod:`isp_jax.models.tpoint.drift`).

    InputError naming the valid terms when ``name`` is neither.
    """
    table = MOUNT_TERMS[mount]
    key = name.strip().upper()
    if key in table:
        return table[key]
    drift = split_drift(key)
    if drift is not None:  # NAME:COVARIATE (isp_jax.models.tpoint.drift)
        return drift_term(key, lookup(drift[0], mount))
    found = harmonic_term(key, mount)
    if found is None:
        raise InputError(
            f"unknown TPOINT term {key!r} for an {mount} mount; the standard terms are "
            f"{', '.join(table)}, and generic harmonics are written H<result><S|C><coord>[n]"
            " (e.g. HASA2, HECE, HSCA5CE8), drift terms NAME:COVARIATE (e.g. IA:time)"
        )
    return found


def split_fixed(terms: str | Sequence[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``"IA,=IE,HASA2"`` -> ``(("IA", "HASA2"), ("IE",))``: free names and ``=``-fixed names."""
    words = terms.split(",") if isinstance(terms, str) else list(terms)
    words = [w.strip().upper() for w in words if w.strip()]
    free = tuple(w for w in words if not w.startswith("="))
    fixed = tuple(w[1:].strip() for w in words if w.startswith("="))
    return free, fixed


def parse_terms(terms: str | Sequence[str] | None, mount: str = "altaz") -> tuple[str, ...]:
    """``"IA,IE,..."`` or a sequence of names (case-insensitive) -> validated names.

    Names are standard terms of ``mount`` or generic harmonics (:func:`lookup`).
    """
    if terms is None:
        return MOUNT_DEFAULT_TERMS[mount]
    words = terms.split(",") if isinstance(terms, str) else list(terms)
    names = tuple(w.strip().upper() for w in words if w.strip())
    unknown = []
    for n in names:
        try:
            lookup(n, mount)
        except InputError:
            unknown.append(n)
    if unknown:
        valid = ", ".join(MOUNT_TERMS[mount])
        raise InputError(
            f"unknown TPOINT term(s) {', '.join(unknown)}; the terms are {valid}"
            " and the generic harmonics H<result><S|C><coord>[n], and drift terms"
            " NAME:COVARIATE (e.g. IA:time)"
        )
    if len(set(names)) != len(names) or not names:
        raise InputError(f"terms must be distinct and at least one; got {terms!r}")
    return names


@bounded_cache(256)
def _model_terms(names: tuple[str, ...], mount: str):
    """``(harmonic, others)`` of a model's term names: the positions of its generic
    harmonics, and ``(position, term)`` of each other term (a model is evaluated at every
    step of a readout's fixed point: its names are looked up once)."""
    harmonic = tuple(k for k, n in enumerate(names) if harmonic_term(n, mount) is not None)
    others = tuple((k, lookup(n, mount)) for k, n in enumerate(names) if k not in harmonic)
    return harmonic, others


def corrections(values_arcsec, names: Sequence[str], az_rad, el_rad, *, mount="altaz",
                latitude_rad=0.0):  # fmt: skip
    """The model's ``(dX, dY)`` in arcsec (``true = raw + d``) at ``(x, y)``.

    Alt-az: ``(x, y)`` = azimuth (from North), elevation; equatorial: hour
    angle, declination (``latitude_rad`` the site's). ``values_arcsec[k]`` is
    the value of term ``names[k]``. ``dX`` is along the first coordinate
    (multiply by ``cos y`` for the offset on the sky).
    """
    xp = namespace(values_arcsec, az_rad, el_rad)
    d_x = xp.zeros_like(xp.asarray(el_rad, dtype=xp.float64))
    d_y = d_x
    # the generic harmonics together, in a few array operations (a sky model has hundreds)
    harmonic, others = _model_terms(tuple(names), mount)
    if harmonic:
        h_x, h_y = harmonic_corrections(
            xp.asarray(values_arcsec)[np.asarray(harmonic)],
            [names[k] for k in harmonic],
            az_rad,
            el_rad,
            mount,
        )
        d_x, d_y = d_x + h_x, d_y + h_y
    # numpy: each function of the position once for all the terms (the same values)
    shared = SharedTrig() if xp is np else xp
    for k, term in others:
        basis_x, basis_y = term.basis(az_rad, el_rad, latitude_rad, xp=shared)
        d_x = d_x + values_arcsec[k] * basis_x
        d_y = d_y + values_arcsec[k] * basis_y
    return d_x, d_y
