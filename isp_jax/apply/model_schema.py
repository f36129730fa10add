"""The schema of ``model.json``: every field a reader uses, checked at the edge.

:func:`check_model_json` runs on the parsed JSON before any field is used
(:func:`isp_jax.apply.modelfile.fields_from_json` calls it once the format and
version are known), so a tampered or
hand-edited model is an :class:`~isp_jax.errors.InputError` of one line naming the
field (``model.json: 'provenance.measured_envelope_deg.az' must be ...``), never a
Python traceback in whichever command happens to read the field first. The rules:

============================  ===============================================================
field                         accepted
============================  ===============================================================
``format``, ``version``       ``"isp_jax.model"``, 1 (checked by the loader, which names them)
``kind``, ``mount``           strings (the loader checks their values)
``setup``                     an object or null (the loader reads it as a setup)
``latitude_deg``              a number from -90 to 90, or null
``commands``                  an array of names, or absent
``terms``                     an object of objects: ``value`` a finite number within
                              180 deg (an integer too large for a float too), ``unit`` a
                              string, ``free`` true/false, ``stderr`` 0 to 180 deg or null
``free``                      an array of names
``covariance``                null or ``{"names", "unit", "matrix"}``: entries within
                              (180 deg)^2 (the loader checks the rest of the matrix)
``posterior``                 null or ``{"names", "unit", "draws"}``; each free term's value
                              within ``DRAWS_SD`` standard deviations of its draws' median
                              (draws of another model give bands that miss the prediction)
``statistics``                an object or null; the entries readers use typed:
                              ``sigma_arcsec`` (a positive number, an object of them by
                              channel, or null), ``channels`` (names), counts (integers >= 0),
                              RMS and variances (numbers >= 0 or null), flags (true/false),
                              ``standard_terms_without_harmonics`` (an object of term
                              values within 180 deg, or absent)
``provenance``                an object or null; ``measured_envelope_deg`` an object of
                              ``[lo, hi]`` degree pairs (finite, lo <= hi) naming the setup's
                              envelope commands (the mount's for a model without a setup)
``sigma_arcsec``              a positive number or null (the noise contract)
``noise``                     absent or null (noise unknown), or the contract's object:
                              ``sigma_arcsec`` (equal to the top-level one), ``dof``,
                              ``statistic``, ``n_residuals``, ``population``
============================  ===============================================================

Entries not listed (a later version's) are not read, so they are not checked.
"""

from __future__ import annotations

import math

import numpy as np

from isp_jax.errors import InputError
from isp_jax.io.modfile import MAX_TERM_ARCSEC
from isp_jax.kinds import KINDS, MOUNTS

__all__ = ["check_model_json", "NOISE_STATISTICS", "DRAWS_SD"]

#: each free term's value must lie within this many draws' standard deviations of their median
DRAWS_SD = 5.0
#: the ``noise.statistic`` values of the noise contract
NOISE_STATISTICS = ("sky_rms", "popn_sd", "residual_rms", "given", "mod_T_record", "population")

_COUNTS = ("n_obs", "n_used", "dof", "n_samples", "n_draws_kept", "n_poses", "n_stars")
_NON_NEGATIVE = ("residual_variance", "sky_rms_arcsec", "popn_sd_arcsec", "rms_arcsec")
_FLAGS = ("converged", "unseen_night")


def _kind(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true/false"
    if isinstance(value, int | float):
        return "a number"
    return {dict: "an object", list: "an array", str: "a string"}.get(type(value), "a value")


class _Checker:
    def __init__(self, path):
        self.path = path

    def fail(self, field: str, message: str):
        raise InputError(f"model.json: {field!r} {message}", path=self.path)

    def number(self, field, value, *, low=None, high=None, above=False, null=False):
        """A finite number (``low <= x <= high``; ``low < x`` when ``above``) as a float."""
        if value is None and null:
            return None
        if not isinstance(value, int | float) or isinstance(value, bool):
            self.fail(field, f"must be a number{' or null' if null else ''}, not {_kind(value)}")
        try:
            x = float(value)
        except OverflowError:  # an integer of 400 digits
            self.fail(field, f"must be a finite number, not an integer of {len(str(value))} digits")
        if not math.isfinite(x):
            self.fail(field, f"must be a finite number, not {x!r}")
        if low is not None and (x <= low if above else x < low):
            self.fail(field, f"must be {'above' if above else 'at least'} {low:g}, not {x:g}")
        if high is not None and x > high:
            self.fail(field, f"must be at most {high:g}, not {x:g}")
        return x

    def count(self, field, value, *, null=True, low=0):
        if value is None and null:
            return
        if not isinstance(value, int) or isinstance(value, bool) or value < low:
            self.fail(field, f"must be an integer >= {low}{' or null' if null else ''}, "
                             f"not {value!r}"[:200])  # fmt: skip

    def obj(self, field, value, *, null=True) -> dict:
        if value is None and null:
            return {}
        if not isinstance(value, dict):
            self.fail(field, f"must be an object{' or null' if null else ''}, not {_kind(value)}")
        return value

    def names(self, field, value):
        if not isinstance(value, list) or not all(isinstance(n, str) and n for n in value):
            self.fail(field, f"must be an array of names, not {_kind(value)}")
        return value


def _terms(c: _Checker, obj: dict) -> None:
    terms = c.obj("terms", obj.get("terms"), null=False)
    for name, entry in terms.items():
        field = f"terms.{name}"
        if not isinstance(entry, dict) or "value" not in entry:
            c.fail(field, f"must be an object with a 'value' (arcsec), not {_kind(entry)}")
        value = entry["value"]
        if isinstance(value, float) and not math.isfinite(value):
            c.fail(f"{field}.value", f"= {value!r} arcsec is not a finite angle")
        value = c.number(f"{field}.value", value)
        if abs(value) > MAX_TERM_ARCSEC:
            c.fail(f"{field}.value", f"= {value:g} arcsec is not a finite angle within "
                                     f"+-{MAX_TERM_ARCSEC:g} arcsec (180 deg)")  # fmt: skip
        if "unit" in entry and not isinstance(entry["unit"], str):
            c.fail(f"{field}.unit", f"must be a string, not {_kind(entry['unit'])}")
        if "free" in entry and not isinstance(entry["free"], bool):
            c.fail(f"{field}.free", f"must be true/false, not {_kind(entry['free'])}")
        c.number(f"{field}.stderr", entry.get("stderr"), low=0.0, high=MAX_TERM_ARCSEC,
                 null=True)  # fmt: skip


def _covariance(c: _Checker, obj: dict) -> None:
    """Variances within an angle's (a 1e300 sigma overflows to inf in every statistic)."""
    block = obj.get("covariance")
    rows = block.get("matrix") if isinstance(block, dict) else None
    if not isinstance(rows, list):
        return  # the loader names what is wrong
    for i, row in enumerate(rows):
        for j, x in enumerate(row if isinstance(row, list) else ()):
            if isinstance(x, int | float) and not isinstance(x, bool):
                c.number(f"covariance.matrix[{i}][{j}]", x, low=-MAX_TERM_ARCSEC**2,
                         high=MAX_TERM_ARCSEC**2)  # fmt: skip


def _posterior(c: _Checker, obj: dict) -> None:
    """The draws must be of this model: each free term's value near its draws' median."""
    block, terms, free = obj.get("posterior"), obj.get("terms"), obj.get("free")
    if not isinstance(block, dict) or not isinstance(block.get("draws"), list):
        return  # the loader names what is wrong with the block itself
    try:
        draws = np.asarray(block["draws"], dtype=np.float64)
        values = np.asarray([terms[n]["value"] for n in free], dtype=np.float64)
    except (TypeError, ValueError, KeyError, OverflowError):
        return
    if draws.ndim != 2 or draws.shape[1] != values.size or not draws.size:
        return
    if not np.all(np.isfinite(draws)):
        return
    median, sd = np.median(draws, axis=0), draws.std(axis=0)
    off = np.abs(values - median) > DRAWS_SD * sd + 1e-6 * (1.0 + np.abs(values))
    if np.any(off):
        i = int(np.argmax(off))
        c.fail("posterior.draws", f"are not draws of this model: term {free[i]!r} = "
               f"{values[i]:g} arcsec, its draws' median {median[i]:g} (sd {sd[i]:.3g}); "
               "bands from them would not hold the prediction")  # fmt: skip


def _statistics(c: _Checker, obj: dict) -> None:
    stats = c.obj("statistics", obj.get("statistics"))
    if "sigma_arcsec" in stats:
        sigma = stats["sigma_arcsec"]
        if isinstance(sigma, dict):
            for channel, value in sigma.items():
                c.number(f"statistics.sigma_arcsec.{channel}", value, low=0.0, above=True)
        else:
            c.number("statistics.sigma_arcsec", sigma, low=0.0, above=True, null=True)
    if "channels" in stats:
        c.names("statistics.channels", stats["channels"])
    for key in _COUNTS:
        if key in stats:
            c.count(f"statistics.{key}", stats[key])
    for key in _NON_NEGATIVE:
        if key in stats:
            c.number(f"statistics.{key}", stats[key], low=0.0, null=True)
    for key in _FLAGS:
        if stats.get(key) is not None and not isinstance(stats[key], bool):
            c.fail(f"statistics.{key}", f"must be true/false, not {_kind(stats[key])}")
    # a sky model's standard terms without its harmonics (a refresh moves them with rho)
    without = c.obj("statistics.standard_terms_without_harmonics",
                    stats.get("standard_terms_without_harmonics"))  # fmt: skip
    for name, value in without.items():
        c.number(f"statistics.standard_terms_without_harmonics.{name}", value,
                 low=-MAX_TERM_ARCSEC, high=MAX_TERM_ARCSEC)  # fmt: skip


def _envelope_names(obj: dict) -> tuple[str, ...]:
    setup = obj.get("setup")
    if isinstance(setup, dict) and isinstance(setup.get("envelope"), list):
        return tuple(n for n in setup["envelope"] if isinstance(n, str))

    kind = KINDS.get(obj.get("kind"))
    if obj.get("setup") is not None or kind is None or kind.needs_setup:
        return ()  # a setup the loader refuses, or a kind that needs one (the loader says so)
    mount = obj.get("mount") or "altaz"
    return tuple(MOUNTS[mount].commands) if mount in MOUNTS else ()


def _provenance(c: _Checker, obj: dict) -> None:
    provenance = c.obj("provenance", obj.get("provenance"))
    if provenance.get("measured_envelope_deg") is None:
        return
    field = "provenance.measured_envelope_deg"
    envelope = c.obj(field, provenance["measured_envelope_deg"])
    for name, pair in envelope.items():
        if not isinstance(pair, list) or len(pair) != 2:
            c.fail(f"{field}.{name}", f"must be a [lo, hi] pair of degrees, not {_kind(pair)}"
                   + (f" of {len(pair)}" if isinstance(pair, list) else ""))  # fmt: skip
        lo, hi = (c.number(f"{field}.{name}", x, low=-720.0, high=720.0) for x in pair)
        if lo > hi:
            c.fail(f"{field}.{name}", f"must be [lo, hi] with lo <= hi, not [{lo:g}, {hi:g}]")
    missing = [n for n in _envelope_names(obj) if n not in envelope]
    if envelope and missing:
        c.fail(field, f"has no range of {', '.join(missing)} (the model's envelope commands)")


def _noise(c: _Checker, obj: dict) -> None:
    top = c.number("sigma_arcsec", obj.get("sigma_arcsec"), low=0.0, above=True, null=True)
    noise = c.obj("noise", obj.get("noise"))
    if not noise:
        return
    sigma = c.number("noise.sigma_arcsec", noise.get("sigma_arcsec"), low=0.0, above=True,
                     null=True)  # fmt: skip
    if top is not None and sigma is not None and not math.isclose(top, sigma, rel_tol=1e-9):
        c.fail("noise.sigma_arcsec", f"= {sigma:g} must equal the top-level sigma_arcsec "
                                     f"{top:g}")  # fmt: skip
    c.count("noise.dof", noise.get("dof"))
    c.count("noise.n_residuals", noise.get("n_residuals"))
    statistic = noise.get("statistic")
    if statistic is not None and statistic not in NOISE_STATISTICS:
        c.fail("noise.statistic", f"must be one of {', '.join(NOISE_STATISTICS)}, not "
                                  f"{statistic!r}"[:300])  # fmt: skip
    population = c.obj("noise.population", noise.get("population"))
    if population:
        c.number("noise.population.log_sigma_mean", population.get("log_sigma_mean"))
        c.number("noise.population.log_sigma_sd", population.get("log_sigma_sd"), low=0.0)
        c.count("noise.population.n_nights", population.get("n_nights"), null=False, low=1)


def check_model_json(obj, *, path="<model.json>") -> None:
    """InputError naming the first field of the parsed ``model.json`` ``obj`` (of the
    format and version the loader checked) that breaks the schema (module docstring);
    nothing for a conforming model."""
    if not isinstance(obj, dict):
        return  # not a model file at all: the loader says so
    c = _Checker(path)
    for key in ("kind", "mount"):
        if obj.get(key) is not None and not isinstance(obj[key], str):
            c.fail(key, f"must be a string, not {_kind(obj[key])}")
    c.obj("setup", obj.get("setup"))
    c.number("latitude_deg", obj.get("latitude_deg"), low=-90.0, high=90.0, null=True)
    if "commands" in obj:
        c.names("commands", obj["commands"])
    _terms(c, obj)
    c.names("free", obj.get("free"))
    for key in ("covariance", "posterior"):
        c.obj(key, obj.get(key))
    _covariance(c, obj)
    _posterior(c, obj)
    _statistics(c, obj)
    _provenance(c, obj)
    _noise(c, obj)
