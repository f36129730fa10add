"""katpoint's 22-parameter alt-az ``PointingModel`` (P1...P22), read and written, and
mapped to and from TPOINT's terms where they correspond.

katpoint (the radio telescopes' pointing library, after the VLBI Field System) writes
its correction from the requested (true) position to the one the mount is pointed at,
``pointed = requested + delta``, azimuth from North through East, radians::

    dA = P1 + P3 tan E - P4 sec E + P5 sin A tan E - P6 cos A tan E + P12 A
         + P13 cos A + P14 sin A + P17 cos 2A + P18 sin 2A
    dE = P5 cos A + P6 sin A + P7 + P8 cos E + P9 E + P11 sin E + P15 cos 2A
         + P16 sin 2A + P19 cos 8E + P20 sin 8E + P21 cos A + P22 sin A

This library's TPOINT terms (:mod:`isp_jax.models.tpoint.terms`, same azimuth) correct
the raw position to the true one, ``true = raw + d``, both evaluated at the true
position: so ``d = -delta`` exactly, and each parameter is one term times a sign
(:data:`TERMS`; P8 is TPOINT's ``TF``, P13 and P14 its azimuth centring ``ACEC`` and
``ACES``, P15...P22 the harmonics ``HECA2 HESA2 HACA2 HASA2 HECE8 HESE8 HECA HESA``).
Where several TPOINT terms share a parameter's column (``TF``, ``ECEC`` and ``HECE`` are
all ``cos E`` in elevation) they add into it on writing; on reading each parameter gives
its first name.

No TPOINT term of this library corresponds to P9 and P12 (encoder scale factors: linear
in the angle, not periodic), nor to P2 and P10 (katpoint's alt-az model ignores them),
and no katpoint parameter to ``TX``, the Nasmyth terms, drift terms or other harmonics:
a model that needs one is refused with an :class:`~isp_jax.errors.InputError` naming it,
never converted approximately. (katpoint caps ``sec E`` within 6 arcmin of the zenith;
this library does not: the two differ only there.)

The file is katpoint's config file (``PointingModel.tofile``: a ``[header]`` section and
a ``[params]`` section of ``p1 = -0:04:29.50120 ; deg (...)``, angles in sexagesimal
degrees, the scale factors bare numbers); katpoint's one-line description string
(``PointingModel.description``: up to 22 values separated by spaces or commas) is read
too. Imports only the base layer.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.outputs import atomic_write_text
from isp_jax.units import ARCSEC_PER_RAD

__all__ = [
    "N_PARAMS",
    "TERMS",
    "UNMAPPED",
    "katpoint_to_tpoint",
    "tpoint_to_katpoint",
    "read_katpoint",
    "format_katpoint",
    "write_katpoint",
    "is_katpoint_text",
]

N_PARAMS = 22
#: the scale factors (bare numbers); every other parameter is an angle
_SCALES = (9, 12)
#: TPOINT term -> (katpoint parameter number, sign): ``P = sign * term`` (both the same
#: angle; the sign is ``d = -delta`` and each term's own sign, module docstring)
TERMS: dict[str, tuple[int, int]] = {
    "IA": (1, -1), "NPAE": (3, -1), "CA": (4, +1), "AN": (5, -1), "AW": (6, -1),
    "IE": (7, -1), "TF": (8, +1), "ECEC": (8, -1), "HECE": (8, -1),
    "ECES": (11, -1), "HESE": (11, -1), "ACEC": (13, -1), "HACA": (13, -1),
    "ACES": (14, +1), "HASA": (14, -1), "HECA2": (15, -1), "HESA2": (16, -1),
    "HACA2": (17, -1), "HASA2": (18, -1), "HECE8": (19, -1), "HESE8": (20, -1),
    "HECA": (21, -1), "HESA": (22, -1),
}  # fmt: skip
#: the parameters no TPOINT term of this library corresponds to, and why
UNMAPPED = {
    2: "katpoint's alt-az model ignores it (azimuth gravitational sag)",
    9: "an elevation encoder scale factor (dE = P9 E): no TPOINT term here",
    10: "katpoint's alt-az model ignores it (redundant with P8)",
    12: "an azimuth encoder scale factor (dA = P12 A): no TPOINT term here",
}
#: each parameter's TPOINT name on reading (the first of its column)
_NAME = {p: name for name, (p, _) in reversed(TERMS.items())}


def tpoint_to_katpoint(names: Sequence[str], values_arcsec: Sequence[float]) -> list[float]:
    """The 22 katpoint parameters (radians; P9 and P12 zero) of a TPOINT alt-az model.

    InputError naming every term that has no katpoint parameter.
    """
    missing = [n for n in names if n.strip().upper() not in TERMS]
    if missing:
        raise InputError(
            f"katpoint's PointingModel has no parameter for {', '.join(missing)}; it maps "
            f"only {', '.join(TERMS)} (isp_jax.io.katpoint)"
        )
    params = [0.0] * N_PARAMS
    for name, value in zip(names, values_arcsec, strict=True):
        number, sign = TERMS[name.strip().upper()]
        params[number - 1] += sign * float(value) / ARCSEC_PER_RAD
    return params


def katpoint_to_tpoint(params: Sequence[float]) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """The TPOINT terms (names, arcsec) of katpoint's parameters (radians, P1 first; the
    zero ones left out). InputError naming a nonzero parameter without a TPOINT term."""
    if len(params) != N_PARAMS:
        raise InputError(f"a katpoint model has {N_PARAMS} parameters, got {len(params)}")
    refused = [f"P{p} ({why})" for p, why in UNMAPPED.items() if params[p - 1] != 0.0]
    if refused:
        raise InputError("no TPOINT term corresponds to katpoint's " + "; ".join(refused))
    names, values = [], []
    for p, value in enumerate(params, start=1):
        if value != 0.0:
            name = _NAME[p]
            names.append(name)
            values.append(TERMS[name][1] * value * ARCSEC_PER_RAD)
    return tuple(names), tuple(values)


_SEXAGESIMAL = re.compile(r"^([+-]?)(\d+(?:\.\d*)?)(?::(\d+(?:\.\d*)?))?(?::(\d+(?:\.\d*)?))?$")


def _angle(text: str, where: dict) -> float:
    """katpoint's angle string (degrees, ``D:M:S.s`` or decimal, an optional ``d``) ->
    radians."""
    word = text.strip()
    word = word[:-1] if word.endswith("d") else word
    match = _SEXAGESIMAL.match(word)
    if match is None:
        raise InputError(f"{text!r} is not an angle in degrees (D:M:S or decimal)", **where)
    sign, d, m, s = match.groups()
    degrees = float(d) + float(m or 0) / 60.0 + float(s or 0) / 3600.0
    if degrees > 180.0:
        raise InputError(f"{text!r} is more than 180 degrees", **where)
    return math.radians(-degrees if sign == "-" else degrees)


def _value(number: int, text: str, where: dict) -> float:
    if number not in _SCALES:
        return _angle(text, where)
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"P{number}: {text!r} is not a number", **where) from None
    if not math.isfinite(value) or abs(value) > 1.0:
        raise InputError(f"P{number}: {text!r} is not a scale factor within +-1", **where)
    return value


def is_katpoint_text(text: str) -> bool:
    """Whether ``text`` is katpoint's config file (a ``[params]`` section)."""
    return re.search(r"^\s*\[params\]\s*$", text, re.MULTILINE | re.IGNORECASE) is not None


def read_katpoint(path: str | os.PathLike) -> tuple[list[float], dict[str, str]]:
    """katpoint's parameters (radians, P1 first) and header of a config file or a
    description line; InputError naming the file (and line) when malformed."""
    path = Path(path)
    text = read_user_text(path, "a katpoint pointing model")
    if not is_katpoint_text(text):
        lines = [s for s in text.splitlines() if s.strip() and not s.lstrip().startswith("#")]
        if len(lines) != 1:
            raise InputError("expected katpoint's config file ([header], [params]) or its "
                             "one-line description string", path=path)  # fmt: skip
        words = [w.strip() for w in lines[0].split(",")] if "," in lines[0] else lines[0].split()
        if len(words) > N_PARAMS:
            raise InputError(f"{len(words)} values: katpoint has {N_PARAMS}", path=path)
        where = {"path": path, "line": text.splitlines().index(lines[0]) + 1}
        params = [_value(p, w, where) for p, w in enumerate(words, start=1)]
        return params + [0.0] * (N_PARAMS - len(params)), {}
    import configparser  # lazy: only a katpoint file read needs it (a fit writes one)

    cfg = configparser.ConfigParser(inline_comment_prefixes=(";", "#"), interpolation=None)
    try:
        cfg.read_string(text, source=str(path))
    except configparser.Error as exc:
        raise InputError(f"not katpoint's config file: {' '.join(str(exc).split())}",
                         path=path) from None  # fmt: skip
    known = {f"p{p}" for p in range(1, N_PARAMS + 1)}
    unknown = sorted(set(cfg["params"]) - known)
    if unknown:
        raise InputError(f"[params]: unknown parameter(s) {', '.join(unknown)} (P1...P22)",
                         path=path)  # fmt: skip
    where = {"path": path}
    params = [_value(p, cfg["params"].get(f"p{p}", "0"), where) for p in range(1, 23)]
    header = dict(cfg["header"]) if cfg.has_section("header") else {}
    return params, header


def _angle_text(radians: float) -> str:
    """Sexagesimal degrees as katpoint writes them, to 1e-5 arcsec (katpoint's own: 0.1)."""
    if radians == 0.0:
        return "0"
    total = round(abs(math.degrees(radians)) * 3600.0, 5)
    d, rest = divmod(total, 3600.0)
    m, s = divmod(rest, 60.0)
    return f"{'-' if radians < 0 else ''}{int(d)}:{int(m):02d}:{s:08.5f}"


_DOCS = {
    1: "az offset [tpoint -IA]", 2: "az gravitational sag, unused", 3: "axis skew [tpoint -NPAE]",
    4: "collimation [tpoint CA]", 5: "tilt out [tpoint -AN]", 6: "tilt over [tpoint -AW]",
    7: "el offset [tpoint -IE]", 8: "gravity sag [tpoint TF, -ECEC]",
    9: "el scale factor", 10: "cos(el) in delta_el, unused", 11: "el centring [tpoint -ECES]",
    12: "az scale factor", 13: "az centring [tpoint -ACEC]", 14: "az centring [tpoint ACES]",
    15: "[tpoint -HECA2]", 16: "[tpoint -HESA2]", 17: "[tpoint -HACA2]", 18: "[tpoint -HASA2]",
    19: "[tpoint -HECE8]", 20: "[tpoint -HESE8]", 21: "[tpoint -HECA]", 22: "[tpoint -HESA]",
}  # fmt: skip


def format_katpoint(params: Sequence[float], header: dict[str, str] | None = None) -> str:
    """katpoint's config file of 22 parameters (radians; the nonzero ones are listed, as
    katpoint's ``tofile`` does)."""
    lines = ["[header]"]
    lines += [f"{k} = {' '.join(str(v).split())}" for k, v in (header or {}).items()]
    lines += ["", "[params]"]
    for p, value in enumerate(params, start=1):
        if value != 0.0:
            text = f"{value:.9g}" if p in _SCALES else _angle_text(value)
            unit = "" if p in _SCALES else "deg"
            lines.append(f"p{p:<3d}= {text:<16s}; {unit:3s} ({_DOCS[p]})")
    return "\n".join(lines) + "\n"


def write_katpoint(path: str | os.PathLike, names: Sequence[str], values_arcsec,
                   header: dict[str, str] | None = None) -> Path:  # fmt: skip
    """Write TPOINT alt-az terms as katpoint's config file, atomically; InputError (nothing
    written) when a term has no katpoint parameter."""
    text = format_katpoint(tpoint_to_katpoint(names, values_arcsec), header)
    path = Path(path)
    atomic_write_text(path, text)
    return path
