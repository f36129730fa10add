"""The MMT mount's raw pointing log (``point_YYYYMMDD.dat``) read as a :class:`PointingRun`.

One block per star, each line a key and values (``tests/data/README.md``)::

    CAT:  FK5-0711  18:55:20.111 +43:56:45.99 ...   catalogue star
    RAA:  77.3475476  347.2778909                    raw (encoder) elevation, azimuth, deg
    TAA:  77.3484799  -12.3860283                    true (apparent) elevation, azimuth, deg
    LST:  19:11:22.950                               local sidereal time
    AA:, ABS_AA:, TAPE_ALT_EW:, RRD:, ARD:, CRD:, SVEL:, SERR: (not used)

The ``LST:`` of the stars gives the run's ``time`` covariate (hours since the first star,
unwrapped at 24 h: :func:`isp_jax.models.tpoint.drift.hours_from_sidereal`), for drift
terms such as ``IA:time``; a log with a block lacking ``LST:`` has no covariate.

Both pairs are elevation first, then azimuth counted from North through East
(the star of the first block, at hour angle +0.26 h and declination 44 deg,
transits North of the MMT's zenith and is 12.4 deg West of North: azimuth
-12.4; the azimuth of every star computed from its ``ARD:`` place and ``LST:``
agrees, ``tests/test_pointing_mmt_log.py``). The reader keeps that azimuth, as
the library's convention is the same. The TPOINT file made from the 2021-08-21 log
(``tests/data/mmt_k_and_e_20210821.dat``) writes the azimuth ``180 - A``
(its South = 0, East = 90) and the observed elevation minus 5.9 arcsec (a
correction of that night, stated in the file's comments): this reader gives
the same run, to the file's rounding (checked in the tests), with
``el_offset_arcsec=-5.9``, and the other nights with no offset.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.io.format_base import SURE, InputFormat
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.drift import hours_from_sidereal
from isp_jax.units import ARCSEC

__all__ = ["read_mmt_log", "MmtLog", "MMT_LATITUDE_DEG"]

#: the MMT's latitude, +31 41 19.6 (the site record of the TPOINT file made from its log)
MMT_LATITUDE_DEG = 31.0 + 41.0 / 60.0 + 19.6 / 3600.0
_NEEDED = ("RAA", "TAA")


def _pair(words, *, path, line: int) -> tuple[float, float]:
    try:
        values = [float(w) for w in words[:2]]
    except ValueError:
        values = []
    if len(values) != 2 or not all(np.isfinite(values)):
        raise InputError(
            "expected two angles (elevation, azimuth) in degrees", path=path, line=line
        )
    return values[0], values[1]


def _blocks(text: str, path):
    """(line of CAT:, {key: (line, words)}) per star, in file order."""
    block = None
    for number, raw in enumerate(text.splitlines(), start=1):
        key, sep, rest = raw.strip().partition(":")
        if not sep:
            if raw.strip():
                raise InputError("expected 'KEY: values'", path=path, line=number)
            continue
        if key == "CAT":
            if block is not None:
                yield block
            block = (number, {"CAT": (number, rest.split())})
        elif block is None:
            raise InputError(f"{key}: before the first CAT: line", path=path, line=number)
        else:
            block[1][key] = (number, rest.split())
    if block is not None:
        yield block


def read_mmt_log(
    path: str | os.PathLike,
    *,
    el_offset_arcsec: float = 0.0,
    latitude_deg: float = MMT_LATITUDE_DEG,
    caption: str | None = None,
) -> PointingRun:
    """Read an MMT raw pointing log (module docstring) as an alt-az :class:`PointingRun`.

    ``el_offset_arcsec`` is added to the observed elevations (-5.9 reproduces
    the 2021-08-21 TPOINT file). Azimuths are the log's (North = 0, East = 90),
    wrapped to [0, 360) deg, so the run is the one
    :func:`~isp_jax.io.tpoint_file.read_tpoint` gives for the file made
    from the log (its ``180 - A`` converted back). InputError naming the line for
    a malformed block.
    """
    path = Path(path)
    text = read_user_text(path, "an MMT pointing log", latin1_fallback=True)
    rows, lines, names, sidereal = [], [], [], []
    for start, block in _blocks(text, path):
        missing = [k for k in _NEEDED if k not in block]
        if missing:
            raise InputError(f"star block without {', '.join(missing)}:", path=path, line=start)
        raw_el, raw_az = _pair(block["RAA"][1], path=path, line=block["RAA"][0])
        obs_el, obs_az = _pair(block["TAA"][1], path=path, line=block["TAA"][0])
        rows.append((obs_az, obs_el, raw_az, raw_el))
        lines.append(start)
        names.append(block["CAT"][1][0] if block["CAT"][1] else "")
        sidereal.append(_sidereal_hours(block.get("LST"), path=path))
    if not rows:
        raise InputError("no star blocks (CAT: lines) in the log", path=path)
    deg = np.deg2rad(np.array(rows, dtype=np.float64))
    n = len(rows)
    return PointingRun(
        obs_az=np.mod(deg[:, 0], 2.0 * np.pi),
        obs_el=deg[:, 1] + float(el_offset_arcsec) * ARCSEC,
        raw_az=np.mod(deg[:, 2], 2.0 * np.pi),
        raw_el=deg[:, 3],
        masked=np.zeros(n, dtype=bool),
        extra=tuple((name,) for name in names),
        caption=caption or f"MMT raw pointing log {path.name}",
        options=("ALTAZ",),
        site={"latitude_deg": float(latitude_deg)},
        source=str(path),
        lines=np.array(lines, dtype=np.int64),
        has_end=False,
        mount="altaz",
        format="mmtlog",
        covariates={} if None in sidereal else {"time": hours_from_sidereal(sidereal)},
    )


def _sidereal_hours(entry, *, path) -> float | None:
    """``LST: hh:mm:ss.sss`` -> hours; None when the block has no ``LST:``."""
    if entry is None:
        return None
    line, words = entry
    parts = words[0].split(":") if words else []
    try:
        h, m, sec = (float(p) for p in parts)
    except ValueError:
        h = m = sec = float("nan")
    if len(parts) != 3 or not (0 <= h < 24 and 0 <= m < 60 and 0 <= sec < 60):
        raise InputError("LST: expected the sidereal time as hh:mm:ss", path=path, line=line)
    return h + m / 60.0 + sec / 3600.0


class MmtLog(InputFormat):
    """The MMT's raw pointing log (module docstring): a ``CAT:``, ``RAA:`` or ``TAA:`` line
    decides."""

    name = "mmtlog"
    help = "MMT mount raw pointing log (CAT:/RAA:/TAA: blocks)"

    def sniff_line(self, line: str) -> int:
        return SURE if line.startswith(("CAT:", "RAA:", "TAA:")) else 0

    def read(self, path, setup="paper") -> PointingRun:
        return read_mmt_log(path)
