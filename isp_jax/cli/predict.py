"""``isp-jax predict``: a saved calibration's predicted error, with 68/95 % bands, at any poses.

A thin shell: the options -> :func:`isp_jax.workflows.predict.run` ->
:func:`isp_jax.cli.options.finish` (one CSV row per pose, written atomically; the summary).
"""

from __future__ import annotations

from isp_jax.cli.options import finish, options_of

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Predict the readout and the readout error of a saved calibration (DIR/model.json of
isp-jax fit or sample, or a TPOINT .mod file) at the poses of a grid spec
(AZ0:AZ1:STEP,EL0:EL1:STEP in degrees over the setup's envelope commands, or 'paper')
or of a CSV file with <command>_deg columns. Writes one row per pose: the commands
(<command>_deg), predicted_az_deg, predicted_el_deg, error_az_arcsec, error_el_arcsec
(the predicted readout minus the readout of the same setup without errors), the
bands error_{az,el}_{lo,hi}{95,68} (arcsec), from the covariance by linear propagation
or from the posterior draws, and two flags: extrapolated (true where the pose leaves
the envelope the model was measured over; empty when the model records none) and
in_field (true where the predicted readout lies in the instrument's field: the
autocollimator's +-5 deg, a telescope's sky above the horizon). The bands are those of
the calibration, not of a new measurement (add the readout noise for that). The output
of isp-jax correct is a valid --grid CSV: every row comes back with correct's status,
the rows it could not solve (no_solution, invalid_target: empty commands) with empty
predictions."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "predict", help="predict a saved calibration's error, with bands, at any poses",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("model", metavar="MODEL", help="model.json or a TPOINT .mod file")
    parser.add_argument("--grid", required=True, metavar="SPEC|CSV",
                        help="grid spec AZ0:AZ1:STEP,EL0:EL1:STEP (deg, negative values as "
                        "written: -40:40:20,-20:10:15) or 'paper', or a CSV file with "
                        "<command>_deg columns")  # fmt: skip
    parser.add_argument("--method", choices=("auto", "linear", "draws"), default="auto",
                        help="bands by linear propagation of the covariance or from the "
                        "posterior draws (auto: draws when the model has them)")  # fmt: skip
    parser.add_argument("--latitude-deg", type=float, default=None,
                        help="site latitude for an equatorial .mod file (degrees; such a "
                        "model needs it)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import predict  # not at the top: --help imports every parser module

    return finish(args, predict.run(**options_of(args)))
