"""``model.json`` (the saved calibration) written and read; ``.mod`` files read as models.

Layout (strict JSON, angles of the setup in degrees, terms in arcsec)::

    {"format": "isp_jax.model", "version": 1,
     "kind": "kinematic" | "paper" | "tpoint",
     "setup": {...Setup.to_dict()...} | null,      # inline: readable without the data
     "mount": "altaz", "latitude_deg": 0.0,         # TPOINT models
     "commands": ["turntable_az", ...],              # what predict reads, chain order
     "terms": {"NAME": {"value": v, "unit": "arcsec", "free": true, "stderr": s}, ...},
                                                     # a drift rate's unit: "arcsec/hour"
     "free": ["NAME", ...],                          # covariance order
     "covariance": {"names": [...], "unit": "arcsec^2", "matrix": [[...]]} | null,
     "posterior": {"names": [...], "draws": [[...]], ...} | null,
     "statistics": {...}, "provenance": {...},
     "sigma_arcsec": s | null,                      # the noise per residual coordinate
     "noise": {...} | null}                          # isp_jax.apply.noise; null: unknown

:func:`read_model_fields` reads ``model.json`` or a TPOINT ``.mod`` file
(:func:`isp_jax.io.modfile.read_mod`): a ``.mod`` gives the terms with TPOINT's sigmas,
converted to standard errors (``x sqrt(n / (2n - m))``, :func:`standard_error_factor`),
and no correlations, so its bands are the diagonal-covariance ones and the model says so
(``statistics["correlations"] = "missing"`` and a ``covariance_note``); its ``T`` record
gives the noise (:func:`isp_jax.apply.noise.noise_of_mod`).
"""

from __future__ import annotations

import datetime
import json
import math
import os
from pathlib import Path

import numpy as np

from isp_jax._textfile import read_user_text
from isp_jax._version import __version__
from isp_jax.apply.calibration import MODEL_KINDS, Calibration
from isp_jax.apply.model_schema import check_model_json
from isp_jax.apply.noise import noise_of_mod, read_noise
from isp_jax.errors import InputError
from isp_jax.io.katpoint import is_katpoint_text, katpoint_to_tpoint, read_katpoint
from isp_jax.io.modfile import MAX_TERM_ARCSEC, read_mod
from isp_jax.kinds import MOUNTS, get_kind
from isp_jax.models.setups import setup_from_dict
from isp_jax.models.tpoint.drift import term_unit
from isp_jax.models.tpoint.terms import lookup, parse_terms
from isp_jax.outputs import atomic_write_json, strict_json

__all__ = ["FORMAT", "VERSION", "MAX_TERM_ARCSEC", "model_to_json", "fields_from_json",
           "fields_from_mod", "write_model", "read_model_fields", "check_covariance",
           "check_term_value", "check_term_names"]  # fmt: skip

FORMAT, VERSION = "isp_jax.model", 1


def model_to_json(model: Calibration) -> dict:
    """The ``model.json`` dict of ``model`` (module docstring)."""

    err = model.stderr
    terms = {
        n: {"value": float(v), "unit": term_unit(n), "free": True,
            "stderr": None if err is None else float(err[i])}
        for i, (n, v) in enumerate(zip(model.names, model.values, strict=True))
    }  # fmt: skip
    terms |= {
        n: {"value": v, "unit": term_unit(n), "free": False, "stderr": None}
        for n, v in model.fixed.items()
    }
    cov = model.covariance
    posterior = None
    if model.draws is not None:
        posterior = {"names": list(model.names), "unit": "arcsec", "draws": model.draws.tolist()}
    provenance = {
        "isp_jax_version": __version__,
        "written": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    } | dict(model.provenance)
    return strict_json({
        "format": FORMAT, "version": VERSION, "kind": model.kind,
        "setup": None if model.setup is None else model.setup.to_dict(),
        "mount": model.mount, "latitude_deg": math.degrees(model.latitude_rad),
        "commands": list(model.commands), "terms": terms, "free": list(model.names),
        "covariance": None if cov is None else
        {"names": list(model.names), "unit": "arcsec^2", "matrix": cov.tolist()},
        "posterior": posterior, "statistics": dict(model.statistics), "provenance": provenance,
        "sigma_arcsec": None if model.noise is None else model.noise["sigma_arcsec"],
        "noise": model.noise,
    })  # fmt: skip


#: relative tolerance of the covariance's symmetry and of its smallest eigenvalue
COVARIANCE_RTOL = 1e-8


def _fail(path, message: str):
    raise InputError(f"model.json: {message}", path=path)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _get(obj, key, path, kind=None):
    if key not in obj:
        _fail(path, f"no {key!r} entry")
    value = obj[key]
    if kind is not None and not isinstance(value, kind):
        _fail(path, f"{key!r} must be a JSON {_JSON_TYPES[kind]}, not {_json_type(value)}")
    return value


_JSON_TYPES = {dict: "object", list: "array", str: "string"}


def _json_type(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true/false"
    if _is_number(value):
        return "a number"
    return {dict: "an object", list: "an array", str: "a string"}.get(type(value), "a value")


def check_term_value(name: str, value, path=None, *, what: str = "model.json") -> float:
    """A term's value (arcsec) as a float; InputError unless a finite number within
    :data:`MAX_TERM_ARCSEC` (a NaN or 1e300 term would give no prediction or a meaningless
    one)."""
    if not _is_number(value):
        raise InputError(f"{what}: term {name!r}: 'value' must be a number (arcsec), "
                         f"not {_json_type(value)}", path=path)  # fmt: skip
    value = float(value)
    if not math.isfinite(value) or abs(value) > MAX_TERM_ARCSEC:
        raise InputError(f"{what}: term {name!r} = {value!r} arcsec is not a finite angle "
                         f"within +-{MAX_TERM_ARCSEC:g} arcsec (180 deg)", path=path)  # fmt: skip
    return value


def _numbers(rows, shape_cols: int, path, what: str) -> np.ndarray:
    """A JSON array of arrays of ``shape_cols`` finite numbers -> ``(k, shape_cols)``."""
    if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
        _fail(path, f"the {what} must be an array of rows (arrays of numbers)")
    for i, row in enumerate(rows):
        if len(row) != shape_cols:
            _fail(path, f"the {what}: row {i + 1} has {len(row)} numbers, expected {shape_cols}")
        bad = next((x for x in row if not _is_number(x)), _OK)
        if bad is not _OK:
            _fail(path, f"the {what}: row {i + 1} holds {_json_type(bad)}, not only numbers")
    array = np.asarray(rows, dtype=np.float64).reshape(len(rows), shape_cols)
    if not np.all(np.isfinite(array)):
        _fail(path, f"the {what} holds non-finite numbers")
    return array


_OK = object()


def check_covariance(cov: np.ndarray, names, path=None, *, what: str = "model.json") -> None:
    """InputError unless ``cov`` is a symmetric positive semi-definite matrix of the
    ``names`` (finite, non-negative variances), within :data:`COVARIANCE_RTOL`."""
    n = len(names)
    if cov.shape != (n, n):
        raise InputError(f"{what}: the covariance has shape {cov.shape}, expected ({n}, {n})",
                         path=path)  # fmt: skip
    if not np.all(np.isfinite(cov)):
        raise InputError(f"{what}: the covariance holds non-finite numbers", path=path)
    diag = np.diag(cov)
    if np.any(diag < 0):
        i = int(np.argmin(diag))
        raise InputError(f"{what}: the covariance has a negative variance {diag[i]:g} "
                         f"(term {names[i]!r}): it is not a covariance", path=path)  # fmt: skip
    scale = float(np.max(np.abs(cov))) if cov.size else 0.0
    if np.max(np.abs(cov - cov.T), initial=0.0) > COVARIANCE_RTOL * scale:
        raise InputError(f"{what}: the covariance is not symmetric: it is not a covariance",
                         path=path)  # fmt: skip
    if n and float(np.min(np.linalg.eigvalsh(cov))) < -COVARIANCE_RTOL * scale * n:
        raise InputError(f"{what}: the covariance is not positive semi-definite (a negative "
                         "eigenvalue): it is not a covariance", path=path)  # fmt: skip


def _matrix(block, names, path, what):
    if block is None:
        return None
    if not isinstance(block, dict):
        _fail(path, f"the {what} must be an object or null, not {_json_type(block)}")
    key = "matrix" if what == "covariance" else "draws"
    listed = block.get("names")
    if not isinstance(listed, list) or listed != list(names) or key not in block:
        _fail(path, f"the {what} must list the free terms in order ('names') and give {key!r}")
    array = _numbers(block[key], len(names), path, what)
    if what == "covariance":
        check_covariance(array, list(names), path)
    elif array.shape[0] < 1:
        _fail(path, "the posterior has no draws")
    return array


def _terms(obj, path) -> tuple[list[str], dict, dict[str, float]]:
    terms = _get(obj, "terms", path, dict)
    free = _get(obj, "free", path, list)
    if not all(isinstance(n, str) and n for n in free):
        _fail(path, "'free' must be an array of term names")
    if len(set(free)) != len(free):
        _fail(path, "a term is listed twice in 'free'")
    missing = [n for n in free if n not in terms]
    if missing:
        _fail(path, f"free terms {missing} have no entry in 'terms'")
    values = {}
    for name, entry in terms.items():
        if not isinstance(entry, dict) or "value" not in entry:
            _fail(path, f"term {name!r} must be an object with a 'value' (arcsec)")
        values[name] = check_term_value(name, entry["value"], path)
    return free, terms, values


def _latitude(obj, path, mount: str) -> float:
    latitude = obj.get("latitude_deg")
    if latitude is None:
        if MOUNTS[mount].equatorial:
            _fail(path, "an equatorial model needs 'latitude_deg' (the site latitude)")
        return 0.0
    if not _is_number(latitude) or not -90.0 <= float(latitude) <= 90.0:
        _fail(path, f"'latitude_deg' must be a number from -90 to 90, not {latitude!r}")
    return math.radians(float(latitude))


def check_term_names(kind: str, setup, mount: str, names, path=None) -> None:
    """InputError naming the terms that ``kind`` (with ``setup``, ``mount``) does not know
    (:meth:`isp_jax.kinds.base.ModelKind.unknown_terms`): TPOINT terms for a TPOINT model;
    the setup's chain terms (and TPOINT terms added to a chain, as pointing runs use them)
    for a kinematic one; the paper model's terms."""

    unknown, valid = get_kind(kind).unknown_terms(list(names), setup, mount)
    if unknown:
        where = f" of the {setup.name!r} setup" if setup is not None else ""
        raise InputError(f"model.json: unknown {kind} error terms {unknown}{where}; valid: "
                         f"{', '.join(valid)}", path=path)  # fmt: skip


def _optional_object(obj, key, path) -> dict:
    value = obj.get(key)
    if value is not None and not isinstance(value, dict):
        _fail(path, f"{key!r} must be an object or null, not {_json_type(value)}")
    return dict(value or {})


def fields_from_json(obj: dict, *, path="<model.json>") -> dict:
    """The fields of a :class:`Calibration` of a ``model.json`` dict; InputError naming what
    is malformed (types, shapes, finite values, a symmetric positive semi-definite
    covariance, the latitude, the term names of the model kind)."""

    if not isinstance(obj, dict):
        raise InputError(f"the file holds {_json_type(obj)}, not a JSON object: not an "
                         f"isp_jax model file (format {FORMAT!r} expected)", path=path)  # fmt: skip
    if obj.get("format") != FORMAT:
        raise InputError(f"not an isp_jax model file (format {FORMAT!r} expected)", path=path)
    version = obj.get("version")
    if not (isinstance(version, int) and not isinstance(version, bool) and version == VERSION):
        _fail(path, f"version {version!r} is not {VERSION}")
    check_model_json(obj, path=path)  # every field's type and range, named (model_schema)
    kind = _get(obj, "kind", path, str)
    if kind not in MODEL_KINDS:
        _fail(path, f"'kind' {kind!r} is not one of {list(MODEL_KINDS)}")
    mount = obj.get("mount") or "altaz"
    if not isinstance(mount, str) or mount not in MOUNTS:
        _fail(path, f"'mount' must be one of {list(MOUNTS)}, not {mount!r}")
    free, _, values = _terms(obj, path)
    setup = obj.get("setup")
    if setup is not None and not isinstance(setup, dict):
        _fail(path, f"'setup' must be an object or null, not {_json_type(setup)}")
    if setup is None and get_kind(kind).needs_setup:
        _fail(path, f"a {kind} model needs its 'setup'")
    setup = None if setup is None else setup_from_dict(setup, source=str(path))
    check_term_names(kind, setup, mount, list(values), path)
    return dict(
        kind=kind,
        setup=setup,
        names=tuple(free),
        values=np.asarray([values[n] for n in free], dtype=np.float64),
        fixed={n: v for n, v in values.items() if n not in free},
        covariance=_matrix(obj.get("covariance"), free, path, "covariance"),
        draws=_matrix(obj.get("posterior"), free, path, "posterior draws"),
        mount=mount,
        latitude_rad=_latitude(obj, path, mount),
        statistics=_optional_object(obj, "statistics", path),
        provenance=_optional_object(obj, "provenance", path),
        noise=read_noise(obj.get("noise"), path),
    )


def write_model(path: str | os.PathLike, model: Calibration) -> Path:
    """Write ``model.json`` atomically; returns the path."""
    path = Path(path)
    atomic_write_json(path, model_to_json(model))
    return path


def _mount_of(names, path=None) -> str:
    """``altaz`` or ``equat``: the mount whose terms the names are; InputError otherwise.

    A file with a name of neither (a typing error, a term not implemented) is judged by
    the names that do belong to one mount only (IA, AN, ... or IH, MA, ...), alt-az on a
    tie, and the error lists that mount's terms.
    """

    def known(mount):
        found = set()
        for name in names:
            try:
                lookup(name, mount)
                found.add(name)
            except InputError:
                pass
        return found

    altaz, equat = known("altaz"), known("equat")
    if len(altaz) == len(names):
        return "altaz"
    if len(equat) == len(names):
        return "equat"
    mount = "equat" if len(equat - altaz) > len(altaz - equat) else "altaz"
    try:
        parse_terms(names, mount)
    except InputError as exc:
        raise InputError(f"an {mount} model ({exc})", path=path) from None
    return mount


def fields_from_mod(path, *, latitude_deg: float | None = None) -> dict:
    """A TPOINT model's fields from a ``.mod`` file: free terms, sigmas (no correlations), fixed.

    The mount is ``altaz`` when every term is an alt-az term, ``equat`` when every term
    is an equatorial one; otherwise InputError naming the unknown terms and listing the
    terms of the mount the others point to (:func:`_mount_of`). An equatorial model needs
    ``latitude_deg`` (TF, TX and DAF depend on it): InputError without it, never a silent 0.
    """

    mod = read_mod(path)
    mount = _mount_of(mod.names, path)
    if latitude_deg is None and MOUNTS[mount].equatorial:
        raise InputError(
            "an equatorial TPOINT model needs the site latitude: give latitude_deg "
            "(the command line's --latitude-deg)",
            path=path,
        )
    latitude = 0.0 if latitude_deg is None else latitude_deg
    if not _is_number(latitude) or not -90.0 <= float(latitude) <= 90.0:
        raise InputError(f"latitude_deg must be a number from -90 to 90, got {latitude!r}")
    free = [i for i, f in enumerate(mod.fixed) if not f]
    names = tuple(mod.names[i] for i in free)
    factor = standard_error_factor(mod.n_obs, len(free))
    sigmas = np.array([mod.sigmas[i] for i in free]) * (1.0 if factor is None else factor)
    cov = np.diag(sigmas**2) if np.all(np.isfinite(sigmas)) and np.all(sigmas > 0) else None
    note = MOD_NOTE if cov is None or factor is not None else MOD_NOTE_UNSCALED
    return dict(
        kind="tpoint", setup=None, names=names, values=np.array([mod.values[i] for i in free]),
        fixed={n: v for n, v, f in zip(mod.names, mod.values, mod.fixed, strict=True) if f},
        covariance=cov, mount=mount, latitude_rad=math.radians(latitude),
        statistics={"n_obs": mod.n_obs, "sky_rms_arcsec": mod.rms_arcsec,
                    "popn_sd_arcsec": mod.popn_sd_arcsec, "correlations": "missing",
                    "covariance_note": note},
        provenance={"source": str(path), "from": "TPOINT .mod file", "caption": mod.caption},
        noise=noise_of_mod(mod.n_obs, mod.rms_arcsec, len(free)),
    )  # fmt: skip


#: what a model read from a ``.mod`` file says of its covariance (shown by predict and apply)
MOD_NOTE = ("TPOINT .mod: the sigmas are converted to standard errors (x sqrt(n / (2n - m))); "
            "the file gives no correlations, so the covariance is diagonal and bands ignore "
            "the terms' correlations")  # fmt: skip
MOD_NOTE_UNSCALED = ("TPOINT .mod without a star count (T record): the sigmas are used as "
                     "written (TPOINT's are larger than standard errors by sqrt((2n - m) / n)); "
                     "the file gives no correlations, so the covariance is diagonal")  # fmt: skip


def standard_error_factor(n_stars: int, n_free: int) -> float | None:
    """The factor from a TPOINT sigma to a standard error, ``sqrt(n / (2n - m))`` (the
    inverse of :func:`isp_jax.io.modfile.tpoint_sigmas`); None without a star count."""
    dof = 2 * int(n_stars) - int(n_free)
    return math.sqrt(n_stars / dof) if n_stars > 0 and dof > 0 else None


def fields_from_katpoint(path) -> dict:
    """A TPOINT alt-az model's fields from katpoint's ``PointingModel`` file (config file or
    description line; :mod:`isp_jax.io.katpoint`): the nonzero parameters as TPOINT terms,
    no covariance (katpoint's files carry none). InputError for a parameter without one."""

    params, header = read_katpoint(path)
    try:
        names, values = katpoint_to_tpoint(params)
    except InputError as exc:
        raise InputError(str(exc), path=path) from None
    if not names:
        raise InputError("every katpoint parameter is zero: no model", path=path)
    return dict(
        kind="tpoint", setup=None, names=names, values=np.array(values), fixed={},
        covariance=None, mount="altaz", latitude_rad=0.0, statistics={},
        provenance={"source": str(path), "from": "katpoint PointingModel", "header": header},
    )  # fmt: skip


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
    except (ValueError, RecursionError):
        return False
    return True


def read_model_fields(path: str | os.PathLike, *, latitude_deg: float | None = None) -> dict:
    """The fields of a saved calibration: ``model.json`` (JSON content), a ``.mod`` file or
    katpoint's ``PointingModel`` (a ``[params]`` section, or a ``.katpoint`` file).

    ``latitude_deg`` is used by equatorial ``.mod`` files only (``model.json`` stores it);
    they need it.
    """

    path = Path(path)
    text = read_user_text(path, "a model (model.json or TPOINT .mod)", latin1_fallback=True)

    if path.suffix.lower() == ".katpoint" or is_katpoint_text(text):
        return fields_from_katpoint(path)
    if text.lstrip()[:1] in ("{", "[") or (path.suffix.lower() == ".json" and _is_json(text)):
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
        except RecursionError:
            raise InputError("not a model file: JSON nested too deeply", path=path) from None
        return fields_from_json(obj, path=path)
    return fields_from_mod(path, latitude_deg=latitude_deg)
