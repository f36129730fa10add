"""Where a calibration can be trusted: the measured envelope and the instrument's field.

A calibration is determined only where it was measured. :func:`measured_envelope` is the
box of every command over the poses a problem used (degrees, each command ``[lo, hi]``;
saved in ``model.json`` under ``provenance["measured_envelope_deg"]``, key
:data:`ENVELOPE_KEY`). :func:`extrapolated` flags the poses outside that box widened by
:data:`MARGIN_DEG` on each side (an azimuth-like command also counts as inside when it is
inside modulo 360°): a corrected command differs from its nominal one by the errors
(arcminutes), so the solved commands of a target at the edge of the measured envelope
leave the box by that much without being extrapolations. With no
recorded envelope (models saved before it was recorded, TPOINT ``.mod`` files) the flag
is unknown (``None``).

:func:`in_field` is the instrument's field: an autocollimator reads the mirror only while
both readouts stay within ``MAX_READOUT_DEG`` (:mod:`isp_jax.data`, ±5°); a line of sight
(a telescope, a TPOINT model) is in its field above the horizon (elevation 0-90°).
"""

from __future__ import annotations

import numpy as np

from isp_jax.kinds import MOUNTS
from isp_jax.runtime.after_import import is_traced

__all__ = ["ENVELOPE_KEY", "MARGIN_DEG", "measured_envelope", "extrapolated", "in_field"]

ENVELOPE_KEY = "measured_envelope_deg"
#: how far outside the measured box a command may be and still count as inside (degrees)
MARGIN_DEG = 0.5


def _used_poses(data) -> np.ndarray | None:
    mask = np.asarray(data.get("mask", ()), dtype=np.float64)
    first = next(iter(data["commands"].values())) if "commands" in data else data.get("raw_az")
    n = np.size(first)
    if n == 0 or mask.size % n:
        return None
    return np.any(mask.reshape(-1, n) > 0, axis=0)


def measured_envelope(problem) -> dict[str, list[float]] | None:
    """Command name -> ``[lo, hi]`` degrees over the poses ``problem`` uses; None if unknown."""
    data = problem.data
    if "commands" in data:
        commands = dict(data["commands"])
    elif "raw_az" in data and "raw_el" in data:
        first, second = MOUNTS[problem.info.mount or "altaz"].commands
        commands = {first: data["raw_az"], second: data["raw_el"]}
    else:
        return None
    if is_traced(*commands.values(), data.get("mask")):
        return None  # a traced problem (a design's): no measured poses
    used = _used_poses(data)
    if used is None or not used.any():
        return None
    out = {}
    for name, value in commands.items():
        deg = np.degrees(np.reshape(np.asarray(value, dtype=np.float64), -1)[used])
        if name == ("ha" if "ha" in commands else "az") and "raw_az" in data:
            deg = np.mod(deg, 360.0)
        if deg.size == 0 or not np.all(np.isfinite(deg)):
            return None
        out[name] = [float(np.min(deg)), float(np.max(deg))]
    return out


def _inside(deg: np.ndarray, lo: float, hi: float) -> np.ndarray:
    inside = np.zeros(deg.shape, dtype=bool)
    for turn in (-360.0, 0.0, 360.0):
        shifted = deg + turn
        inside |= (shifted >= lo - MARGIN_DEG) & (shifted <= hi + MARGIN_DEG)
    return inside


def extrapolated(model, commands) -> np.ndarray | None:
    """True where a pose leaves the measured envelope of ``model`` (a calibration; its
    ``provenance[ENVELOPE_KEY]``, :func:`measured_envelope`).

    ``commands``: name -> radians (broadcast together). None when the model records no
    envelope. A NaN command counts as outside.
    """
    envelope = model.provenance.get(ENVELOPE_KEY)
    if not envelope:
        return None
    values = {k: np.asarray(v, dtype=np.float64) for k, v in commands.items()}
    shape = np.broadcast_shapes(*(v.shape for v in values.values()))
    outside = np.zeros(shape, dtype=bool)
    for name, (lo, hi) in envelope.items():
        if name in values:
            outside |= ~_inside(np.degrees(np.broadcast_to(values[name], shape)), lo, hi)
    return outside


def in_field(model, readout_az, readout_el) -> np.ndarray:
    """True where a readout (radians) of ``model`` (a calibration) lies in its instrument's
    field (module docstring)."""
    target = "line_of_sight" if model.setup is None else model.setup.target
    az, el = np.broadcast_arrays(np.asarray(readout_az, float), np.asarray(readout_el, float))
    if target == "mirror":
        from isp_jax.data import MAX_READOUT_DEG  # lazy: the grid format's, for a grid's model

        worst = np.maximum(np.abs(np.degrees(az)), np.abs(np.degrees(el)))
        return np.isfinite(worst) & (worst <= MAX_READOUT_DEG)
    el_deg = np.degrees(el)
    return np.isfinite(el_deg) & np.isfinite(az) & (el_deg >= 0.0) & (el_deg <= 90.0)
