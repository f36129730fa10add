"""TPOINT ALTAZ pointing runs: the file format and the :class:`PointingRun` it holds.

A TPOINT input file (TPOINT manual, "input data"; described in
``tests/data/README.md``) is made of records, one per line:

- ``!`` lines are comments;
- the first other line is the caption (the run's title);
- ``:`` lines are options: ``: ALTAZ`` (alt-az mount) and ``: EQUAT``
  (equatorial mount; a run without a mount option is equatorial, as in TPOINT)
  are read; ``: GERMAN``, ``: GIMBAL``, ... are refused as not supported.
  ``: ROTNL`` / ``: ROTNR`` (a Nasmyth rotator, left or right) are accepted and
  then the first extra column is the rotator angle (degrees);
- the next line is the site record: latitude (degrees, minutes, seconds), then
  optionally the UTC date (year, month, day), temperature (deg C), pressure
  (mbar), height (m), relative humidity (0-1), wavelength (um), lapse rate (K/m);
- then one observation per line. ALTAZ: observed (true) azimuth and
  elevation, raw (encoder) azimuth and elevation, in degrees, azimuth
  South = 0, East = 90. EQUAT: observed right ascension (h m s) and
  declination (d m s), raw right ascension (h m s) and declination (d m s),
  then the sidereal time (h m, minutes decimal); the reader turns them into
  hour angles ``H = LST - RA`` (positive West), and the sidereal times into the
  ``time`` covariate (hours since the first star, :mod:`isp_jax.models.tpoint.drift`).
  Further columns (e.g. a rotator angle) are kept as text;
- an observation line that starts with ``;`` is masked (read, kept, not
  fitted; one whose values are not finite angles, as ``nan`` for a lost star, is
  counted and listed, ``PointingRun.unread_masked``, and not read further), text
  after a ``;`` elsewhere on a line is a comment, and ``END`` ends the data (later
  lines are ignored).

``END`` is optional here: TPOINT stops at the end of the file as well, and
real exported runs (such as the MMT run beside the README) end without it;
:attr:`PointingRun.has_end` records which case a file was.

The azimuth is converted once, by :func:`south_to_north_azimuth`, to the
convention of the rest of the library (North = 0, East = 90, clockwise seen from
above): ``A_N = 180 deg - A_S``, since TPOINT's South = 0, East = 90 runs
counter-clockwise. An azimuth difference changes sign with it (``dA_N = -dA_S``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax.errors import InputError
from isp_jax.io.format_base import LIKELY, SURE, InputFormat
from isp_jax.models.tpoint.drift import hours_from_sidereal

__all__ = [
    "PointingRun",
    "read_tpoint",
    "south_to_north_azimuth",
    "north_to_south_azimuth",
    "mask_lines",
]

SUPPORTED_MOUNT = "ALTAZ"
EQUATORIAL = "EQUAT"
UNSUPPORTED_MOUNTS = ("GERMAN", "FORK", "GIMBAL", "ENGLISH", "YOKE")
ROTATOR_OPTIONS = ("ROTNL", "ROTNR")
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
    """A TPOINT run. Angles float64 radians, azimuth North = 0, East = 90.

    Attributes:
        obs_az, obs_el: observed (true, from the star's astrometry) azimuth and
            elevation of each observation, shape ``(n,)``; for an equatorial
            run (``mount == "equat"``) the hour angle (positive West) and the
            declination.
        raw_az, raw_el: the mount's raw (encoder) azimuth and elevation (or hour
            angle and declination).
        masked: True for observations written as ``;`` lines (not fitted).
        extra: the columns after the fourth of each observation, as text.
        caption: the run's title line.
        options: the ``:`` option words, upper case, in file order.
        site: the site record (``latitude_deg``, ``date``, ``temperature_C``, ...).
        source: the file it was read from.
        lines: the file line (1-based) of each observation.
        comments: the ``!`` comment lines and trailing ``;`` comments.
        has_end: whether the file had an ``END`` record.
        mount: ``"altaz"`` or ``"equat"``.
        rotator: the rotator angle of each observation (radians) when the run
            has a ``: ROTNL``/``: ROTNR`` option, else None.
        covariates: per-observation covariates of drift terms by name (``"time"``: hours
            since the first star; :mod:`isp_jax.models.tpoint.drift`), where the file gives
            them: the sidereal time of an equatorial run, the ``LST:`` of an MMT log; and
            the site record's ``"temperature"`` and ``"pressure"``, the same for every star.
        unread_masked: the masked (``;``) lines that hold no observation (a value ``nan``,
            text): ``(file line, text)``, masked whatever they hold and not in the arrays.
        format: the input format it was read in (``"tpoint"``, ``"mmtlog"``:
            :data:`isp_jax.io.formats.INPUT_FORMATS`).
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
    mount: str = "altaz"
    rotator: np.ndarray | None = None
    covariates: dict = field(default_factory=dict)
    unread_masked: tuple[tuple[int, str], ...] = ()
    format: str = "tpoint"
    #: the Source protocol (:mod:`isp_jax.io.source`): stars observed on a mount
    source_kind: ClassVar[str] = "run"

    @property
    def n_obs(self) -> int:
        return int(self.obs_az.shape[0])

    def used_readouts(self, channels) -> np.ndarray:
        """``(n_obs, len(channels))`` bool: both sky channels of every unmasked star."""
        return np.repeat(~np.asarray(self.masked, bool)[:, None], len(channels), axis=1)

    def describe(self) -> dict:
        """The input's JSON (``fit.json``'s ``"input"``): format, counts and caption."""
        return {"format": self.format, "n_poses": self.n_obs, "n_used": self.n_used,
                "caption": self.caption}  # fmt: skip

    @property
    def n_used(self) -> int:
        """Observations that are fitted (not masked)."""
        return int(np.sum(~self.masked))

    @property
    def latitude_rad(self) -> float:
        """The site latitude (radians) from the site record (0 when absent)."""
        return float(np.deg2rad(self.site.get("latitude_deg", 0.0)))


def mask_lines(run: PointingRun, lines) -> PointingRun:
    """``run`` with the observations on the given file lines masked (``--mask LINE,...``).

    InputError naming a line that holds no observation.
    """
    import dataclasses

    wanted = [int(x) for x in lines]
    missing = [x for x in wanted if x not in set(run.lines.tolist())]
    if missing:
        raise InputError(
            f"--mask: line(s) {', '.join(map(str, missing))} hold no observation",
            path=run.source,
        )
    masked = run.masked | np.isin(run.lines, wanted)
    return dataclasses.replace(run, masked=masked)


def south_to_north_azimuth(az_south_rad):
    """TPOINT azimuth (South = 0, East = 90) -> North = 0, East = 90, wrapped to [0, 2 pi).

    ``A_N = pi - A_S``: TPOINT's azimuth runs South -> East -> North (counter-clockwise
    seen from above), the library's North -> East -> South (clockwise, the compass).
    South (A_S = 0) -> 180, East (90) -> 90, North (180) -> 0, West (270) -> 270.
    The map is its own inverse (:func:`north_to_south_azimuth`). Pinned against the
    MMT logs' sidereal time and star places in ``tests/test_pointing_mmt_log.py``.
    """
    return np.mod(np.pi - np.asarray(az_south_rad, dtype=np.float64), 2.0 * np.pi)


def north_to_south_azimuth(az_north_rad):
    """North = 0, East = 90 -> TPOINT's South = 0, East = 90 (``A_S = pi - A_N``), [0, 2 pi).

    The inverse of :func:`south_to_north_azimuth`, for writing azimuths back out in
    TPOINT's convention.
    """
    return np.mod(np.pi - np.asarray(az_north_rad, dtype=np.float64), 2.0 * np.pi)


# ---------------------------------------------------------------- records


def _numbers(words, *, path, line: int, what: str) -> list[float]:
    """Words -> floats; InputError naming the line for text, NaN or infinity."""
    values = []
    for word in words:
        try:
            if not word.isascii():  # float() reads fullwidth and other scripts' digits
                raise ValueError(word)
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
        raise InputError(f"latitude {' '.join(words[:3])} is not a latitude (a TPOINT run "
                         "starts with a caption line, then the site record: is the caption "
                         "missing?)", path=path, line=line)  # fmt: skip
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


def _sexagesimal(words, *, hours: bool, path, line: int) -> float:
    """``h m s`` or ``d m s`` words (sign on the first) -> radians."""
    values = _numbers(words, path=path, line=line, what="observation")
    sign = -1.0 if words[0].startswith("-") else 1.0
    if not all(0 <= v < 60 for v in values[1:]):
        raise InputError(f"{' '.join(words)}: minutes and seconds must be in [0, 60)",
                         path=path, line=line)  # fmt: skip
    value = sign * (abs(values[0]) + sum(v / 60.0 ** (k + 1) for k, v in enumerate(values[1:])))
    return float(np.deg2rad(value * (15.0 if hours else 1.0)))


def _parse_equatorial(text: str, *, path, line: int):
    """``RA(h m s) Dec(d m s) RA'(h m s) Dec'(d m s) ST(h m) [extra...]`` -> (H, D, H', D'),
    the extra words and the sidereal time (hours)."""
    words = text.split()
    if len(words) < 14:
        raise InputError(
            "an equatorial observation needs 14 columns (RA h m s, Dec d m s, raw RA h m s,"
            f" raw Dec d m s, sidereal time h m); found {len(words)} (a run without ': ALTAZ'"
            " is equatorial, as in TPOINT)",
            path=path,
            line=line,
        )
    ra, dec, raw_ra, raw_dec = (
        _sexagesimal(words[k : k + 3], hours=k % 6 == 0, path=path, line=line) for k in (0, 3, 6, 9)
    )
    st = _sexagesimal(words[12:14], hours=True, path=path, line=line)
    for d in (dec, raw_dec):
        if abs(d) > np.pi / 2:
            raise InputError("declination outside [-90, 90] deg", path=path, line=line)
    wrap = lambda x: float(np.mod(x + np.pi, 2 * np.pi) - np.pi)  # noqa: E731
    values = [np.rad2deg(v) for v in (wrap(st - ra), dec, wrap(st - raw_ra), raw_dec)]
    return values, tuple(words[14:]), float(np.rad2deg(st) / 15.0)


def _equatorial(options) -> bool:
    return SUPPORTED_MOUNT not in options


def _mount(options) -> str:
    return "equat" if _equatorial(options) else "altaz"


def _check_options(options: list[str], *, path) -> None:
    for word in options:
        if word in UNSUPPORTED_MOUNTS:
            raise InputError(
                f"': {word}' runs are not supported: alt-az (': ALTAZ') and equatorial"
                " (': EQUAT') runs are read",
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
    sidereal: list = field(default_factory=list)
    unread: list = field(default_factory=list)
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
    elif masked and not _readable(body, state.options):
        state.unread.append((number, body))  # masked whatever it holds: never fitted
    elif _equatorial(state.options):
        values, extra, sidereal_hours = _parse_equatorial(body, path=path, line=number)
        state.sidereal.append(sidereal_hours)
        state.values.append(values)
        state.masked.append(masked)
        state.extra.append(extra)
        state.lines.append(number)
    else:
        values, extra = _parse_observation(body, path=path, line=number)
        state.values.append(values)
        state.masked.append(masked)
        state.extra.append(extra)
        state.lines.append(number)
    return True


def _readable(body: str, options) -> bool:
    """Whether a masked line's values are an observation (finite numbers, in range); an
    observatory writes ``nan`` (or ``00000000nan``) for a star it lost. A line without
    the columns of an observation is not judged here: the parser refuses it."""
    if len(body.split()) < (14 if _equatorial(options) else 4):
        return True
    try:
        if _equatorial(options):
            _parse_equatorial(body, path=None, line=0)
        else:
            _parse_observation(body, path=None, line=0)
    except InputError:
        return False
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
    mount = _mount(state.options)
    first = (lambda x: x) if _equatorial(state.options) else south_to_north_azimuth
    return PointingRun(
        obs_az=first(deg[:, 0]),
        obs_el=deg[:, 1],
        raw_az=first(deg[:, 2]),
        raw_el=deg[:, 3],
        mount=mount,
        rotator=_rotator(state, path),
        masked=np.array(state.masked, dtype=bool),
        extra=tuple(state.extra),
        caption=state.caption,
        options=tuple(state.options),
        site=state.site,
        source=str(path),
        lines=np.array(state.lines, dtype=np.int64),
        comments=tuple(state.comments),
        has_end=state.has_end,
        covariates=_covariates(state, len(state.values)),
        unread_masked=tuple(state.unread),
    )


def _covariates(state: _State, n: int) -> dict:
    """The drift terms' covariates: ``time`` from an EQUAT run's sidereal times, and the
    site record's temperature and pressure (one value per run) for every star."""
    found = {"time": hours_from_sidereal(state.sidereal)} if state.sidereal else {}
    for name, key in (("temperature", "temperature_C"), ("pressure", "pressure_mbar")):
        if key in state.site:
            found[name] = np.full(n, float(state.site[key]))
    return found


def _rotator(state: _State, path) -> np.ndarray | None:
    """The rotator column (first extra, degrees -> radians) of a ROTNL/ROTNR run."""
    if not any(o in ROTATOR_OPTIONS for o in state.options):
        return None
    angles = []
    for extra, line in zip(state.extra, state.lines, strict=True):
        if not extra:
            raise InputError("a ': ROTNL'/': ROTNR' run needs the rotator angle after the"
                             " four angles", path=path, line=line)  # fmt: skip
        angles.append(_numbers(extra[:1], path=path, line=line, what="rotator angle")[0])
    return np.deg2rad(np.array(angles, dtype=np.float64))


def read_tpoint(path: str | os.PathLike) -> PointingRun:
    """Read a TPOINT ALTAZ or EQUAT run (module docstring); one InputError with the line if not."""
    path = Path(path)
    text = read_user_text(path, "a TPOINT run", latin1_fallback=True)
    first = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
    if "," in first and first.startswith(("#", "turntable_")):
        raise InputError("this looks like a CSV grid; read it with load_input(path, "
                         "format='grid') (the command line's --format grid)",
                         path=path)  # fmt: skip
    state = _State()
    for number, raw in enumerate(text.splitlines(), start=1):
        if not _take_line(number, raw, state, path):
            break
    return _to_run(state, path)


def _blank_separated_numbers(line: str) -> bool:
    """``line`` is three or more numbers separated by blanks (no comma): a TPOINT record."""
    words = line.split()
    if "," in line or len(words) < 3:
        return False
    try:
        [float(w) for w in words if w.isascii()]
    except ValueError:
        return False
    return all(w.isascii() for w in words)


class TpointRun(InputFormat):
    """TPOINT's run format (module docstring): an option line (``: ALTAZ``) decides; its
    ``!`` comments and records (blank-separated numbers, ``END``) make it likely."""

    name = "tpoint"
    help = "TPOINT run (ALTAZ or EQUAT)"

    def sniff_line(self, line: str) -> int:
        if line.startswith(":") and line[1:].strip()[:1].isalpha():
            return SURE
        # TPOINT's records without its caption or option lines: blank-separated numbers
        # (an observation, the site) or END, never a comma; a stray "!" line alone does not
        # make a grid a run (a grid header after it decides)
        if line.startswith("!") or line.upper() == "END" or _blank_separated_numbers(line):
            return LIKELY
        return 0

    def read(self, path, setup="paper") -> PointingRun:
        return read_tpoint(path)
