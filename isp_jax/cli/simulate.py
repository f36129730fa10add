"""``isp-jax simulate``: write a simulated grid from the exact forward model.

A thin shell over :func:`isp_jax.simulate.simulate_grid` and
:func:`isp_jax.data.write_grid`; the file's ``#`` comments say it is
simulated, with the setup, truth, noise and seed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from isp_jax.cli.options import add_setup_option, print_summary
from isp_jax.errors import InputError
from isp_jax.workflows.truth import read_truth

__all__ = ["add_parser", "run", "read_truth"]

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


def _table_poses(args):
    """The envelope commands of a CSV of poses (a design.csv), radians, rows in order."""
    import numpy as np

    from isp_jax.apply.tables import read_angle_table
    from isp_jax.models.setups import load_setup

    setup = load_setup(args.setup)
    ignore = ("order", "readout_az_arcsec", "readout_el_arcsec", "readout_az_deg",
              "readout_el_deg", "readout_az_rad", "readout_el_rad")  # fmt: skip
    table = read_angle_table(args.grid, ignore=ignore)
    missing = [c for c in setup.envelope if c not in table]
    if missing:
        raise InputError(f"no column {', '.join(f'{c}_deg' for c in missing)}: a table of "
                         f"poses gives {' and '.join(setup.envelope)}", path=args.grid)  # fmt: skip
    first, second = (table[c] for c in setup.envelope)
    if not (np.all(np.isfinite(first)) and np.all(np.isfinite(second))):
        raise InputError("an empty or non-finite angle: every pose needs both commands",
                         path=args.grid)  # fmt: skip
    return first, second


def run(args) -> int:
    from isp_jax.data import parse_grid_spec, write_grid
    from isp_jax.simulate import simulate_grid

    if Path(args.out).is_dir():
        raise InputError("--out must be a file name; this is a folder", path=args.out)
    truth = read_truth(args.truth) if args.truth else None
    poses = _table_poses(args) if Path(args.grid).is_file() else parse_grid_spec(args.grid)
    grid = simulate_grid(
        setup=args.setup,
        truth_arcsec=truth,
        noise_arcsec=args.noise_arcsec,
        seed=args.seed,
        poses=poses,
    )
    path = write_grid(args.out, grid, comments=(f"simulated: grid={args.grid}",), setup=args.setup)
    from isp_jax.report.summary import simulate_summary

    info = {"n_poses": grid.n_poses, "setup": getattr(args.setup, "name", args.setup),
            "grid": args.grid, "noise_arcsec": args.noise_arcsec, "seed": args.seed,
            "truth_arcsec": truth}  # fmt: skip
    print_summary(args, simulate_summary(info, path))
    return 0
