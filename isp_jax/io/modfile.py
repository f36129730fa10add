"""TPOINT model files (``.mod``): the coefficients of a fitted pointing model, read and written.

The layout, as TPOINT writes it (its ``OUTMOD``/``INMOD`` files; every real file in
``tests/data`` is reproduced byte for byte by :func:`format_mod`)::

    LSST Auxiliary Telescope, 2020 Mar 15 UTC 2 27 13     <- caption
    T   44   5.4571    0.000   0.0000                     <- T, stars, sky RMS, two fields
      IA       -269.5012     2.56775                      <- term, value, sigma (arcsec)
     =IE         +0.0000                                  <- "=": a fixed term, no sigma
    & HACA2     -11.8900     1.98195                      <- "&": a generic harmonic
    END

Columns: the harmonic flag, the fixed flag, the name (8 wide), the value (``%+10.4f``),
the sigma (``%12.5f``). The ``T`` record is the star count, the sky RMS and two numbers
TPOINT writes as ``0.000`` and ``0.0000`` in every real file we have (their meaning is not
published); this library writes them so. On reading, the numbers after the star count
are optional: the first is ``rms_arcsec``, and a third is ``popn_sd_arcsec`` only in the
three-number layout this library wrote before (``T 80 0.9319 0.9823``); with TPOINT's
four it is NaN. Terms stay in the order given, fixed ones in their place. Lines starting
with ``!`` are comments.

Sigma convention: TPOINT's sigmas count stars, not residuals. Measured on TPOINT models of
real AuxTel runs (``tests/test_pointing_published_auxtel.py``), TPOINT's sigma is this
library's standard error times ``sqrt((2n - m) / n)`` within 1% (n stars, m free terms):
the covariance scaled by ``chi^2 / n`` (the sky RMS^2) instead of ``chi^2 / (2n - m)``
(1.38 for the MMT run's 80 stars and 8 terms). ``model.mod`` carries TPOINT's
(:func:`tpoint_sigmas`); ours stay in ``fit.json``. :func:`read_mod` gives the sigmas as
written; a model read from the file (:func:`isp_jax.apply.load_model`) converts them back.

:func:`write_mod` and :func:`read_mod` are the public entry points (the
``apply``/``predict`` commands read models with :func:`read_mod`).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.models.tpoint.harmonics import harmonic_term
from isp_jax.models.tpoint.terms import lookup
from isp_jax.outputs import atomic_write_text

__all__ = ["TpointModel", "write_mod", "read_mod", "format_mod", "tpoint_sigmas"]

_TERM = re.compile(r"^([=&][=&\s]*)?([A-Za-z][A-Za-z0-9]*)\s+(\S+)(?:\s+(\S+))?\s*$")


@dataclass(frozen=True)
class TpointModel:
    """A TPOINT model: term names with values and sigmas (arcsec) and which are fixed.

    Attributes:
        names: the terms in file order.
        values: their values, arcsec.
        sigmas: their sigmas, arcsec (NaN when the file gave none, as for fixed terms).
        fixed: True for a term written with ``=`` (held, not fitted).
        caption: the first line.
        n_obs: the star count of the ``T`` record (0 when absent).
        rms_arcsec, popn_sd_arcsec: sky RMS and popn SD of the ``T`` record (NaN if absent).
    """

    names: tuple[str, ...]
    values: tuple[float, ...]
    sigmas: tuple[float, ...]
    fixed: tuple[bool, ...]
    caption: str = ""
    n_obs: int = 0
    rms_arcsec: float = float("nan")
    popn_sd_arcsec: float = float("nan")


def tpoint_sigmas(stderr, n_stars: int, n_free: int) -> list[float]:
    """TPOINT's sigmas of the standard errors ``stderr`` of a fit of ``n_free`` terms to
    ``n_stars`` stars: ``stderr * sqrt((2n - m) / n)`` (module docstring)."""
    scale = math.sqrt(max(2 * n_stars - n_free, 0) / n_stars) if n_stars > 0 else float("nan")
    return [float(s) * scale for s in stderr]


def _term_line(name: str, value: float, sigma: float, *, fixed: bool) -> str:
    harmonic = "&" if harmonic_term(name) is not None else " "
    line = f"{harmonic}{'=' if fixed else ' '}{name.upper():<8s}{float(value):+10.4f}"
    if not fixed and sigma is not None and math.isfinite(float(sigma)):
        line += f"{float(sigma):12.5f}"
    return line


def format_mod(
    names: Sequence[str],
    values: Sequence[float],
    sigmas: Sequence[float] | None = None,
    *,
    fixed: dict[str, float] | None = None,
    caption: str = "",
    n_obs: int = 0,
    rms_arcsec: float = float("nan"),
    order: Sequence[str] | None = None,
) -> str:
    """The text of a ``.mod`` file as TPOINT writes it (module docstring).

    ``names``, ``values``, ``sigmas``: the fitted terms (sigmas in the convention wanted
    in the file: :func:`tpoint_sigmas` for TPOINT's); ``fixed``: held terms and their
    values; ``order``: every name, free and fixed, in the order to write (default: the
    fitted terms, then the fixed ones).
    """
    sig = [float("nan")] * len(names) if sigmas is None else [float(s) for s in sigmas]
    free = {n.upper(): (float(v), s) for n, v, s in zip(names, values, sig, strict=True)}
    held = {n.upper(): float(v) for n, v in (fixed or {}).items()}
    order = [n.upper() for n in order] if order is not None else [*free, *held]
    if sorted(order) != sorted([*free, *held]):
        raise InputError(f"order {order} must list the free and fixed terms once each")
    rms = float(rms_arcsec) if math.isfinite(float(rms_arcsec)) else 0.0
    lines = [caption.strip() or "isp_jax pointing model"]
    lines.append(f"T{int(n_obs):5d}{rms:9.4f}{0.0:9.3f}{0.0:9.4f}")
    for name in order:
        if name in free:
            lines.append(_term_line(name, *free[name], fixed=False))
        else:
            lines.append(_term_line(name, held[name], None, fixed=True))
    return "\n".join([*lines, "END"]) + "\n"


def write_mod(path: str | os.PathLike, names, values, sigmas=None, **kwargs) -> Path:
    """Write a ``.mod`` file atomically (:func:`format_mod`'s arguments); returns the path."""
    path = Path(path)
    atomic_write_text(path, format_mod(names, values, sigmas, **kwargs))
    return path


def _float(word: str, *, path, line: int, what: str) -> float:
    try:
        if not word.isascii():  # float() reads fullwidth and other scripts' digits
            raise ValueError(word)
        return float(word)
    except ValueError:
        raise InputError(f"{what}: {word!r} is not a number", path=path, line=line) from None


#: the largest term a ``.mod`` file may hold: an angle, at most half a turn (arcsec)
MAX_TERM_ARCSEC = 648_000.0


def _term_value(word: str, *, path, line: int, what: str) -> float:
    """A term's value: a finite number within :data:`MAX_TERM_ARCSEC`."""
    value = _float(word, path=path, line=line, what=what)
    if not math.isfinite(value) or abs(value) > MAX_TERM_ARCSEC:
        raise InputError(
            f"{what}: {word!r} arcsec is not a finite angle within +-{MAX_TERM_ARCSEC:g} arcsec",
            path=path,
            line=line,
        )
    return value


def _stats(words, path, line):
    """``(n, sky RMS, popn SD)`` of a ``T`` record: the popn SD only from this library's
    layout (three numbers); TPOINT's own (``T 16 12.5338 0.000 0.0000``) has two more
    numbers that are not the popn SD (tests/data/README-auxtel.md), read as NaN."""
    numbers = [_float(w, path=path, line=line, what="T record") for w in words[1:]]
    if numbers and not (0 <= numbers[0] <= 1e9 and numbers[0] == int(numbers[0])):
        raise InputError(f"T record: {words[1]!r} is not a star count", path=path, line=line)
    n = int(numbers[0]) if numbers else 0
    rms = numbers[1] if len(numbers) > 1 else float("nan")
    popn_sd = numbers[2] if len(numbers) == 3 else float("nan")
    return n, rms, popn_sd


def _is_record(line: str) -> bool:
    """``line`` is a ``T`` record or a term of a TPOINT model (a known term's name and a
    number), not a caption."""

    words = line.split()
    if words[0].upper() in ("T", "S", "END") and (len(words) == 1 or words[1][:1].isdigit()):
        return True
    match = _TERM.match(line.strip())
    if match is None:
        return False
    try:
        float(match.group(3))
    except ValueError:
        return False
    for mount in ("altaz", "equat"):
        try:
            lookup(match.group(2).upper(), mount)
            return True
        except InputError:
            pass
    return False


def read_mod(path: str | os.PathLike) -> TpointModel:
    """Read a ``.mod`` file (module docstring); InputError with the line if malformed."""
    path = Path(path)
    text = read_user_text(path, "a TPOINT model", latin1_fallback=True)
    caption, stats, terms = None, (0, float("nan"), float("nan")), []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip()
        if not line.strip() or line.lstrip().startswith("!"):
            continue
        if caption is None:
            if _is_record(line):  # a caption lost: the first term must not become one
                raise InputError("no caption line: a .mod file starts with its caption, then "
                                 "the T record and the terms; add a caption line above this "
                                 "one", path=path, line=number)  # fmt: skip
            caption = line.strip()
            continue
        words = line.split()
        if words[0].upper() == "END":
            break
        if words[0].upper() in ("T", "S") and len(words) > 1 and words[1][:1].isdigit():
            stats = _stats(words, path, number)
            continue
        match = _TERM.match(line.strip())
        if match is None:
            raise InputError("expected 'NAME value [sigma]' or END", path=path, line=number)
        flags, name, value, sigma = match.groups()
        value = _term_value(value, path=path, line=number, what=name)
        sigma = float("nan") if sigma is None else _float(sigma, path=path, line=number, what=name)
        if sigma < 0 or math.isinf(sigma) or sigma > MAX_TERM_ARCSEC:
            raise InputError(f"{name}: the sigma {sigma!r} is not a standard error (a number "
                             f"from 0 to {MAX_TERM_ARCSEC:g} arcsec)", path=path,
                             line=number)  # fmt: skip
        terms.append((name.upper(), value, sigma, "=" in (flags or "")))
    if caption is None or not terms:
        raise InputError("no terms: a .mod file is a caption, terms and END", path=path)
    names = tuple(t[0] for t in terms)
    if len(set(names)) != len(names):
        raise InputError(f"a term appears twice in {names}", path=path)
    return TpointModel(
        names=names,
        values=tuple(t[1] for t in terms),
        sigmas=tuple(t[2] for t in terms),
        fixed=tuple(t[3] for t in terms),
        caption=caption,
        n_obs=stats[0],
        rms_arcsec=stats[1],
        popn_sd_arcsec=stats[2],
    )
