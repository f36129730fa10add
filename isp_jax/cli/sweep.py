"""``isp-jax sweep``: a surface over the turntable pose (Ω, α), written as npz + PNG.

A thin shell: the options -> :func:`isp_jax.workflows.sweep.run` ->
:func:`isp_jax.cli.options.finish`; the folder is replaced whole (nothing is left behind
if the run fails or is interrupted).
"""

from __future__ import annotations

import argparse

from isp_jax.cli.options import add_setup_option, finish, options_of

__all__ = ["add_parser", "run"]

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
    # the quantities' registry imports JAX: only when this command's parser is built
    from isp_jax.sweep import QUANTITIES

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
        help="points per compiled chunk, bounds memory (integer >= 1; default the "
        f"quantity's: {', '.join(f'{q.name} {q.chunk}' for q in QUANTITIES.values())})",
    )  # fmt: skip
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import sweep  # not at the top: --help imports every parser module

    return finish(args, sweep.run(**options_of(args)))
