"""``isp-jax sample``: the Bayesian uncertainty of a fit, with diagnostics that guard the user.

A thin shell: :func:`isp_jax.data.load_input` -> :func:`isp_jax.build.build_problem`
-> :func:`isp_jax.fitting.fit` (the walkers' start) -> :func:`isp_jax.bayes.sample`
-> :func:`isp_jax.report.posterior_report.write_posterior_report`. The chain is
checkpointed beside the result, to ``DIR.chain-checkpoint.npz``, while it is
drawn (``--resume`` continues it), so a killed run leaves DIR exactly as it
was; when the run completes the chain becomes ``DIR/chain.npz`` and DIR is
replaced whole (:func:`isp_jax.outputs.staged_output_dir`).
Exit 0 on success, 2 on bad input, 3 when the chain is not to be trusted yet
(results written with ``"converged": false``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from isp_jax.cli.options import (
    add_format_option,
    add_model_option,
    add_setup_option,
    parse_fixed,
    parse_names,
    print_summary,
    registry_option,
    say,
)
from isp_jax.errors import InputError, NotConvergedError

__all__ = ["add_parser", "run", "parse_priors", "CHAIN_FILE"]

CHAIN_FILE = "chain.npz"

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
    from isp_jax.bayes.priors import SIGMA_PRIORS

    registry_option(
        parser, "--sigma-prior", SIGMA_PRIORS, default="log-uniform",
        what="prior of a sampled noise sigma",
    )  # fmt: skip


def _add_sampler_options(parser) -> None:
    from isp_jax.bayes.registry import MOVES, SAMPLERS

    registry_option(parser, "--sampler", SAMPLERS, default="emcee", what="sampler")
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
    registry_option(parser, "--moves", MOVES, default="de", what="emcee moves")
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
        "--noise", choices=("per-night", "shared"), default=None,
        help="one noise for all nights (shared, the default: its held-out bands held "
        "better) or each night's its own, drawn from a population learned from the nights "
        "(per-night)",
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


def parse_priors(items: list[str]) -> dict:
    """``["a=normal(0,1)", ...]`` -> ``{"a": Normal(0, 1)}`` (the names are checked later)."""
    from isp_jax.bayes import parse_prior

    out = {}
    for item in items:
        name, sep, spec = item.partition("=")
        if not sep or not name.strip() or not spec.strip():
            raise InputError(f"--prior: expected NAME=SPEC such as a='normal(0,600)', got {item!r}")
        out[name.strip()] = parse_prior(spec.strip())
    return out


def _problem(args):
    """(problem, source, provenance) from the command line, as ``isp-jax fit`` builds it."""
    from isp_jax.build import build_problem
    from isp_jax.data import Grid, example_grid_path, load_input
    from isp_jax.kinds import default_kind

    path = args.input
    if path is None:
        path = example_grid_path()
        say(args, f"no input file given: sampling the embedded SIMULATED example grid {path}")
    source = load_input(path, format=args.format)
    is_grid = isinstance(source, Grid)
    model = args.model or default_kind("grid" if is_grid else "run").name
    free = parse_names(args.free, "--free")
    if not is_grid and args.terms is not None:
        free = parse_names(args.terms, "--terms")
    problem = build_problem(
        source,
        model=model,
        setup=args.setup,
        free=free,
        fixed=parse_fixed(args.fix),
        sigma_arcsec=args.sigma_arcsec,
    )
    provenance = {"input": f"`{path}`" + (" (embedded SIMULATED example)" if args.input is None
                                          else ""),
                  "format": "grid" if is_grid else "tpoint"}  # fmt: skip
    return problem, provenance


def _start(args, problem):
    """The least-squares fit the walkers start from (``problem.theta0`` if it failed)."""
    import numpy as np

    from isp_jax.fitting.single import fit

    result = fit(problem)
    if not np.all(np.isfinite(result.value)):
        say(args, "least-squares fit failed: starting the walkers at the model's start values")
        return None
    if not result.converged:
        say(args, f"least-squares fit did not converge ({result.message}); starting there anyway")
    return result


def _check_netcdf() -> None:
    """Fail before sampling, not after, when ``--netcdf`` cannot be written."""
    import importlib.util

    missing = [m for m in ("arviz", "h5netcdf") if importlib.util.find_spec(m) is None]
    if missing:
        raise InputError(f"--netcdf needs {' and '.join(missing)}: pip install 'isp_jax[arviz]'")


def _write(out: Path, posterior, provenance, netcdf: bool = False, chain_file=None) -> None:
    import os
    import shutil

    from isp_jax.outputs import atomic_write_json, staged_output_dir
    from isp_jax.report.posterior_report import write_posterior_report

    with staged_output_dir(out) as stage:
        if chain_file is not None:
            shutil.copyfile(chain_file, stage / CHAIN_FILE)
            os.chmod(stage / CHAIN_FILE, 0o644)
        atomic_write_json(stage / "posterior.json", posterior.to_json())
        write_posterior_report(posterior, stage, provenance)
        from isp_jax.apply.model import CalibrationModel

        CalibrationModel.from_posterior(posterior).save(stage / "model.json")
        if netcdf:
            posterior.to_arviz().to_netcdf(str(stage / "posterior.nc"), engine="h5netcdf")
    if chain_file is not None:
        chain_file.unlink(missing_ok=True)  # the result holds the chain now


def checkpoint_path(out) -> Path:
    """Where the chain of a running ``sample --out DIR`` is checkpointed: beside DIR (a long
    name shortened as the result's hidden siblings are, :func:`isp_jax.outputs.short_name`)."""
    from isp_jax.outputs import short_name

    out = Path(out)
    return out.parent / f"{short_name(out.name)}.chain-checkpoint.npz"


def _check_checkpoint(path: Path) -> None:
    """InputError when the checkpoint's name is taken by something that is not a chain
    checkpoint of isp-jax (a user's file, a folder, a device): it is never replaced."""
    from isp_jax.bayes.emcee_driver import load_checkpoint

    if not os.path.lexists(path):
        return
    why = None
    if path.is_symlink() or not path.is_file():
        why = "is not a regular file"
    else:
        try:
            load_checkpoint(path)
        except InputError:
            why = "is not a chain checkpoint that isp-jax wrote"
    if why:
        raise InputError(f"--out: the checkpoint beside the result {why}: refusing to replace "
                         "it; move it or name another folder", path=path)  # fmt: skip


def _checkpoint(args, out: Path) -> Path | None:
    """The checkpoint file; ``--resume`` of a completed run starts from DIR/chain.npz."""
    import shutil

    from isp_jax.bayes.registry import SAMPLERS

    if not SAMPLERS[args.sampler].checkpoints:
        return None
    path = checkpoint_path(out)
    _check_checkpoint(path)
    if args.resume and not path.is_file() and (out / CHAIN_FILE).is_file():
        shutil.copyfile(out / CHAIN_FILE, path)
    return path


def _progress(args) -> bool:
    """The sampler's bar: on a terminal only (``isp_jax._progress``), not with --no-progress."""
    from isp_jax._progress import showing

    return not args.no_progress and showing()


def _check_args(args) -> None:
    if args.seed < 0:
        raise InputError(f"--seed must be an integer >= 0, got {args.seed}")
    if args.checkpoint_every < 1:
        raise InputError(f"--checkpoint-every must be at least 1, got {args.checkpoint_every}")
    for option in ("steps", "walkers"):
        value = getattr(args, option)
        if value is not None and value < 1:
            raise InputError(f"--{option} must be at least 1, got {value}")
    if args.burn is not None and args.burn < 0:
        raise InputError(f"--burn must be >= 0, got {args.burn}")


def run(args) -> int:
    from isp_jax.bayes import sample
    from isp_jax.outputs import check_output_dir

    if len(args.input) > 1:
        from isp_jax.cli.sample_nights import run_nights

        return run_nights(args)
    args.input = args.input[0] if args.input else None
    out = check_output_dir(args.out)  # before any work
    _check_args(args)
    given = [o for o, v in (("--noise", args.noise), ("--max-steps", args.max_steps)) if v]
    if given:
        raise InputError(f"{', '.join(given)}: for several nights (isp-jax sample A.dat "
                         "B.dat ...)")  # fmt: skip
    if args.netcdf:
        _check_netcdf()
    priors = parse_priors(args.prior)
    problem, provenance = _problem(args)
    noise = "sampled" if args.sigma_arcsec is None else "known"
    start = _start(args, problem)
    chain_file = _checkpoint(args, out)
    try:
        posterior = sample(
            problem, start=start, sampler=args.sampler, walkers=args.walkers,
            steps=args.steps, burn=args.burn, seed=args.seed,
            priors=priors, noise=noise, sigma_prior=args.sigma_prior,
            moves=args.moves, resume=args.resume, progress=_progress(args),
            checkpoint=chain_file,
            checkpoint_every=args.checkpoint_every,
        )  # fmt: skip
    except KeyboardInterrupt as exc:
        said = str(exc) or "stopped"
        if chain_file is not None and chain_file.is_file():
            said += "; run the same command with --resume to continue it"
        raise KeyboardInterrupt(f"{said}; {out} is unchanged") from None
    provenance["noise"] = "known" if noise == "known" else "sampled per channel"
    _write(out, posterior, provenance, netcdf=args.netcdf, chain_file=chain_file)
    from isp_jax.report.summary import posterior_summary

    print_summary(args, posterior_summary(posterior.to_json(), out))
    d = posterior.diagnostics
    if not d.converged:
        raise NotConvergedError(f"{d.message}; results written to {out} (converged false)")
    return 0
