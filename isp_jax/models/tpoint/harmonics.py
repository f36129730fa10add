"""TPOINT's generic harmonic terms, parsed from their names (TPOINT manual, "Harmonics").

A harmonic is written ``H``, then the result it corrects, then one or two
factors, each a function (``S`` sine, ``C`` cosine), a coordinate and an
optional integer multiple (default 1)::

    HASA2     dA       = +HASA2 sin 2A
    HECE      dE       = +HECE cos E
    HSCA5CE8  dA cos E = +HSCA5CE8 cos 5A cos 8E     (S: "sideways", on the sky)

Results and coordinates by mount:

- alt-az: results ``A`` (azimuth), ``E`` (elevation), ``Z`` (zenith distance,
  ``dZ = -dE``), ``S`` (sideways, ``dA cos E``); coordinates ``A``, ``E``, ``Z``
  (``Z = 90 deg - E``);
- equatorial: results ``H`` (hour angle), ``D`` (declination), ``X``
  (sideways, ``dH cos D``); coordinates ``H``, ``D``.

The azimuth a harmonic uses is this library's, from North through East
(``A = pi - A_S``, ``A_S`` the run file's), and an azimuth result is ``dA`` in
that sense (``-dA_S``), unlike the standard terms (:mod:`isp_jax.models.tpoint.terms`),
which TPOINT writes with ``A_S``. This is what TPOINT does, measured: with it the
22-term automatic model TPOINT fitted to the AuxTel run of 2020-03-14
(``tests/data/auxtel_20200314.dat``, Rubin TSTN-014) is reproduced to 0.4 of its
sigmas; with ``A_S`` and ``dA_S`` six of its harmonics (HACA2, HASA7, HESA2, HSCE3,
HSSE8, HSCE8) came out with the opposite sign (``tests/test_pointing_published_auxtel.py``).
The coefficient multiplies the function with a plus sign, as in the manual.

Imports only numpy, jax and :mod:`isp_jax.models.tpoint.term_base` (the models layer).
"""

from __future__ import annotations

import re

import numpy as np

from isp_jax.models.tpoint.term_base import TpointTerm, namespace

__all__ = [
    "harmonic_term",
    "harmonic_names",
    "harmonic_basis",
    "harmonic_corrections",
    "HARMONIC_PATTERN",
]

_RESULTS = {"altaz": "AEZS", "equat": "HDX"}
_COORDS = {"altaz": "AEZ", "equat": "HD"}
#: the results and coordinates of the harmonics offered to term selection (no Z)
_SELECTED = {"altaz": ("AES", "AE"), "equat": ("HDX", "HD")}
HARMONIC_PATTERN = {
    mount: re.compile(
        rf"^H([{_RESULTS[mount]}])((?:[SC][{_COORDS[mount]}](?:[1-9][0-9]*)?){{1,2}})$"
    )
    for mount in _RESULTS
}
_FACTOR = re.compile(r"([SC])([AEZHD])([0-9]*)")
_WORDS = {"A": "azimuth", "E": "elevation", "Z": "zenith distance", "S": "sideways (dA cos E)",
          "H": "hour angle", "D": "declination", "X": "sideways (dH cos D)"}  # fmt: skip


def _coordinate(letter: str, x, y):
    """The coordinate a factor uses, radians (module docstring)."""
    if letter == "A":
        return x  # from North through East (module docstring)
    if letter == "Z":
        return np.pi / 2 - y
    return x if letter == "H" else y


def _factor_fn(fn: str, letter: str, multiple: int):
    def factor(x, y, xp):
        trig = xp.sin if fn == "S" else xp.cos
        return trig(multiple * _coordinate(letter, x, y))

    return factor


def _basis(result: str, factors):
    def basis(x, y, phi=0.0):
        xp = namespace(x, y)
        value = xp.ones_like(xp.asarray(y, dtype=xp.float64))
        for f in factors:
            value = value * f(x, y, xp)
        zero = xp.zeros_like(value)
        if result == "A":
            return value, zero  # dA, North through East (module docstring)
        if result == "H":
            return value, zero
        if result in ("E", "D"):
            return zero, value
        if result == "Z":
            return zero, -value
        if result == "S":
            return value / xp.cos(y), zero  # sideways dA cos E, on the sky
        return value / xp.cos(y), zero  # X: sideways dH cos D, on the sky

    return basis


def harmonic_term(name: str, mount: str = "altaz") -> TpointTerm | None:
    """The :class:`TpointTerm` of a generic harmonic ``name``, or None if it is not one."""
    match = HARMONIC_PATTERN.get(mount, HARMONIC_PATTERN["altaz"]).match(name.upper())
    if match is None:
        return None
    result, body = match.groups()
    parts = _FACTOR.findall(body)
    factors = [_factor_fn(fn, c, int(m or 1)) for fn, c, m in parts]
    text = " ".join(
        f"{'sin' if fn == 'S' else 'cos'} {'' if not m or m == '1' else m}{c}" for fn, c, m in parts
    )
    lhs = {"A": "dA", "S": "dA cos E", "X": "dH cos D"}.get(result, f"d{result}")
    tpoint_azimuth = "A" in body or result in "AS"
    return TpointTerm(
        name.upper(),
        f"harmonic: {_WORDS[result]} correction ~ {text}",
        f"{lhs} = +{name.upper()} {text}"
        + (" (azimuth from North through East)" if tpoint_azimuth else ""),
        _basis(result, factors),
        mount,
    )


def harmonic_names(mount: str = "altaz", *, order: int = 3) -> tuple[str, ...]:
    """All single-factor harmonics of ``mount`` with multiples 1..``order``, for term selection.

    Alt-az: results A, E, S on coordinates A and E (Z duplicates E up to sign);
    equatorial: results H, D, X on H and D.
    """
    results, coords = _SELECTED[mount]
    return tuple(
        f"H{r}{fn}{c}{'' if n == 1 else n}"
        for r in results
        for c in coords
        for n in range(1, order + 1)
        for fn in "SC"
    )


def _parse(name: str, mount: str):
    """``(result, [(is_sine, coordinate letter, multiple), ...])`` of a harmonic name."""
    match = HARMONIC_PATTERN.get(mount, HARMONIC_PATTERN["altaz"]).match(name.upper())
    result, body = match.groups()
    return result, [(fn == "S", c, int(m or 1)) for fn, c, m in _FACTOR.findall(body)]


def harmonic_basis(names, x, y, mount: str = "altaz"):
    """Each harmonic's ``(dX, dY)`` per arcsec at ``(x, y)``, shape ``(len(names), *shape)``,
    evaluated together: the same values as each :func:`harmonic_term`'s basis, in a few
    array operations over the harmonics instead of a few per harmonic, so that a model of
    many harmonics (a regularised sky model has hundreds) traces and compiles in the time
    of a small one. A missing second factor is ``cos(0 x) = 1``.
    """
    xp = namespace(x, y)
    x, y = xp.broadcast_arrays(xp.asarray(x, dtype=xp.float64),
                                xp.asarray(y, dtype=xp.float64))  # fmt: skip
    parsed = [_parse(n, mount) for n in names]
    coords = xp.stack([x, y, xp.pi / 2 - y])  # the letters A/H, E/D, Z
    slot = {"A": 0, "H": 0, "E": 1, "D": 1, "Z": 2}
    shape = (-1, *([1] * x.ndim))
    product = xp.ones((len(names), *x.shape))
    for position in (0, 1):
        factors = [f[position] if len(f) > position else (False, "A", 0) for _, f in parsed]
        sine = np.array([s for s, _, _ in factors]).reshape(shape)
        which = np.array([slot[c] for _, c, _ in factors], dtype=int)
        multiple = np.array([m for _, _, m in factors], dtype=np.float64).reshape(shape)
        angle = multiple * coords[which]
        product = product * xp.where(sine, xp.sin(angle), xp.cos(angle))

    def weight(letters, sign=1.0):
        return np.array([sign if r in letters else 0.0 for r, _ in parsed]).reshape(shape)

    d_x = weight("AH") * product
    if any(r in "SX" for r, _ in parsed):
        d_x = d_x + weight("SX") * product / xp.cos(y)
    d_y = (weight("ED") + weight("Z", -1.0)) * product
    return d_x, d_y


def harmonic_corrections(values_arcsec, names, x, y, mount: str = "altaz"):
    """The summed ``(dX, dY)`` of the harmonics ``names`` at ``(x, y)`` (:func:`harmonic_basis`)."""
    d_x, d_y = harmonic_basis(names, x, y, mount)
    xp = namespace(values_arcsec, d_x, d_y)
    values = xp.asarray(values_arcsec, dtype=xp.float64)
    return xp.tensordot(values, d_x, axes=1), xp.tensordot(values, d_y, axes=1)
