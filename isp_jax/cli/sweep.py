"""``isp-jax sweep``: a surface over the turntable pose (Ω, α), written as npz + PNG.

A thin shell over :func:`isp_jax.sweep.pose_surface`; both files are written
atomically (nothing is left behind if the run fails or is interrupted).
"""

from __future__ import annotations

import argparse

import numpy as np

from isp_jax.cli.options import add_setup_option, print_summary
from isp_jax.errors import InputError
from isp_jax.outputs import check_output_dir, staged_output_dir

__all__ = ["add_parser", "run", "parse_range"]

DESCRIPTION = """\
Evaluate a quantity over a grid of turntable poses (Ω azimuth, α elevation) and
write DIR/sweep.npz (arrays: surface [rows α, columns Ω], omega_deg, alpha_deg;
strings: quantity, unit, setup, description) and DIR/sweep.png.

The pose is the paper's calibration: turntable at (Ω, α), platform commanded to
(-Ω, -α); for another setup (--setup) Ω and α are its two envelope commands (for
'altaz' the commanded azimuth and elevation), and the figure's axes name them.
The evaluation is vmapped, chunked and sharded over all local JAX devices.
The poses: --grid OMEGA0:OMEGA1:STEP,ALPHA0:ALPHA1:STEP (degrees, a step, as the grid
specs of simulate, predict and export), or --omega/--alpha DEG0:DEG1:N (a count of
points, the older spelling), not both.

quantities (unit):
  eta         η of eq. 34 (deg)
  readout_az  exact azimuth readout of the ideal chain (deg)
  readout_el  exact elevation readout of the ideal chain (deg)
  gap_az      exact azimuth readout minus eq. 34's prediction -η (arcsec)
  gap_el      exact elevation readout, which eq. 34 takes as 0 (arcsec)
  twist_gap   exact twist minus eq. 33's spin of the platform's -Ω turn (arcsec)"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    from isp_jax.sweep import DEFAULT_CHUNK, LARGE_CHUNK, QUANTITIES

    parser = subparsers.add_parser(
        "sweep",
        help="evaluate η, exact readouts or their gaps over a grid of poses (npz + PNG)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--quantity", default="eta", choices=sorted(QUANTITIES),
        help="what to evaluate (see the list above for units; default eta)",
    )  # fmt: skip
    parser.add_argument(
        "--grid", default=None, metavar="OMEGA0:OMEGA1:STEP,ALPHA0:ALPHA1:STEP",
        help="the poses as a grid spec, a step per axis as every other command's --grid "
        "(degrees, e.g. -40:40:0.5,-20:20:0.5); instead of --omega and --alpha",
    )  # fmt: skip
    parser.add_argument(
        "--omega", default=None, metavar="DEG0:DEG1:N",
        help="turntable azimuth Ω axis: N points from DEG0 to DEG1 inclusive, degrees "
        "(default -40:40:161, Figure 7's range)",
    )  # fmt: skip
    parser.add_argument(
        "--alpha", default=None, metavar="DEG0:DEG1:N",
        help="turntable elevation α axis: N points from DEG0 to DEG1 inclusive, degrees "
        "(default -20:20:81)",
    )  # fmt: skip
    add_setup_option(parser, extra="; the readout quantities use its chain")
    parser.add_argument(
        "--chunk", type=int, default=None, metavar="N",
        help=f"points per compiled chunk, bounds memory (integer >= 1; default {LARGE_CHUNK} "
        f"for the light quantities, {DEFAULT_CHUNK} for twist_gap)",
    )  # fmt: skip
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run)
    return parser


def parse_range(text: str, option: str) -> np.ndarray:
    """``"DEG0:DEG1:N"`` -> ``N`` points from DEG0 to DEG1 inclusive (degrees)."""
    parts = text.split(":")
    try:
        start, stop, n = float(parts[0]), float(parts[1]), int(parts[2])
    except (IndexError, ValueError):
        raise InputError(
            f"{option}: expected DEG0:DEG1:N (e.g. -40:40:161), got {text!r}"
        ) from None
    if len(parts) != 3 or n < 1 or not np.isfinite([start, stop]).all():
        raise InputError(
            f"{option}: expected DEG0:DEG1:N with finite ends and N >= 1, got {text!r}"
        )
    if max(abs(start), abs(stop)) > 360.0:
        raise InputError(f"{option}: angles are degrees within [-360, 360], got {text!r}")
    from isp_jax.data import MAX_SPEC_POSES

    if n > MAX_SPEC_POSES:
        raise InputError(f"{option}: {n} points is more than {MAX_SPEC_POSES}, got {text!r}")
    return np.linspace(start, stop, n)


def _axes(args) -> tuple[np.ndarray, np.ndarray]:
    """Ω and α (degrees) from --grid (steps) or --omega/--alpha (counts)."""
    if args.grid is not None:
        if args.omega is not None or args.alpha is not None:
            raise InputError("--grid gives both axes: leave out --omega and --alpha")
        from isp_jax.data import grid_spec_axes

        return grid_spec_axes(args.grid)
    return (parse_range(args.omega or "-40:40:161", "--omega"),
            parse_range(args.alpha or "-20:20:81", "--alpha"))  # fmt: skip


def run(args) -> int:
    from isp_jax.data import MAX_SPEC_POSES
    from isp_jax.models.setups import load_setup
    from isp_jax.report.plot_common import command_label
    from isp_jax.report.plot_grid import plot_surface
    from isp_jax.report.summary import sweep_summary
    from isp_jax.sweep import QUANTITIES, pose_surface

    check_output_dir(args.out)
    omega, alpha = _axes(args)
    if omega.size * alpha.size > MAX_SPEC_POSES:
        raise InputError(
            f"--omega x --alpha: {omega.size} x {alpha.size} = {omega.size * alpha.size} poses "
            f"is more than {MAX_SPEC_POSES}; use fewer points"
        )
    setup = load_setup(args.setup)
    if args.chunk is not None and args.chunk < 1:
        raise InputError(f"--chunk: must be an integer >= 1, got {args.chunk}")
    q = QUANTITIES[args.quantity]
    surface = pose_surface(q.name, omega, alpha, setup=setup, chunk_size=args.chunk)
    with staged_output_dir(args.out) as stage:
        np.savez(
            stage / "sweep.npz", surface=surface, omega_deg=omega, alpha_deg=alpha,
            quantity=q.name, unit=q.unit, setup=setup.name, description=q.description,
            axes=np.array(["alpha_deg", "omega_deg"]),
        )  # fmt: skip
        title = f"{q.description} ({setup.name} setup)"
        first, second = setup.envelope
        labels = (command_label(first, setup.name), command_label(second, setup.name))
        plot_surface(stage / "sweep.png", omega, alpha, surface, label=f"{q.name} ({q.unit})",
                     title=title, labels=labels)  # fmt: skip
    info = {"quantity": q.name, "unit": q.unit, "setup": setup.name, "n_poses": surface.size,
            "min": float(np.min(surface)), "max": float(np.max(surface))}  # fmt: skip
    print_summary(args, sweep_summary(info, args.out))
    return 0
