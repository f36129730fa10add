"""TPOINT ALTAZ pointing runs: the file format and the :class:`PointingRun` it holds.

A TPOINT input file (TPOINT manual, "input data"; described in
``shared/data/pointing/README.md``) is made of records, one per line:

- ``!`` lines are comments;
- the first other line is the caption (the run's title);
- ``:`` lines are options (``: ALTAZ`` is the alt-az mount this reader accepts;
  ``: EQUAT``, ``: GERMAN``, ``: GIMBAL``, ... are refused as not supported);
- the next line is the site record: latitude (degrees, minutes, seconds), then
  optionally the UTC date (year, month, day), temperature (deg C), pressure
  (mbar), height (m), relative humidity (0-1), wavelength (um), lapse rate (K/m);
- then one observation per line: observed (true) azimuth and elevation, raw
  (encoder) azimuth and elevation, in degrees, azimuth South = 0, East = 90;
  further columns (e.g. a rotator angle) are kept as text;
- an observation line that starts with ``;`` is masked (read, kept, not
  fitted), text after a ``;`` elsewhere on a line is a comment, and ``END``
  ends the data (later lines are ignored).

``END`` is optional here: TPOINT stops at the end of the file as well, and
real exported runs (such as the MMT run beside the README) end without it;
:attr:`PointingRun.has_end` records which case a file was.

The azimuth is converted once, by :func:`south_to_north_azimuth`, to the
convention of the rest of the library (North = 0, East = 90).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError

__all__ = ["PointingRun", "read_tpoint", "south_to_north_azimuth"]

SUPPORTED_MOUNT = "ALTAZ"
UNSUPPORTED_MOUNTS = ("EQUAT", "GERMAN", "FORK", "GIMBAL", "ENGLISH", "YOKE")
SITE_FIELDS = (
    "temperature_C",
    "pressure_mbar",
    "height_m",
    "relative_humidity",
    "wavelength_um",
    "lapse_rate_K_per_m",
)


@dataclass(frozen=True, eq=False)
class PointingRun:
    """A TPOINT alt-az run. Angles float64 radians, azimuth North = 0, East = 90.

    Attributes:
        obs_az, obs_el: observed (true, from the star's astrometry) azimuth and
            elevation of each observation, shape ``(n,)``.
        raw_az, raw_el: the mount's raw (encoder) azimuth and elevation.
        masked: True for observations written as ``;`` lines (not fitted).
        extra: the columns after the fourth of each observation, as text.
        caption: the run's title line.
        options: the ``:`` option words, upper case, in file order.
        site: the site record (``latitude_deg``, ``date``, ``temperature_C``, ...).
        source: the file it was read from.
        lines: the file line (1-based) of each observation.
        comments: the ``!`` comment lines and trailing ``;`` comments.
        has_end: whether the file had an ``END`` record.
    """

    obs_az: np.ndarray
    obs_el: np.ndarray
    raw_az: np.ndarray
    raw_el: np.ndarray
    masked: np.ndarray
    extra: tuple[tuple[str, ...], ...] = ()
    caption: str = ""
    options: tuple[str, ...] = (SUPPORTED_MOUNT,)
    site: dict = field(default_factory=dict)
    source: str = "<memory>"
    lines: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    comments: tuple[str, ...] = ()
    has_end: bool = True

    @property
    def n_obs(self) -> int:
        return int(self.obs_az.shape[0])

    @property
    def n_used(self) -> int:
        """Observations that are fitted (not masked)."""
        return int(np.sum(~self.masked))


def south_to_north_azimuth(az_south_rad):
    """TPOINT azimuth (South = 0, East = 90) -> North = 0, East = 90, wrapped to [0, 2 pi).

    The one place the library converts between the two conventions: adding
    pi turns South into North and keeps East at +90 degrees.
    """
    return np.mod(np.asarray(az_south_rad, dtype=np.float64) + np.pi, 2.0 * np.pi)


# ---------------------------------------------------------------- records


def _numbers(words, *, path, line: int, what: str) -> list[float]:
    """Words -> floats; InputError naming the line for text, NaN or infinity."""
    values = []
    for word in words:
        try:
            value = float(word)
        except ValueError:
            raise InputError(f"{what}: {word!r} is not a number", path=path, line=line) from None
        if not math.isfinite(value):
            raise InputError(f"{what}: {word!r} is not a finite number", path=path, line=line)
        values.append(value)
    return values


def _parse_site(text: str, *, path, line: int) -> dict:
    """The site record: latitude d m s, then optional date and weather (module docstring)."""
    words = text.split()
    if len(words) < 3:
        raise InputError(
            "the site record needs the latitude as degrees minutes seconds", path=path, line=line
        )
    values = _numbers(words, path=path, line=line, what="site record")
    sign = -1.0 if words[0].startswith("-") else 1.0
    latitude_deg = sign * (abs(values[0]) + values[1] / 60.0 + values[2] / 3600.0)
    if abs(latitude_deg) > 90.0 or not (0 <= values[1] < 60 and 0 <= values[2] < 60):
        raise InputError(f"latitude {' '.join(words[:3])} is not a latitude", path=path, line=line)
    site = {"latitude_deg": latitude_deg}
    if len(values) >= 6:
        site["date"] = "{:04d}-{:02d}-{:02d}".format(*(int(v) for v in values[3:6]))
    site.update(zip(SITE_FIELDS, values[6:], strict=False))
    return site


def _parse_observation(text: str, *, path, line: int):
    """``A E A' E' [extra...]`` (degrees, S=0) -> (four floats, extra words)."""
    words = text.split()
    if len(words) < 4:
        raise InputError(
            f"an observation needs 4 columns (observed az, el, raw az, el); found {len(words)}",
            path=path,
            line=line,
        )
    values = _numbers(words[:4], path=path, line=line, what="observation")
    for el in (values[1], values[3]):
        if not -90.0 <= el <= 90.0:
            raise InputError(f"elevation {el:g} deg is outside [-90, 90]", path=path, line=line)
    return values, tuple(words[4:])


def _check_options(options: list[str], *, path) -> None:
    for word in options:
        if word in UNSUPPORTED_MOUNTS:
            raise InputError(
                f"': {word}' runs are not supported: only alt-az runs (': ALTAZ') are read",
                path=path,
            )
    if SUPPORTED_MOUNT not in options:
        raise InputError(
            "no ': ALTAZ' option line: TPOINT then assumes an equatorial mount,"
            " which is not supported",
            path=path,
        )


# ---------------------------------------------------------------- the reader


@dataclass
class _State:
    """What the line loop has collected so far."""

    caption: str | None = None
    site: dict | None = None
    options: list = field(default_factory=list)
    comments: list = field(default_factory=list)
    values: list = field(default_factory=list)
    masked: list = field(default_factory=list)
    extra: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    has_end: bool = False


def _split_comment(raw: str, state: _State) -> tuple[str, bool]:
    """Strip a trailing ``; comment``; a leading ``;`` before numbers marks a masked line."""
    stripped = raw.strip()
    masked = stripped.startswith(";") and stripped[1:].strip()[:1] in set("+-.0123456789")
    body = stripped[1:] if masked else stripped
    if ";" in body:
        body, comment = body.split(";", 1)
        state.comments.append(comment.strip())
    return body.strip(), masked


def _take_line(number: int, raw: str, state: _State, path) -> bool:
    """Consume one line into ``state``; False once ``END`` is reached."""
    stripped = raw.strip()
    if stripped.startswith("!"):
        state.comments.append(stripped[1:].strip())
        return True
    if state.caption is None and not stripped.startswith(":"):
        if stripped:
            state.caption = stripped
        return True
    if state.caption is None:
        state.caption = ""  # an option line first: the caption was left out
    body, masked = _split_comment(raw, state)
    if not body:
        return True
    if body.upper() == "END":
        state.has_end = True
        return False
    if body.startswith(":"):
        state.options.extend(body[1:].upper().split())
    elif state.site is None:
        _check_options(state.options, path=path)
        state.site = _parse_site(body, path=path, line=number)
    else:
        values, extra = _parse_observation(body, path=path, line=number)
        state.values.append(values)
        state.masked.append(masked)
        state.extra.append(extra)
        state.lines.append(number)
    return True


def _to_run(state: _State, path: Path) -> PointingRun:
    if state.caption is None:
        raise InputError("empty file: no caption, options, site record or data", path=path)
    if state.site is None:
        _check_options(state.options, path=path)
        raise InputError("no site record (latitude d m s ...) and no observations", path=path)
    if not state.values:
        raise InputError("no observations after the site record", path=path)
    deg = np.deg2rad(np.array(state.values, dtype=np.float64))
    return PointingRun(
        obs_az=south_to_north_azimuth(deg[:, 0]),
        obs_el=deg[:, 1],
        raw_az=south_to_north_azimuth(deg[:, 2]),
        raw_el=deg[:, 3],
        masked=np.array(state.masked, dtype=bool),
        extra=tuple(state.extra),
        caption=state.caption,
        options=tuple(state.options),
        site=state.site,
        source=str(path),
        lines=np.array(state.lines, dtype=np.int64),
        comments=tuple(state.comments),
        has_end=state.has_end,
    )


def read_tpoint(path: str | os.PathLike) -> PointingRun:
    """Read a TPOINT ALTAZ run (module docstring); one InputError with the line if malformed."""
    path = Path(path)
    text = read_user_text(path, "a TPOINT run", latin1_fallback=True)
    first = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    if "," in first and first.startswith(("#", "turntable_")):
        raise InputError("this looks like a CSV grid; use --format grid", path=path)
    state = _State()
    for number, raw in enumerate(text.splitlines(), start=1):
        if not _take_line(number, raw, state, path):
            break
    return _to_run(state, path)
