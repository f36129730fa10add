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
from isp_jax.runtime.caches import bounded_cache

__all__ = [
    "harmonic_term",
    "harmonic_names",
    "harmonic_basis",
    "harmonic_corrections",
    "harmonic_pattern",
]

_RESULTS = {"altaz": "AEZS", "equat": "HDX"}
_COORDS = {"altaz": "AEZ", "equat": "HD"}
#: the results and coordinates of the harmonics offered to term selection (no Z)
_SELECTED = {"altaz": ("AES", "AE"), "equat": ("HDX", "HD")}


@bounded_cache(4)
def harmonic_pattern(mount: str = "altaz") -> re.Pattern:
    """The pattern of a generic harmonic's name on ``mount`` (alt-az for any other), compiled
    on first use: a model of standard terms never needs it (every harmonic starts with H)."""
    mount = mount if mount in _RESULTS else "altaz"
    return re.compile(
        rf"^H([{_RESULTS[mount]}])((?:[SC][{_COORDS[mount]}](?:[1-9][0-9]*)?){{1,2}})$"
    )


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
    def basis(x, y, phi=0.0, xp=None):
        xp = namespace(x, y) if xp is None else xp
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
    key = name.upper()
    match = harmonic_pattern(mount).match(key) if key.startswith("H") else None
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
    match = harmonic_pattern(mount).match(name.upper())
    result, body = match.groups()
    return result, [(fn == "S", c, int(m or 1)) for fn, c, m in _FACTOR.findall(body)]


def _factor_table(names, x, y, mount: str):
    """The harmonics' factors as rows of one table: ``(table, rows, parsed)``.

    Each factor is the sine or cosine of a multiple of a coordinate; of those there are a
    few dozen, shared by hundreds of harmonics, so each is evaluated once: ``table`` holds
    their cosines then their sines, shape ``(2 K, *shape)``, and ``rows[p][k]`` is the row
    of harmonic ``k``'s factor ``p`` (a missing second factor is ``cos(0 x) = 1``).
    """
    xp = namespace(x, y)
    x, y = xp.broadcast_arrays(xp.asarray(x, dtype=xp.float64),
                                xp.asarray(y, dtype=xp.float64))  # fmt: skip
    parsed = [_parse(n, mount) for n in names]
    coords = xp.stack([x, y, xp.pi / 2 - y])  # the letters A/H, E/D, Z
    slot = {"A": 0, "H": 0, "E": 1, "D": 1, "Z": 2}
    factors = [[f[p] if len(f) > p else (False, "A", 0) for _, f in parsed] for p in (0, 1)]
    angles = sorted({(slot[c], m) for position in factors for _, c, m in position})
    where = {a: k for k, a in enumerate(angles)}
    angle = xp.stack([float(m) * coords[s] for s, m in angles])
    table = xp.concatenate([xp.cos(angle), xp.sin(angle)])
    rows = np.array([[where[(slot[c], m)] + len(angles) * s for s, c, m in position]
                     for position in factors])  # fmt: skip
    return table, rows, parsed


def _weights(parsed, letters, sign=1.0) -> np.ndarray:
    """1 (``sign``) for the harmonics whose result is one of ``letters``, else 0."""
    return np.array([sign if r in letters else 0.0 for r, _ in parsed])


def harmonic_basis(names, x, y, mount: str = "altaz"):
    """Each harmonic's ``(dX, dY)`` per arcsec at ``(x, y)``, shape ``(len(names), *shape)``,
    evaluated together: the same values as each :func:`harmonic_term`'s basis, in a few
    array operations over the harmonics instead of a few per harmonic, so that a model of
    many harmonics (a regularised sky model has hundreds) traces and compiles in the time
    of a small one.
    """
    xp = namespace(x, y)
    table, rows, parsed = _factor_table(names, x, y, mount)
    y = xp.broadcast_to(xp.asarray(y, dtype=xp.float64), table.shape[1:])
    shape = (-1, *([1] * y.ndim))
    product = xp.ones((len(names), *y.shape)) * table[rows[0]] * table[rows[1]]
    d_x = _weights(parsed, "AH").reshape(shape) * product
    if any(r in "SX" for r, _ in parsed):
        d_x = d_x + _weights(parsed, "SX").reshape(shape) * product / xp.cos(y)
    d_y = (_weights(parsed, "ED") + _weights(parsed, "Z", -1.0)).reshape(shape) * product
    return d_x, d_y


def harmonic_corrections(values_arcsec, names, x, y, mount: str = "altaz"):
    """The summed ``(dX, dY)`` of the harmonics ``names`` at ``(x, y)``: the sum of
    :func:`harmonic_basis` weighted by ``values_arcsec``, as the quadratic form ``t^T C t``
    of the factor table ``t`` (:func:`_factor_table`) with ``C[i, j]`` the summed values of
    the harmonics whose factors are rows ``i`` and ``j``. A pose then costs a product with
    a matrix of a few dozen rows instead of one term per harmonic (a sky model's hundreds,
    at every step of the readout's fixed point and every tangent of its Jacobian)."""
    table, rows, parsed = _factor_table(names, x, y, mount)
    xp = namespace(values_arcsec, table)
    values = xp.asarray(values_arcsec, dtype=xp.float64)
    size, shape = table.shape[0], table.shape[1:]
    flat = table.reshape(size, -1)

    def form(weights):
        summed = values * weights
        if xp is np:
            coef = np.zeros((size, size))
            np.add.at(coef, (rows[0], rows[1]), summed)
        else:
            coef = xp.zeros((size, size)).at[rows[0], rows[1]].add(summed)
        return xp.sum(flat * (coef @ flat), axis=0).reshape(shape)

    d_x = form(_weights(parsed, "AH"))
    if any(r in "SX" for r, _ in parsed):
        d_x = d_x + form(_weights(parsed, "SX")) / xp.cos(xp.asarray(y, dtype=xp.float64))
    d_y = form(_weights(parsed, "ED") + _weights(parsed, "Z", -1.0))
    return d_x, d_y
