"""``isp-jax simulate``: write a simulated grid from the exact forward model.

A thin shell: the options -> :func:`isp_jax.workflows.simulate.run` ->
:func:`isp_jax.cli.options.finish`; the file's ``#`` comments say it is simulated, with
the setup, truth, noise and seed.
"""

from __future__ import annotations

import argparse

from isp_jax.cli.options import add_setup_option, finish, options_of

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Simulate a measured grid: SETUP commanded at the poses of --grid (its two envelope
commands; for the paper setup the turntable at (Ω, α), the platform at its default
(-Ω, -α), the paper's calibration) read exactly through the kinematic chain with the
error terms of TRUTH, plus Gaussian readout noise. Without --truth every error term
is zero (an ideal platform: only the geometric η effect of eq. 34 remains).
The CSV's comment lines record that it is simulated and with which values."""


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "simulate",
        help="write a simulated grid CSV from the exact forward model",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", required=True, metavar="FILE", help="the grid CSV to write")
    parser.add_argument(
        "--truth", metavar="TRUTH.json",
        help="JSON object of error-term values in arcsec by name, e.g. "
        '{"platform_el_tilt_y": 120, "ac_zero_az": -30}; a {"truth_arcsec": {...}} '
        "wrapper is accepted too (default: all terms zero)",
    )  # fmt: skip
    parser.add_argument(
        "--noise-arcsec", type=float, default=0.0, metavar="S",
        help="standard deviation of the Gaussian noise added to each readout, arcsec "
        "(default 0)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=0, metavar="N",
        help="seed of the noise (integer >= 0; the same seed gives the same file; default 0)",
    )  # fmt: skip
    parser.add_argument(
        "--grid", default="paper", metavar="paper|AZ0:AZ1:STEP,EL0:EL1:STEP|CSV",
        help="the poses of the setup's two envelope commands (the paper setup: the turntable): "
        "'paper' (the paper's 63 poses, azimuth -20..20 step 5 deg, elevation -20..10 step "
        "5 deg), ranges in degrees, inclusive, or a CSV file with their <command>_deg "
        "columns in the order measured (a design.csv of isp-jax design; default paper)",
    )  # fmt: skip
    add_setup_option(parser)
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import simulate  # not at the top: --help imports every parser module

    return finish(args, simulate.run(**options_of(args)))
