"""``isp-jax sample``: the Bayesian uncertainty of a fit, with diagnostics that guard the user.

A thin shell over :func:`isp_jax.workflows.sample.run` (several nights:
:func:`isp_jax.workflows.sample_nights.run`): parse the options, call it, write its
folder and print its summary (:func:`isp_jax.cli.options.finish`). The chain is
checkpointed beside the result, to ``DIR.chain-checkpoint.npz``, while it is
drawn (``--resume`` continues it), so a killed run leaves DIR exactly as it
was; when the run completes the chain becomes ``DIR/chain.npz`` and the workflow's
result replaces DIR whole (its ``write``).
Exit 0 on success, 2 on bad input, 3 when the chain is not to be trusted yet
(results written with ``"converged": false``).
"""

from __future__ import annotations

import argparse

from isp_jax import workflows  # light: each workflow loads on first use (--help stays fast)
from isp_jax._progress import showing
from isp_jax.bayes.moves import DEFAULT_MOVES
from isp_jax.bayes.priors import SIGMA_PRIORS
from isp_jax.bayes.registry import DEFAULT_SAMPLER, MOVES, SAMPLERS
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

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Sample the posterior of the error terms of a measured grid (CSV) or a TPOINT run
and write DIR/posterior.json, DIR/chain.npz (the chain; while it is drawn it is
checkpointed beside DIR, to DIR.chain-checkpoint.npz), DIR/corner.png,
DIR/trace.png, DIR/predictive.png and DIR/report.md / report.html: medians and
68% / 95% credible intervals in arcsec beside the least-squares errors, and
whether the chain can be trusted yet (and whether the data or the prior set the
widths). Without an input
file it samples the embedded example grid (SIMULATED). Walkers start from the
least-squares fit. Noise: with --sigma-arcsec the readout sigma is known;
without it one sigma per channel is sampled (log-uniform prior).
Exit codes: 0 success, 2 bad input (nothing written), 3 the chain is too short or
has not mixed (results written with "converged": false; the message says what to
run), 130 interrupted by Ctrl-C (DIR unchanged; rerun with --resume to continue).
DIR is replaced whole; a non-empty DIR that is not an isp-jax result is refused."""


def _add_input_options(parser) -> None:
    parser.add_argument(
        "input", nargs="*", metavar="GRID.csv|RUN.dat",
        help="measured grid CSV or TPOINT run (default: the embedded simulated example); "
        "several TPOINT runs (nights): the hierarchical model of the nights",
    )  # fmt: skip
    add_format_option(parser)
    add_model_option(
        parser, help_text="error model (default: kinematic for grids, tpoint for TPOINT runs)"
    )
    add_setup_option(parser)
    parser.add_argument(
        "--free",
        metavar="a,b,...",
        help="error terms to sample (default: the model's default free set)",
    )
    parser.add_argument("--fix", metavar="name=arcsec,...", help="hold terms fixed (arcsec)")
    parser.add_argument("--terms", metavar="IA,IE,...",
                        help="TPOINT terms to sample (default all eight)")  # fmt: skip
    parser.add_argument(
        "--sigma-arcsec", type=float, default=None, metavar="S",
        help="known readout standard deviation, arcsec (default: sampled per channel)",
    )  # fmt: skip
    parser.add_argument(
        "--prior", action="append", default=[], metavar="NAME=SPEC",
        help="prior of one term, e.g. platform_el_tilt_y='normal(0,120)' or "
        "ac_zero_az='uniform(-600,600)' (repeatable; default normal(0,600) on [-36000,36000])",
    )  # fmt: skip
    registry_option(
        parser, "--sigma-prior", SIGMA_PRIORS, default="log-uniform",
        what="prior of a sampled noise sigma",
    )  # fmt: skip


def _add_sampler_options(parser) -> None:
    registry_option(parser, "--sampler", SAMPLERS, default=DEFAULT_SAMPLER, what="sampler")
    parser.add_argument("--walkers", type=int, default=None, metavar="N",
                        help="emcee walkers (default max(32, 4 x parameters))")  # fmt: skip
    parser.add_argument(
        "--steps", type=int, default=None, metavar="N",
        help="emcee: steps per walker in total, burn-in included (default 4000); "
        "NUTS: draws per chain (default 1000)",
    )  # fmt: skip
    parser.add_argument(
        "--burn", type=int, default=None, metavar="N",
        help="emcee: steps discarded (default 1000, at most steps/4); NUTS: warm-up (500)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help="the same seed gives the same chain (default 0)")  # fmt: skip
    parser.add_argument(
        "--resume", action="store_true",
        help="continue the chain (same input, options and seed) to --steps: the checkpoint "
        "DIR.chain-checkpoint.npz of an interrupted run, else DIR/chain.npz",
    )  # fmt: skip
    registry_option(parser, "--moves", MOVES, default=DEFAULT_MOVES, what="emcee moves")
    parser.add_argument("--checkpoint-every", type=int, default=500, metavar="N",
                        help="write the chain every N steps (default 500)")  # fmt: skip
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar (drawn on stderr, on a terminal only)")  # fmt: skip


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "sample",
        help="sample the posterior of the error terms (emcee or NUTS) and write a report",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_input_options(parser)
    _add_sampler_options(parser)
    parser.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (posterior.json, chain.npz, figures, report)",
    )
    nights = parser.add_argument_group("several nights (isp-jax sample A.dat B.dat ...)")
    nights.add_argument(
        "--noise", choices=("per-night", "shared", "auto"), default=None,
        help="one noise for all nights (shared, the default) or each night's its own, drawn "
        "from a population learned from the nights (per-night), or the one of the two of "
        "larger evidence on the nights (auto; posterior.json's noise.choice says which and "
        "the log Bayes factor)",
    )  # fmt: skip
    nights.add_argument(
        "--max-steps", type=int, default=None, metavar="N",
        help="the chain is lengthened from --steps until its diagnostics pass (50 "
        "autocorrelation times, split R-hat), up to N steps in all (default 4 x --steps); "
        "still failing: NOT TRUSTED, exit 3",
    )  # fmt: skip
    parser.add_argument(
        "--netcdf", action="store_true",
        help="also write DIR/posterior.nc (ArviZ InferenceData, netCDF 4); needs the [arviz] extra",
    )  # fmt: skip
    parser.set_defaults(func=run)
    return parser


def _refuse_one_run_options(args) -> None:
    """The one-run options that have no meaning for several nights: InputError."""
    given = [opt for opt, value in (
        ("--free", args.free), ("--fix", args.fix), ("--prior", args.prior),
        ("--sigma-arcsec", args.sigma_arcsec), ("--resume", args.resume),
        ("--netcdf", args.netcdf),
        (f"--sampler {args.sampler}", args.sampler != DEFAULT_SAMPLER),
        (f"--moves {args.moves}", args.moves != DEFAULT_MOVES),
    ) if value]  # fmt: skip
    if given:
        raise InputError(f"{', '.join(given)}: for one run; several nights take --terms, "
                         "--noise, --walkers, --steps, --max-steps, --burn and --seed")  # fmt: skip


def _nights(args) -> int:
    """``isp-jax sample A.dat B.dat ...``: the hierarchical model of the nights."""
    _refuse_one_run_options(args)
    result = workflows.sample_nights.run(
        args.input, terms=args.terms, noise=args.noise, walkers=args.walkers, steps=args.steps,
        burn=args.burn, max_steps=args.max_steps, seed=args.seed, format=args.format,
        model=args.model, progress=not args.no_progress and showing(),
    )  # fmt: skip
    return finish(args, result)


def run(args) -> int:
    if len(args.input) > 1:
        return _nights(args)
    given = [o for o, v in (("--noise", args.noise), ("--max-steps", args.max_steps)) if v]
    if given:
        raise InputError(f"{', '.join(given)}: for several nights (isp-jax sample A.dat "
                         "B.dat ...)")  # fmt: skip
    source = args.input[0] if args.input else None
    if source is None:
        say(args, "no input file given: sampling the embedded SIMULATED example grid "
                  f"{example_grid_path()}")  # fmt: skip
    result = workflows.sample.run(
        source, format=args.format, model=args.model, setup=args.setup,
        free=parse_names(args.free, "--free"), fixed=parse_fixed(args.fix),
        terms=parse_names(args.terms, "--terms"), sigma_arcsec=args.sigma_arcsec,
        prior=args.prior, sigma_prior=args.sigma_prior, sampler=args.sampler,
        walkers=args.walkers, steps=args.steps, burn=args.burn, seed=args.seed,
        resume=args.resume, moves=args.moves, checkpoint_every=args.checkpoint_every,
        progress=not args.no_progress and showing(), netcdf=args.netcdf,
        checkpoint_for=args.out,
    )  # fmt: skip
    return finish(args, result)
