"""``isp-jax fit``: fit an error model to a measured grid or a TPOINT run and write a report.

A thin shell over :func:`isp_jax.workflows.fit.run` (plan, build, fit, reject, refit,
annotate, verdict; several nights: :func:`isp_jax.workflows.fit_nights.run`): parse the
options, call it, write its folder and print its summary
(:func:`isp_jax.cli.options.finish`). Exit 0 on success, 2 on bad input, 3 when the fit
did not converge or is not trusted (the results are written).
"""

from __future__ import annotations

import argparse

from isp_jax import workflows  # light: each workflow loads on first use (--help stays fast)
from isp_jax.cli.options import (
    add_format_option,
    add_model_option,
    add_setup_option,
    finish,
    parse_fixed,
    parse_names,
    registry_option,
    say,
)
from isp_jax.data import example_grid_path
from isp_jax.errors import InputError
from isp_jax.fitting.registry import LOSSES, SCORES, SOLVERS

__all__ = ["add_parser", "run", "calibrate_options"]

DESCRIPTION = """\
Fit an error model to a measured grid (CSV) or a TPOINT alt-az run and write
DIR/fit.json, DIR/report.md, DIR/report.html and the figures. Without an input
file it fits the embedded example grid (the paper's 63 poses, SIMULATED).
Error terms are in arcseconds everywhere; grid angles in degrees.
Every fit ends with a plausibility verdict (printed, in fit.json as "verdict" and
at the top of the report): not trusted when the fit did not converge, the free
set is not identifiable, a term is not determined (standard error above
--require-arcsec S, default 60 arcsec), a term leaves the small-angle domain
(|term| > 1 deg) or, read by an autocollimator, is implausibly large (> 0.5 deg:
a zero not set), the model explains little of the data, the scatter is far
above a stated --sigma-arcsec, a term the grid cannot separate was dropped from
the default free set and can bias a kept one (the dropped terms are always listed,
and in fit.json as "dropped_terms"), or two free terms correlate |rho| >= 0.9999;
each reason says what to check.
It prints a summary: the terms with standard errors (and, with --truth, their
difference from the truth in standard errors), the residual statistics, the
selected terms, the verdict and the files (--json: as JSON; --quiet: nothing).
The same from Python: isp_jax.calibrate(INPUT, out=DIR, ...).
Exit codes: 0 success (verdict trusted), 2 bad input (nothing written), 3 the
fit did not converge or its result is NOT TRUSTED (results written, with the
reasons). --out DIR is replaced whole; a non-empty DIR that is not an isp-jax
result (no isp-jax.json) is refused. Compiled and traced programs are kept across runs in
$ISP_JAX_CACHE_DIR (default $XDG_CACHE_HOME/isp_jax/jax, else ~/.cache/isp_jax/jax; set
it to "off" to disable)."""


def _add_model_options(parser) -> None:
    add_model_option(
        parser,
        help_text="kinematic: the exact forward model and its error terms (default for grids); "
        "paper: eq. 34's η plus additive zero / tan / sec terms; tpoint: TPOINT's linear "
        "alt-az terms (default for TPOINT runs)",
    )
    add_setup_option(parser, extra="; TPOINT runs use the alt-az mount")
    parser.add_argument(
        "--free", metavar="a,b,...",
        help="comma-separated error terms to fit (catalog names, e.g. "
        "platform_el_tilt_y,ac_zero_az); default: the model's documented default free set",
    )  # fmt: skip
    parser.add_argument(
        "--fix", metavar="name=arcsec,...",
        help="hold terms fixed at values in arcsec, e.g. mount_x=30,ac_zero_el=0",
    )  # fmt: skip
    parser.add_argument(
        "--terms", metavar="IA,IE,...|auto|smooth|fdr|stepwise[:BASE]",
        help="TPOINT terms to fit: standard terms (IA, IE, CA, NPAE, AN, AW, TF, TX, ACEC, ...; "
        "equatorial IH, ID, CH, NP, MA, ME, ...), generic harmonics (HASA2, HECE, HSCA5CE8), "
        "drift terms NAME:COVARIATE (IA:time: d(IA)/d(hour) about the run's mean time, where "
        "the file gives each star's time), =NAME holds a term fixed at 0; default the eight "
        "standard alt-az terms. 'smooth': the standard terms plus every harmonic up to "
        "--harmonic-order with a prior decaying with the azimuth and elevation multiples, "
        "tuned by REML (coefficients shrunk); 'fdr': staged forward selection (harmonic "
        "orders opened 1, 2, ...) stopped at a false-discovery rate of 0.1; 'stepwise': "
        "stepwise selection by leave-one-star-out RMS (one standard error per addition, a "
        "harmonic the Bonferroni quantile); 'auto': smooth where REML's test finds harmonics "
        "beyond the standard terms (p <= 0.05), the standard terms where it does not "
        "(p >= 0.10), ramped between. Each method is "
        "scored out of sample (nested LOO and leave-block-out) beside the standard terms; "
        "'METHOD:IA,IE,...' forces a base set of the selections",
    )  # fmt: skip
    parser.add_argument(
        "--score", choices=SCORES, default="loo",
        help="score of --terms stepwise: loo (leave-one-star-out on-sky RMS, default) or bic",
    )  # fmt: skip
    parser.add_argument(
        "--harmonic-order", type=int, default=8, metavar="N",
        help="the candidates of --terms auto|smooth|fdr|stepwise: the standard terms and "
        "harmonics with multiples up to N (default 8, as TPOINT's own automatic models use)",
    )  # fmt: skip
    parser.add_argument(
        "--harmonic-products", action=argparse.BooleanOptionalAction, default=True,
        help="the candidates of --terms auto|smooth|fdr|stepwise include two-factor harmonics "
        "H<r><S|C>A<k><S|C>E<j> (such as HSCA5CE8), k, j up to --harmonic-order (default: yes)",
    )  # fmt: skip
    parser.add_argument(
        "--reject", type=float, default=None, metavar="K",
        help="TPOINT run: mask the stars whose on-sky residual exceeds K popn SDs and refit "
        "(the report lists them); default: only report candidates beyond 3 popn SD",
    )  # fmt: skip
    parser.add_argument(
        "--mask", metavar="LINE,...",
        help="TPOINT run: mask the observations on these file lines (1-based)",
    )  # fmt: skip
    parser.add_argument(
        "--from", dest="from_model", metavar="MODEL",
        help="TPOINT run: refresh a saved model (model.json of a tpoint fit, or a TPOINT .mod "
        "file): refit the --refit terms; the model's other terms are shrunk toward its values "
        "by its covariance (--refit-prior, default) or held. The verdict checks the refresh "
        "scatter against the model's noise (chi-square / F with the degrees of freedom) and "
        "warns when the stars cover little of the sky",
    )  # fmt: skip
    parser.add_argument(
        "--refit", metavar="IA,IE,...",
        help="with --from: the terms refitted on this run (default IA,IE; IH,ID equatorial)",
    )  # fmt: skip
    parser.add_argument(
        "--prior-from-model", action="store_true",
        help="with --from: fit the model's other terms too, with the model's covariance as a "
        "Gaussian prior (they move only as far as the new stars justify); --refit-prior model",
    )  # fmt: skip
    parser.add_argument(
        "--refit-prior", choices=("auto", "model", "integrated", "drift", "none"), default=None,
        help="with --from: 'model' fits every term of the model with its covariance as a "
        "Gaussian prior (shrinkage toward the carried model); 'integrated' scales that "
        "covariance by k, how far the terms drifted since the model's night, with k and the "
        "stars' noise averaged over their posterior on this run's stars (proper priors: a few "
        "stars do not overfit k); 'drift' takes k and the noise at their maximum marginal "
        "likelihood (fit.json refresh.prior_scale says which and the values); 'none' holds "
        "the terms not refitted at the model's values; default 'auto': 'integrated' when the "
        "model carries a covariance, else 'none'",
    )  # fmt: skip
    parser.add_argument(
        "--refit-harmonics", choices=("scale", "hold"), default=None,
        help="with --from a sky model (--terms auto/smooth): 'scale' (default) refits the "
        "carried harmonics' persistence, one scale rho beside the --refit terms (prior "
        "N(0.22, 0.10^2), the persistence the repository's nights showed, where the model "
        "records its standard terms without the harmonics; else N(1, 1)), and carries "
        "what the sky model adds scaled by it; "
        "'hold' keeps them at the model's values",
    )  # fmt: skip


def _add_fit_options(parser) -> None:
    registry_option(
        parser, "--robust", LOSSES, default=None,
        what="robust loss against outlier poses, iteratively reweighted; the report lists the "
        "down-weighted readouts (none: plain least squares)",
    )  # fmt: skip
    parser.add_argument(
        "--sigma-arcsec", type=float, default=None, metavar="S",
        help="readout standard deviation in arcsec used to weight the residuals (default 1); "
        "standard errors are scaled by the residual variance, so S sets only the weights",
    )  # fmt: skip
    parser.add_argument(
        "--require-arcsec", type=float, default=None, metavar="S",
        help="a term counts as determined when its standard error is at most S arcsec "
        "(default 60); an undetermined term makes the verdict NOT TRUSTED (exit 3)",
    )  # fmt: skip
    registry_option(parser, "--solver", SOLVERS, default="lm", what="optimistix solver")
    parser.add_argument(
        "--truth", metavar="TRUTH.json|auto",
        help="compare the fitted terms with known true values (a simulated input): a JSON "
        "object of arcsec by name, or 'auto', the truth_arcsec the grid's comment lines "
        "record (isp-jax simulate writes it); shown as (value - truth) / stderr in the "
        "summary, the report and fit.json (\"truth\")",
    )  # fmt: skip
    # Hidden: a step limit, used by tests to force a non-converged fit (exit 3).
    parser.add_argument("--max-steps", type=int, default=None, help=argparse.SUPPRESS)


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "fit",
        help="fit an error model to a grid or a TPOINT run and write a report",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "input", nargs="*", metavar="GRID.csv|RUN.dat",
        help="measured grid CSV or TPOINT run (default: the embedded simulated example); "
        "several TPOINT runs (nights): one model, the --per-night terms fitted per night",
    )  # fmt: skip
    parser.add_argument(
        "--per-night", metavar="IA,IE,...",
        help="several nights: the terms fitted per night, the others shared (default IA,IE)",
    )  # fmt: skip
    add_format_option(parser)
    _add_model_options(parser)
    _add_fit_options(parser)
    parser.add_argument(
        "--out", required=True, metavar="DIR",
        help="output folder for fit.json, report.md, report.html and the figures (SVG)",
    )  # fmt: skip
    parser.set_defaults(func=run)
    return parser


def calibrate_options(args) -> dict:
    """The :func:`isp_jax.workflows.fit.run` keywords of the parsed options (one per line:
    a new option adds one line here)."""
    return {
        "format": args.format,
        "model": args.model,
        "setup": args.setup,
        "free": parse_names(args.free, "--free"),
        "fixed": parse_fixed(args.fix),
        "terms": args.terms,
        "score": args.score,
        "harmonic_order": args.harmonic_order,
        "harmonic_products": args.harmonic_products,
        "reject": args.reject,
        "mask": args.mask,
        "robust": args.robust,
        "sigma_arcsec": args.sigma_arcsec,
        "require_arcsec": args.require_arcsec,
        "solver": args.solver,
        "max_steps": args.max_steps,
        "truth": args.truth,
        "from_model": args.from_model,
        "refit": args.refit,
        "prior_from_model": args.prior_from_model,
        "refit_prior": args.refit_prior,
        "refit_harmonics": args.refit_harmonics,
    }


def _refuse_one_night_options(args) -> None:
    """The single-night options that have no meaning for several nights: InputError."""
    given = [opt for opt, value in (
        ("--from", args.from_model), ("--refit", args.refit),
        ("--prior-from-model", args.prior_from_model), ("--refit-prior", args.refit_prior),
        ("--refit-harmonics", args.refit_harmonics),
        ("--fix", args.fix), ("--free", args.free), ("--reject", args.reject),
        ("--mask", args.mask), ("--robust", args.robust), ("--truth", args.truth),
    ) if value]  # fmt: skip
    if given:
        raise InputError(f"{', '.join(given)}: for one night; several nights take --terms and"
                         " --per-night")  # fmt: skip


def run(args) -> int:
    if len(args.input) > 1:
        _refuse_one_night_options(args)
        result = workflows.fit_nights.run(
            args.input, terms=args.terms, per_night=args.per_night or "IA,IE",
            format=args.format, model=args.model, require_arcsec=args.require_arcsec,
        )  # fmt: skip
        return finish(args, result)
    if args.per_night:
        raise InputError("--per-night is for several nights (isp-jax fit A.dat B.dat ...)")
    source = args.input[0] if args.input else None
    if source is None:
        say(args, f"no input file given: fitting the embedded SIMULATED example grid "
                  f"{example_grid_path()}")  # fmt: skip
    return finish(args, workflows.fit.run(source, **calibrate_options(args)))
