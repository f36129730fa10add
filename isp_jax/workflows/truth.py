"""The true terms a fit is compared with (a simulated input): read, recorded, checked.

``isp-jax fit --truth TRUTH.json|auto`` and ``calibrate(truth=...)``: a JSON file of
arcsec by name (:func:`read_truth`), the ``truth_arcsec=`` an input's comment lines
record (:func:`recorded_truth`, written by ``isp-jax simulate``), or a mapping; each free
term's difference from it in standard errors (:func:`truth_differences`), fit.json's
``truth`` block.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

from isp_jax.data import example_truth_path
from isp_jax.errors import InputError
from isp_jax.kinds import get_kind
from isp_jax.models.tpoint.terms import lookup
from isp_jax.workflows._options import arg

__all__ = ["read_truth", "recorded_truth", "truth_differences", "truth_of", "truth_block"]


def read_truth(path) -> dict[str, float]:
    """Error-term values (arcsec) by name from a JSON file; InputError on a bad file.

    The file is ``{"name": arcsec, ...}`` or ``{"truth_arcsec": {...}}`` (what the
    example's truth files hold).
    """
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no such file", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the truth file: {exc}", path=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg})", path=path, line=exc.lineno) from None
    return _truth_values(obj, path)


def _truth_values(obj, path) -> dict[str, float]:
    if isinstance(obj, dict) and isinstance(obj.get("truth_arcsec"), dict):
        obj = obj["truth_arcsec"]
    if not isinstance(obj, dict):
        raise InputError("expected a JSON object of term name -> arcsec", path=path)
    for name, value in obj.items():
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not (number and math.isfinite(value)):
            raise InputError(f"{name}: expected a finite number (arcsec), not {value!r}", path=path)
    return {str(k): float(v) for k, v in obj.items()}


def recorded_truth(comments) -> dict[str, float] | None:
    """The ``truth_arcsec={...}`` an input's comment lines record, or None (the JSON object
    may be followed by words, as ``isp-jax simulate`` writes ``{} (ideal)``)."""
    for line in comments:
        _, sep, rest = line.partition("truth_arcsec=")
        if sep:
            try:
                value, _ = json.JSONDecoder().raw_decode(rest.strip())
                return _truth_values(value, "truth_arcsec comment")
            except json.JSONDecodeError as exc:
                raise InputError(
                    f"the truth_arcsec comment is not valid JSON ({exc.msg})"
                ) from None
    return None


def truth_of(truth, source, embedded: bool) -> tuple[dict | None, str | None]:
    """``(values, where from)`` of the ``truth`` argument (:func:`isp_jax.workflows.fit.run`)."""
    if truth is None and not embedded:
        return None, None
    if truth is None or (embedded and truth == "auto"):
        path = example_truth_path(source.source)
        return read_truth(path), str(path)
    if isinstance(truth, Mapping):
        return _truth_values(dict(truth), "truth"), "given"
    if str(truth) == "auto":
        found = recorded_truth(getattr(source, "comments", ()))
        if found is None:
            raise InputError(
                f"{arg('truth')} auto: the input's comments record no truth_arcsec= (only "
                "grids written by isp-jax simulate do); give a truth JSON file instead",
                path=getattr(source, "source", None),
            )
        return found, "the input's comment lines (truth_arcsec=)"
    return read_truth(truth), str(truth)


def truth_differences(result, truth: Mapping[str, float]) -> dict[str, float | None]:
    """``(value - truth) / stderr`` of each free term of the FitResult ``result`` (None
    without a standard error); a term the truth does not name is taken as 0 (as simulated)."""
    errors = [None] * len(result.names) if result.stderr is None else list(result.stderr)
    out = {}
    for name, value, err in zip(result.names, result.value, errors, strict=True):
        ok = err is not None and math.isfinite(err) and err > 0
        out[name] = float((value - truth.get(name, 0.0)) / err) if ok else None
    return out


def _check_truth_names(result, truth, truth_source) -> None:
    """InputError when the truth names a term the fitted model does not have (a typing
    error, another kind's term): it would be compared with nothing, silently. The model's
    terms are its free and held ones; a TPOINT model's are every TPOINT term of its mount
    (the truth of a simulated run may hold terms a selection left out)."""
    problem = result.problem
    known = set(result.names) | set(problem.fixed)
    unknown = [n for n in truth if n not in known]
    if unknown and get_kind(problem.model).tpoint_names:

        def tpoint_term(name):
            try:
                lookup(name, (problem.info.mount or "altaz"))
            except InputError:
                return False
            return True

        unknown = [n for n in unknown if not tpoint_term(n)]
    if unknown:
        where = f" ({truth_source})" if truth_source not in (None, "given") else ""
        raise InputError(f"{arg('truth')}{where} names terms the {problem.model} model does "
                         f"not have: {', '.join(unknown)}; its terms: "
                         f"{', '.join(sorted(known))}")  # fmt: skip


def truth_block(result, truth, truth_source, *, checked: bool = True) -> dict | None:
    """fit.json's ``truth``: the values, where they came from, each free term's difference;
    ``checked``: a truth naming terms the model lacks is refused (the user gave it)."""
    if truth is None:
        return None
    if checked:
        _check_truth_names(result, truth, truth_source)
    return {"source": truth_source, "truth_arcsec": truth,
            "difference_sigma": truth_differences(result, truth)}  # fmt: skip
