"""``isp-jax export``: a saved calibration as a controller loads it (no JAX needed there).

A thin shell: the options -> :func:`isp_jax.workflows.export.run` ->
:func:`isp_jax.cli.options.finish`. Exit 3 when a node of the grid is not ``ok`` (the
folder is written; those rows say why).
"""

from __future__ import annotations

from isp_jax.cli.options import finish, options_of

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Export a saved calibration (model.json of isp-jax fit or sample, or a TPOINT .mod file)
for a controller: DIR/correction_table.csv (on a regular grid of the setup's two envelope
commands, default the measured envelope at --step-deg, one row per nominal pose: the
correction of each solved joint correction_<joint>_arcsec with <joint>_sd_arcsec, the
uncorrected readout error, extrapolated and status), DIR/coefficients.json (format
isp_jax.export: the sign convention 'sent = nominal + correction', the grid, the model's
terms and covariance, the largest bilinear interpolation error against the full model)
and DIR/evaluate_correction.py (numpy only: load(DIR).correction(first_deg, second_deg)).
Exit 3 when a node is not ok (extrapolated or not solved); the folder is written."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "export", help="export a calibration as a correction table a controller loads",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("model", metavar="MODEL", help="model.json or a TPOINT .mod file")
    parser.add_argument(
        "--grid", metavar="A0:A1:STEP,B0:B1:STEP", default=None,
        help="the grid of the two envelope commands (degrees, negative values as written: "
        "-40:40:20,-20:10:15); default the measured envelope",
    )  # fmt: skip
    parser.add_argument(
        "--step-deg", type=float, default=1.0,
        help="grid step over the measured envelope (degrees; default 1)",
    )  # fmt: skip
    parser.add_argument("--latitude-deg", type=float, default=0.0,
                        help="site latitude for an equatorial .mod file (degrees)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import export  # not at the top: --help imports every parser module

    return finish(args, export.run(**options_of(args)))
