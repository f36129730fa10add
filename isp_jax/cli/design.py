"""``isp-jax design``: plan the poses that identify an error model best.

A thin shell: the options -> :func:`isp_jax.workflows.design.run` ->
:func:`isp_jax.cli.options.finish` (the folder, the summary, exit 3 when NOT TRUSTED).
"""

from __future__ import annotations

import argparse

from isp_jax.cli.options import add_model_option, add_setup_option, finish, options_of
from isp_jax.design.criteria import CRITERIA

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Plan a calibration: choose N poses of the setup's two envelope commands (the paper
setup: the turntable's (Ω, α), the platform at its default (-Ω, -α); an alt-az mount:
azimuth and elevation of the stars) that identify the free terms best for a readout
noise S, by exchange over a fine candidate set (modified Fedorov) then gradient
refinement of the angles through the exact model, vmapped over restarts. For a mirror
read by an autocollimator only poses whose readout stays within 5 deg are used, within
every joint's range. --prior MODEL or --prior-arcsec S keep every pose readable for the
errors of the prior and average the criterion over it (a Bayesian design: for D and A
the mean of the criterion over 32 draws of the prior, for E and G the criterion of the
mean information); --resolution-deg and --exclude are the rig's practical limits.

Writes OUT/design.csv (the grid CSV with empty readout columns, ready to measure; for
TPOINT the star positions) with an 'order' column (the measurement order that
minimises slewing; rows in that order), the baselines' poses baseline_<name>.csv,
OUT/design.json (criterion, free, n_poses,
predicted_stderr_arcsec, observability O1..O5, and the same for the paper's 63 poses
and a uniform set of N poses in the same envelope under baselines), and
OUT/report.md, OUT/report.html with the poses plotted over the envelope."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "design",
        help="plan the poses that identify an error model best",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_setup_option(parser, default=None, extra="; --model tpoint uses altaz")
    add_model_option(
        parser,
        help_text="the error model: kinematic (the exact chain, default), "
        "paper (eq. 34 + gimbal terms) or tpoint (TPOINT's alt-az terms)",
    )
    parser.add_argument(
        "--free",
        metavar="TERM,...",
        help="the terms to identify, comma-separated (default: the model's default free set; "
        "tpoint: IA,IE,NPAE,CA,AN,AW,TF,TX)",
    )
    parser.add_argument(
        "--n-poses",
        type=int,
        metavar="N",
        help="the number of poses to plan (new ones with --given; with --target-arcsec the "
        "largest N tried, default 200)",
    )
    parser.add_argument(
        "--envelope",
        metavar="AZ0:AZ1,EL0:EL1",
        help="the box of the two envelope commands, degrees (default: the joints' ranges, "
        "azimuth within -180..180; tpoint: -180:180,15:85, stars above the horizon), e.g. "
        "-30:30,-20:20",
    )
    parser.add_argument(
        "--noise-arcsec",
        type=float,
        default=1.0,
        metavar="S",
        help="readout noise, standard deviation of each readout channel, arcsec (default 1)",
    )
    parser.add_argument(
        "--criterion",
        type=str.upper,
        choices=tuple(CRITERIA),
        default="D",
        help="what to optimise ("
        + "; ".join(f"{k}: {v.help}" for k, v in CRITERIA.items())
        + "; default D)",
    )
    parser.add_argument(
        "--min-spacing",
        type=float,
        default=0.0,
        metavar="DEG",
        help="the least distance between two poses in the plane of the envelope commands, "
        "degrees (default 0: distinct poses)",
    )
    parser.add_argument(
        "--require-arcsec",
        type=float,
        metavar="S",
        help="the standard error a term must not exceed to count as determined, as fit's "
        "(default 60): a plan that would leave a term above it is NOT TRUSTED (exit 3)",
    )
    parser.add_argument(
        "--check-poses",
        type=int,
        default=0,
        metavar="K",
        help="add K poses spread over the envelope, each the farthest from the plan's, for "
        "the lack-of-fit test (an optimal plan clusters its poses and leaves nothing to test "
        "the model with); read every pose twice and the fit tests the model (default 0)",
    )
    parser.add_argument(
        "--given",
        metavar="GRID.csv",
        help="poses already measured (a grid CSV of the setup, or a TPOINT run): plan the N "
        "next most informative poses",
    )
    parser.add_argument(
        "--target-arcsec",
        type=float,
        metavar="T",
        help="find the smallest N for which every free term's predicted standard error is "
        "at most T arcsec",
    )
    prior = parser.add_mutually_exclusive_group()
    prior.add_argument(
        "--prior",
        metavar="MODEL",
        help="a saved calibration (model.json): keep every pose readable for the errors "
        "within 3 sigma of its values, and average the criterion over it",
    )
    prior.add_argument(
        "--from",
        dest="from_model",
        metavar="MODEL",
        help="sequential design: the calibration fitted to the --given poses so far "
        "(model.json); the next poses are planned around what it knows (its values and "
        "covariance as the prior)",
    )
    prior.add_argument(
        "--prior-arcsec",
        type=float,
        metavar="S",
        help="every free term within +-S arcsec: keep every pose readable for all of them, "
        "and average the criterion over them",
    )
    parser.add_argument(
        "--resolution-deg",
        type=float,
        metavar="R",
        help="poses on multiples of R degrees (the rig's setting resolution; no refinement)",
    )
    parser.add_argument(
        "--exclude",
        action="append",
        default=[],
        metavar="A0:A1,B0:B1",
        help="a box of the two envelope commands (degrees) not to use; repeatable",
    )
    parser.add_argument(
        "--restarts",
        type=int,
        default=6,
        metavar="R",
        help="exchange starts (one greedy, the rest random), refined together (default 6)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, metavar="N", help="seed of the random starts (default 0)"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="the result folder")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import design  # not at the top: --help imports every parser module

    return finish(args, design.run(**options_of(args)))
