"""The calibration workflow of ``isp-jax fit`` as one library call: :func:`calibrate`.

The steps, in order (each a library function; the command line only parses and prints):

1. the input: a grid CSV, a TPOINT run or an MMT log (:func:`isp_jax.data.load_input`),
   a :class:`~isp_jax.data.Grid` or ``PointingRun`` already in memory, or none (the
   embedded SIMULATED example grid);
2. a pointing run's plan: the ``mask`` lines masked, ``terms="auto[:BASE]"`` resolved by
   stepwise selection (:func:`isp_jax.selection.auto.plan`);
3. the problem (:func:`isp_jax.build.build_problem`) and its least-squares fit
   (:func:`isp_jax.fitting.single.fit`);
4. ``reject=K`` (pointing runs): the stars beyond ``K`` popn SDs masked, the problem
   rebuilt and refitted;
5. the selection and the rejected stars recorded in the problem (the report lists them);
6. the plausibility verdict (:attr:`isp_jax.fitting.FitResult.verdict`) and, when a
   truth is known (``truth=``), each free term's difference from it in standard errors;
7. with ``out=DIR``: the result folder (``fit.json``, ``report.md``/``.html``, the
   figures, ``model.json``), written whole or not at all
   (:func:`isp_jax.report.write_fit_outputs`).

JAX's persistent compilation cache is turned on first (``compile_cache=True``; the folder
``$ISP_JAX_CACHE_DIR``, ``off`` disables it), as the command line does.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from isp_jax.errors import InputError
from isp_jax.io.source import is_source
from isp_jax.outputs import strict_json

__all__ = [
    "calibrate",
    "CalibrationResult",
    "read_truth",
    "recorded_truth",
    "recorded_setup",
    "truth_differences",
]


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` found, and where it wrote it.

    Attributes:
        fit: the final :class:`~isp_jax.fitting.FitResult` (after rejection and refit;
            its problem carries the selection and the rejected stars in ``info``).
        source: the input as fitted (a ``Grid``, or a ``PointingRun`` with the masked
            and rejected stars marked).
        selection: the ``terms="auto"`` selection (``selection.selection.Selection``) or None.
        rejected: the stars ``reject=K`` masked before the refit, or None.
        truth: the true terms (arcsec by name) the fit is compared with, or None.
        truth_source: where the truth came from (a file, the input's comments, given).
        embedded_example: the input is the embedded simulated example grid.
        out: the result folder, or None when nothing was written.
        fit_json: ``fit.json`` as written to ``out``. Without ``out``: the fit, the sky
            statistics of a run, the selection, the rejected stars, the input and the
            truth; the entries the result folder adds (``loo_rms_arcsec``,
            ``outlier_candidates``, ``envelope``, the file names) come with ``out``.
    """

    fit: object
    source: object
    selection: object | None
    rejected: list | None
    truth: dict | None
    truth_source: str | None
    embedded_example: bool
    out: Path | None
    fit_json: dict

    @property
    def verdict(self):
        """The plausibility verdict of the fit (:mod:`isp_jax.fitting.verdict`)."""
        return self.fit.verdict

    @property
    def trusted(self) -> bool:
        """The fit converged and its verdict is trusted (the CLI exits 0 exactly then)."""
        return bool(self.fit.converged and self.fit.verdict.trusted)

    @property
    def report(self) -> Path | None:
        """``out/report.md``, or None when nothing was written."""
        return None if self.out is None else self.out / "report.md"

    def files(self) -> list[Path]:
        """The files written to ``out`` (sorted; empty when nothing was written)."""
        if self.out is None:
            return []
        return sorted(p for p in self.out.iterdir() if p.is_file())


def calibrate(
    source=None,
    *,
    format: str | None = None,
    model: str | None = None,
    setup="paper",
    free: Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    terms: str | Sequence[str] | None = None,
    score: str = "loo",
    harmonic_order: int = 8,
    harmonic_products: bool = True,
    reject: float | None = None,
    mask: str | Sequence[int] | None = None,
    robust: str | None = None,
    sigma_arcsec: float | None = None,
    require_arcsec: float | None = None,
    solver: str = "lm",
    max_steps: int | None = None,
    truth: str | os.PathLike | Mapping[str, float] | None = None,
    from_model=None,
    refit: str | Sequence[str] | None = None,
    prior_from_model: bool = False,
    refit_prior: str | None = None,
    out: str | os.PathLike | None = None,
    compile_cache: bool = True,
) -> CalibrationResult:
    """Fit an error model to a measured grid or a pointing run, as ``isp-jax fit`` does.

    Args:
        source: a grid CSV / TPOINT run / MMT log path, a ``Grid`` or ``PointingRun``,
            or None for the embedded SIMULATED example grid.
        format: the input format of a path (:data:`isp_jax.data.INPUT_FORMATS`; detected).
        model: ``"kinematic"``, ``"paper"`` or ``"tpoint"``; default
            the registry's default kind of the input (:func:`isp_jax.kinds.default_kind`:
            kinematic for grids, tpoint for pointing runs).
        setup: the gimbal of a grid (built-in name, TOML file or ``Setup``).
        free, fixed: the terms to fit, and terms held at values (arcsec by name).
        terms: TPOINT terms of a pointing run (``"IA,IE,..."`` or a list; ``=NAME`` holds
            one at 0), or a method (:mod:`isp_jax.selection.model_plan`): ``"smooth"``
            (the regularised sky model), ``"fdr"`` (staged FDR selection), ``"stepwise"``
            (stepwise selection by ``score``), ``"auto"`` (the one of these and the standard
            terms an inner cross-validation prefers), each optionally ``":IA,IE"`` (the
            selections' base), over the standard terms and harmonics up to
            ``harmonic_order``.
        reject: pointing runs: mask the stars beyond ``reject`` popn SDs and refit.
        mask: pointing runs: the file lines (1-based) to mask.
        robust, sigma_arcsec, require_arcsec, solver, max_steps: as
            :func:`isp_jax.fitting.single.fit` and :func:`isp_jax.build.build_problem`.
        truth: the true terms to compare with: a JSON file (``{"name": arcsec}`` or
            ``{"truth_arcsec": {...}}``), a mapping, or ``"auto"``: the truth the input's
            comment lines record (``isp-jax simulate`` writes ``truth_arcsec=``). The
            embedded example is compared with its own truth file by default.
        from_model, refit, prior_from_model: refresh a saved TPOINT-term model (a path
            to a ``model.json`` or ``.mod``, or a loaded model) on a pointing run: the
            ``refit`` terms (default IA, IE; IH, ID equatorial) are fitted, every other term
            is held at the model's value, or fitted with the model's covariance as a
            Gaussian prior (:func:`isp_jax.pointing.refresh.refresh_from_model`), the
            default when the model carries a covariance; ``refit_prior``: ``"model"`` (the
            prior; ``prior_from_model=True`` says the same), ``"none"`` (hold), or None
            (``"auto"``: the default); ``fixed`` holds further terms.
        out: the result folder to write (replaced whole; see :mod:`isp_jax.outputs`).
        compile_cache: turn on JAX's persistent compilation cache first.

    Raises:
        InputError: a bad input or argument (the message names the argument).
    """
    _check_numbers(max_steps=max_steps, require_arcsec=require_arcsec,
                   harmonic_order=harmonic_order, sigma_arcsec=sigma_arcsec, mask=mask,
                   source=source, out=out, reject=reject)  # fmt: skip
    if out is not None:
        from isp_jax.outputs import check_output_dir

        out = check_output_dir(out)  # before any work: a fit must not be lost to it
        from isp_jax.report.figure_worker import start_worker

        start_worker()  # matplotlib imported in a second process while this one fits
    if compile_cache:
        from isp_jax.runtime.persistent import enable_default_cache

        enable_default_cache()
    embedded = source is None
    source = _load(source, format, setup)
    kind = _input_kind(source)
    model = _model(model, kind, terms)
    the_truth, truth_source = _truth(truth, source, embedded)
    plan = _plan(source, kind, model, terms, mask, reject, score, harmonic_order,
                 harmonic_products)  # fmt: skip
    source = source if plan is None else plan.run
    options = _problem_options(kind, model, setup, free, _with_held(fixed, plan), sigma_arcsec,
                               None if plan is None else plan.terms)  # fmt: skip
    prior = _refit_prior(refit_prior, prior_from_model)
    refresh = _refresh(source, kind, model, from_model, refit, prior, terms, free,
                       fixed, sigma_arcsec)  # fmt: skip
    fit_options = {"solver": solver, "robust": robust, "require_arcsec": require_arcsec}
    if max_steps is not None:
        fit_options["max_steps"] = max_steps

    def replan(run):  # --reject: the method redone on the kept stars (scores on the same stars)
        again = _plan(run, kind, model, terms, None, reject, score, harmonic_order,
                      harmonic_products)  # fmt: skip
        return again, _problem_options(kind, model, setup, free, _with_held(fixed, again),
                                       sigma_arcsec, again.terms)  # fmt: skip

    result, source, rejected = _fit(source, options, fit_options, plan, reject, refresh, replan)
    # the embedded example's own truth (not asked for) is of the chain: no check for it
    truth_json = _truth_block(result, the_truth, truth_source, checked=truth is not None)
    if out is None:
        fit_json = _fit_json(result, source, embedded, truth_json)
    else:
        from isp_jax.report import write_fit_outputs

        write_fit_outputs(out, result, source, embedded_example=embedded, truth=truth_json)
        fit_json = json.loads((out / "fit.json").read_text(encoding="utf-8"))
    return CalibrationResult(
        fit=result, source=source, selection=None if plan is None else plan.selection,
        rejected=rejected, truth=the_truth, truth_source=truth_source,
        embedded_example=embedded, out=out, fit_json=fit_json,
    )  # fmt: skip


# ---------------------------------------------------------------- the steps


def _arg(name: str) -> str:
    """An argument as the library and the command line both name it: ``terms (--terms)``
    (``from_model (--from)``: the option's own name, not one that does not exist)."""
    return f"{name} ({_FLAGS.get(name, '--' + name.replace('_', '-'))})"


_FLAGS = {"from_model": "--from"}  # library arguments whose option is named otherwise


def _check_numbers(*, max_steps, require_arcsec, harmonic_order=8, sigma_arcsec=None,
                   mask=None, source=None, out=None, reject=None) -> None:  # fmt: skip
    """Each argument's type and range (the command line's :data:`BOUNDS`), named."""
    from isp_jax._arguments import check_number, check_path

    check_number(_arg("reject"), reject, low=0.0, above=True, high=1_000.0, null=True)

    check_number(_arg("max_steps"), max_steps, low=1, high=1_000_000, integer=True, null=True)
    check_number(_arg("require_arcsec"), require_arcsec, low=0.0, above=True, null=True)
    check_number(_arg("harmonic_order"), harmonic_order, low=1, high=12, integer=True)
    sigmas = sigma_arcsec.values() if isinstance(sigma_arcsec, Mapping) else [sigma_arcsec]
    for sigma in sigmas:
        check_number(_arg("sigma_arcsec"), sigma, low=0.0, above=True, high=36_000.0, null=True)
    if mask is not None and not isinstance(mask, str):
        if not isinstance(mask, Sequence) or not mask:
            raise InputError(f"{_arg('mask')} must be file line numbers, got {mask!r}"[:300])
        for line in mask:
            check_number(_arg("mask") + " line", line, low=1, integer=True)
    if out is not None:
        check_path("out", out)

    if source is not None and not is_source(source):
        check_path("source", source)


def _load(source, format, setup):
    """The Grid or PointingRun of ``source`` (module docstring, step 1)."""
    from isp_jax.data import example_grid_path, load_input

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
    from isp_jax.models.setups import SETUPS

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


def _input_kind(source) -> str:
    return source.source_kind


def _model(model, kind: str, terms) -> str:
    """The model to fit: given, else the default of the input's kind; InputError if unfit."""
    from isp_jax.kinds import default_kind, kinds_for

    chosen = model or default_kind(kind).name
    if chosen not in kinds_for(kind):
        what = "a TPOINT run (RUN.dat), not a grid CSV" if kind == "grid" else "a grid CSV"
        raise InputError(f"{_arg('model')} {chosen} needs {what}; for this input use one of "
                         f"{', '.join(kinds_for(kind))}")  # fmt: skip
    if terms is not None and kind == "grid":
        raise InputError(f"{_arg('terms')} selects TPOINT terms; for a grid use {_arg('free')}")
    return chosen


def _tpoint_names(model: str) -> bool:
    """Whether ``model``'s terms are TPOINT terms (``terms=``, ``terms="auto"``)."""
    from isp_jax.kinds import get_kind

    return get_kind(model).tpoint_names


def _terms_text(terms) -> str | None:
    if terms is None or isinstance(terms, str):
        return terms
    return ",".join(terms)


def _plan(source, kind, model, terms, mask, reject, score, order, products):
    """A pointing run's plan (``mask``, ``terms="auto"``); None for a grid."""
    if kind == "grid":
        if reject is not None or mask:
            raise InputError(f"{_arg('reject')} and {_arg('mask')} are for TPOINT runs")
        return None
    from isp_jax.selection.auto import method_word, plan

    text = _terms_text(terms)
    auto = method_word(text) is not None
    if auto and not _tpoint_names(model):
        raise InputError(f"{_arg('terms')} {method_word(text)} chooses TPOINT terms: use it with"
                         " model tpoint")  # fmt: skip
    if text is not None and not _tpoint_names(model):
        raise InputError(
            f"{_arg('terms')} names TPOINT terms, which the {model} model does not have: "
            f"use model tpoint, or {_arg('free')} for {model} terms"
        )
    if mask is not None and not isinstance(mask, str):
        mask = ",".join(str(int(line)) for line in mask)
    return plan(source, text, mask=mask, score=score, order=order, products=products)


def _with_held(fixed, plan):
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
        raise InputError(f"{_arg(name)}: expected comma-separated term names, got {value!r}")
    return names


def _problem_options(kind, model, setup, free, fixed, sigma_arcsec, terms) -> dict:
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
REFIT_PRIORS = ("auto", "model", "none")


def _refit_prior(refit_prior, prior_from_model) -> bool | None:
    """True (the prior refresh), False (held) or None (auto: the prior when the model has a
    covariance); InputError for an unknown choice or a contradiction."""
    choice = "auto" if refit_prior is None else str(refit_prior)
    if choice not in REFIT_PRIORS:
        raise InputError(f"{_arg('refit_prior')} must be one of {', '.join(REFIT_PRIORS)}, "
                         f"not {choice!r}")  # fmt: skip
    if prior_from_model and choice == "none":
        raise InputError(f"{_arg('prior_from_model')} and {_arg('refit_prior')} none contradict")
    if prior_from_model or choice == "model":
        return True
    return None if choice == "auto" else False


def _refresh(source, kind, model, from_model, refit, prior, terms, free, fixed, sigma_arcsec):
    """``from_model``'s refresh: a function of the run giving its Problem; None without it."""
    if from_model is None:
        if refit is not None or prior is not None:
            raise InputError(f"{_arg('refit')}, {_arg('prior_from_model')} and "
                             f"{_arg('refit_prior')} need {_arg('from_model')}")  # fmt: skip
        return None
    if kind == "grid":
        raise InputError(f"{_arg('from_model')} refreshes a TPOINT model on a pointing run "
                         "(RUN.dat), not on a grid")  # fmt: skip
    if terms is not None or free is not None or not _tpoint_names(model):
        raise InputError(f"{_arg('from_model')} takes its terms from the model: name the "
                         f"refitted ones with {_arg('refit')}, not terms or free")  # fmt: skip
    from isp_jax.pointing.refresh import refresh_from_model

    if isinstance(from_model, str | os.PathLike):
        from isp_jax.apply import load_model

        from_model = load_model(from_model, latitude_deg=source.site.get("latitude_deg"))
    names = _names(refit, "refit")
    sigma = 1.0 if sigma_arcsec is None else sigma_arcsec

    def build(run):
        return refresh_from_model(run, from_model, names, prior=prior, fixed=fixed,
                                  sigma_arcsec=sigma)  # fmt: skip

    return build


def _fit(source, options, fit_options, plan, reject, refresh=None, replan=None):
    """Build and fit; with ``reject`` mask the outliers, rebuild and refit; annotate.

    A method's plan (``terms="auto"``, ``"smooth"``, ``"fdr"``) is redone on the stars kept
    after ``reject`` (``replan``), so its out-of-sample scores and the standard terms' are
    on the stars fitted.
    """
    from isp_jax.build import build_problem
    from isp_jax.fitting.single import fit

    def build_problem_of(source):
        return build_problem(source, **options) if refresh is None else refresh(source)

    problem = build_problem_of(source)
    result = fit(problem, **fit_options)
    rejected = None
    if plan is None:
        return result, source, rejected
    from isp_jax.selection.auto import annotate
    from isp_jax.selection.auto import reject as reject_stars

    if reject is not None:
        source, rejected = reject_stars(source, problem, result.value, reject)
        if plan.method is not None and replan is not None:
            plan, options = replan(source)
            source = plan.run
        result = fit(build_problem_of(source), **fit_options)
    result = replace(result, problem=annotate(result.problem, plan, rejected, reject))
    return result, source, rejected


# ---------------------------------------------------------------- the truth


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


def _truth(truth, source, embedded: bool) -> tuple[dict | None, str | None]:
    """``(values, where from)`` of the ``truth`` argument (see :func:`calibrate`)."""
    from isp_jax.data import example_truth_path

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
                f"{_arg('truth')} auto: the input's comments record no truth_arcsec= (only "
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
    from isp_jax.kinds import get_kind

    if unknown and get_kind(problem.model).tpoint_names:
        from isp_jax.models.tpoint.terms import lookup

        def tpoint_term(name):
            try:
                lookup(name, (problem.info.mount or "altaz"))
            except InputError:
                return False
            return True

        unknown = [n for n in unknown if not tpoint_term(n)]
    if unknown:
        where = f" ({truth_source})" if truth_source not in (None, "given") else ""
        raise InputError(f"{_arg('truth')}{where} names terms the {problem.model} model does "
                         f"not have: {', '.join(unknown)}; its terms: "
                         f"{', '.join(sorted(known))}")  # fmt: skip


def _truth_block(result, truth, truth_source, *, checked: bool = True) -> dict | None:
    """fit.json's ``truth``: the values, where they came from, each free term's difference;
    ``checked``: a truth naming terms the model lacks is refused (the user gave it)."""
    if truth is None:
        return None
    if checked:
        _check_truth_names(result, truth, truth_source)
    return {"source": truth_source, "truth_arcsec": truth,
            "difference_sigma": truth_differences(result, truth)}  # fmt: skip


def _fit_json(result, source, embedded: bool, truth: dict | None) -> dict:
    """fit.json's numbers without writing: the fit, the sky statistics of a run, the
    selection and rejection, the input and the truth (as :func:`write_fit_outputs`)."""
    from isp_jax.report.fit_report import input_provenance

    fit_json = result.to_json()
    if _input_kind(source) == "run":
        from isp_jax.pointing.sky_stats import sky_stats

        stats = sky_stats(result.problem, result.value)
        fit_json |= strict_json(stats)
        fit_json |= result.problem.info.selection or {}
        if result.problem.info.rejected:
            fit_json["rejected"] = result.problem.info.rejected
    fit_json["input"] = input_provenance(source, embedded_example=embedded, truth=truth)
    if truth is not None:
        fit_json["truth"] = truth
    return fit_json
