"""The steps of the fit workflow (:mod:`isp_jax.workflows.fit`), each a library call:
the input loaded, the arguments checked, a pointing run's plan (mask, ``terms="auto"``),
the problem's options, a carried model's refresh, the fit with ``reject`` and refit."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from isp_jax._arguments import bound_of, check_number, check_path
from isp_jax.build import build_problem
from isp_jax.data import example_grid_path, load_input
from isp_jax.errors import InputError
from isp_jax.fitting.single import fit
from isp_jax.io.source import is_source
from isp_jax.kinds import default_kind, fits, get_kind, kinds_for
from isp_jax.models.setups import SETUPS
from isp_jax.selection.auto import annotate, method_word, plan
from isp_jax.selection.auto import reject as reject_stars
from isp_jax.workflows._options import arg

__all__ = [
    "REFIT_PRIORS",
    "check_numbers",
    "recorded_setup",
    "load_source",
    "input_kind",
    "model_of",
    "plan_of",
    "with_held",
    "problem_options",
    "refit_prior_of",
    "refresh_of",
    "fit_source",
]


def _bounded(dest: str, value):
    """``value`` of ``dest`` checked for its type and against the one table of bounds
    (:data:`isp_jax._arguments.BOUNDS`, as the command line checks it); None passes."""
    b = bound_of(dest, "fit")
    return check_number(arg(dest), value, low=b.low, high=b.high, above=b.above,
                        integer=b.integer, null=True)  # fmt: skip


def check_numbers(*, max_steps, require_arcsec, harmonic_order=8, sigma_arcsec=None,
                  mask=None, source=None, reject=None) -> None:  # fmt: skip
    """Each argument's type and range (the command line's bounds), named."""
    for dest, value in (("reject", reject), ("max_steps", max_steps),
                        ("require_arcsec", require_arcsec)):  # fmt: skip
        _bounded(dest, value)
    if harmonic_order is None:
        raise InputError(f"{arg('harmonic_order')} must be an integer, got None")
    _bounded("harmonic_order", harmonic_order)
    sigmas = sigma_arcsec.values() if isinstance(sigma_arcsec, Mapping) else [sigma_arcsec]
    for sigma in sigmas:
        _bounded("sigma_arcsec", sigma)
    if mask is not None and not isinstance(mask, str):
        if not isinstance(mask, Sequence) or not mask:
            raise InputError(f"{arg('mask')} must be file line numbers, got {mask!r}"[:300])
        for line in mask:
            check_number(arg("mask") + " line", line, low=1, integer=True)
    if source is not None and not is_source(source):
        check_path("source", source)


def load_source(source, format, setup):
    """The Grid or PointingRun of ``source`` (module docstring, step 1)."""
    if is_source(source):
        return source
    path = example_grid_path() if source is None else Path(source)
    try:
        return load_input(path, format, setup=setup)
    except InputError as exc:
        hint = _setup_hint(path, setup)
        if hint is None:
            raise
        raise InputError(f"{exc}; {hint}") from None


def _setup_hint(path, setup) -> str | None:
    """A hint to pass ``--setup NAME`` when the file's comments record another setup."""
    recorded = recorded_setup(path)
    given = getattr(setup, "name", None) or Path(str(setup)).stem
    if recorded is None or recorded == given:
        return None
    said = f"the file's comments record setup={recorded}: pass "
    if recorded in SETUPS:
        return said + f"--setup {recorded} (setup={recorded!r} in Python)"
    return said + f"--setup FILE.toml, the setup file that defines {recorded!r} (setup= in Python)"


def _comment_lines(path) -> list[str]:
    """The ``#`` comment lines of a text file (without the ``#``); empty if unreadable."""
    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return []
    return [line.strip()[1:].strip() for line in text.splitlines() if line.strip().startswith("#")]


def recorded_setup(path) -> str | None:
    """The ``setup=NAME`` a grid's comments record (``isp-jax simulate`` writes it), or None."""
    for line in _comment_lines(path):
        found = re.search(r"\bsetup=([^\s,;]+)", line)
        if found:
            return found.group(1)
    return None


def input_kind(source) -> str:
    return source.source_kind


def model_of(model, kind: str, terms) -> str:
    """The model to fit: given, else the default of the input's kind; InputError if unfit."""
    chosen = model or default_kind(kind).name
    if not fits(chosen, kind):
        what = "a TPOINT run (RUN.dat), not a grid CSV" if kind == "grid" else "a grid CSV"
        raise InputError(f"{arg('model')} {chosen} needs {what}; for this input use one of "
                         f"{', '.join(kinds_for(kind))}")  # fmt: skip
    if terms is not None and kind == "grid":
        raise InputError(f"{arg('terms')} selects TPOINT terms; for a grid use {arg('free')}")
    return chosen


def _tpoint_names(model: str) -> bool:
    """Whether ``model``'s terms are TPOINT terms (``terms=``, ``terms="auto"``)."""
    return get_kind(model).tpoint_names


def _terms_text(terms) -> str | None:
    if terms is None or isinstance(terms, str):
        return terms
    return ",".join(terms)


def plan_of(source, kind, model, terms, mask, reject, score, order, products):
    """A pointing run's plan (``mask``, ``terms="auto"``); None for a grid."""
    if kind == "grid":
        if reject is not None or mask:
            raise InputError(f"{arg('reject')} and {arg('mask')} are for TPOINT runs")
        return None
    text = _terms_text(terms)
    auto = method_word(text) is not None
    if auto and not _tpoint_names(model):
        raise InputError(f"{arg('terms')} {method_word(text)} chooses TPOINT terms: use it with"
                         " model tpoint")  # fmt: skip
    if text is not None and not _tpoint_names(model):
        raise InputError(
            f"{arg('terms')} names TPOINT terms, which the {model} model does not have: "
            f"use model tpoint, or {arg('free')} for {model} terms"
        )
    if mask is not None and not isinstance(mask, str):
        mask = ",".join(str(int(line)) for line in mask)
    return plan(source, text, mask=mask, score=score, order=order, products=products)


def with_held(fixed, plan):
    """The user's held terms and a plan's (a smooth model's harmonics at their means)."""
    held = getattr(plan, "fixed", None)
    if not held:
        return fixed
    return {**held, **(dict(fixed) if fixed else {})}


def _names(value, name: str) -> list[str] | None:
    """Term names from a list or one comma-separated string; InputError on an empty name."""
    if value is None:
        return None
    names = [w.strip() for w in value.split(",")] if isinstance(value, str) else list(value)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise InputError(f"{arg(name)}: expected comma-separated term names, got {value!r}")
    return names


def problem_options(kind, model, setup, free, fixed, sigma_arcsec, terms) -> dict:
    """The ``build_problem`` keywords (the planned ``terms`` of a TPOINT model first)."""
    chosen = _names(terms, "terms") if _tpoint_names(model) and terms else None
    options = {
        "model": model,
        "setup": setup if kind == "grid" else None,  # a run is read through its own mount
        "free": chosen or _names(free, "free"),
        "fixed": None if fixed is None else dict(fixed),
    }
    if sigma_arcsec is not None:
        options["sigma_arcsec"] = sigma_arcsec
    return options


#: ``refit_prior`` (``--refit-prior``): the refresh's shrinkage toward the carried model
REFIT_PRIORS = ("auto", "model", "integrated", "drift", "none")


def refit_prior_of(refit_prior, prior_from_model) -> bool | str | None:
    """True (the prior refresh), ``"integrated"`` or ``"drift"`` (its prior scaled by the
    night's drift, averaged over its posterior or at its maximum likelihood,
    :mod:`isp_jax.pointing.prior_scale`), False (held) or None (auto: the integrated prior
    when the model has a covariance); InputError for an unknown choice or a contradiction."""
    choice = "auto" if refit_prior is None else str(refit_prior)
    if choice not in REFIT_PRIORS:
        raise InputError(f"{arg('refit_prior')} must be one of {', '.join(REFIT_PRIORS)}, "
                         f"not {choice!r}")  # fmt: skip
    if prior_from_model and choice == "none":
        raise InputError(f"{arg('prior_from_model')} and {arg('refit_prior')} none contradict")
    if choice in ("drift", "integrated"):
        return choice
    if prior_from_model or choice == "model":
        return True
    return None if choice == "auto" else False


#: ``refit_harmonics`` (``--refit-harmonics``): a carried sky model's harmonics, their
#: scale refitted on the night (:mod:`isp_jax.selection.persistence`) or held as they are
REFIT_HARMONICS = ("scale", "hold")


def refresh_of(source, kind, model, from_model, refit, prior, terms, free, fixed, sigma_arcsec,
               refit_harmonics=None):  # fmt: skip
    """``from_model``'s refresh: a function of the run giving its Problem; None without it."""
    if refit_harmonics is not None and refit_harmonics not in REFIT_HARMONICS:
        raise InputError(f"{arg('refit_harmonics')} must be one of {', '.join(REFIT_HARMONICS)},"
                         f" not {refit_harmonics!r}")  # fmt: skip
    if from_model is None:
        if refit is not None or prior is not None or refit_harmonics is not None:
            raise InputError(f"{arg('refit')}, {arg('prior_from_model')}, {arg('refit_prior')} "
                             f"and {arg('refit_harmonics')} need {arg('from_model')}")  # fmt: skip
        return None
    if kind == "grid":
        raise InputError(f"{arg('from_model')} refreshes a TPOINT model on a pointing run "
                         "(RUN.dat), not on a grid")  # fmt: skip
    if terms is not None or free is not None or not _tpoint_names(model):
        raise InputError(f"{arg('from_model')} takes its terms from the model: name the "
                         f"refitted ones with {arg('refit')}, not terms or free")  # fmt: skip
    # a refresh's modules (and what they import) are loaded by a refresh only
    from isp_jax.apply import load_model
    from isp_jax.pointing.refresh import refresh_from_model
    from isp_jax.selection.persistence import harmonic_persistence

    if isinstance(from_model, str | os.PathLike):
        from_model = load_model(from_model, latitude_deg=source.site.get("latitude_deg"))
    names = _names(refit, "refit")
    sigma = 1.0 if sigma_arcsec is None else sigma_arcsec

    persist = harmonic_persistence if (refit_harmonics or "scale") == "scale" else None

    def build(run):
        return refresh_from_model(run, from_model, names, prior=prior, fixed=fixed,
                                  sigma_arcsec=sigma, persist=persist)  # fmt: skip

    return build


def fit_source(source, options, fit_options, plan, reject, refresh=None, replan=None):
    """Build and fit; with ``reject`` mask the outliers, rebuild and refit; annotate.

    A method's plan (``terms="auto"``, ``"smooth"``, ``"fdr"``) is redone on the stars kept
    after ``reject`` (``replan``), so its out-of-sample scores and the standard terms' are
    on the stars fitted.
    """

    def build_problem_of(source):
        return build_problem(source, **options) if refresh is None else refresh(source)

    problem = build_problem_of(source)
    result = fit(problem, **fit_options)
    rejected = None
    if plan is None:
        return result, source, rejected
    if reject is not None:
        source, rejected = reject_stars(source, problem, result.value, reject)
        if plan.method is not None and replan is not None:
            plan, options = replan(source)
            source = plan.run
        result = fit(build_problem_of(source), **fit_options)
    result = replace(result, problem=annotate(result.problem, plan, rejected, reject))
    return result, source, rejected
