"""``isp-jax correct``: the commands that make the calibrated gimbal read given targets.

A thin shell: the options -> :func:`isp_jax.workflows.correct.run` ->
:func:`isp_jax.cli.options.finish` (the table, the summary, the warnings). Exit 3 when a
target could not be reached (the table is written; those rows say why); ``extrapolated``
rows are reached, a warning.
"""

from __future__ import annotations

from isp_jax.cli.options import finish, options_of

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Correction table: solve the commands of the last two joints (the paper setup: the
platform's, given the turntable's; an alt-az mount: both axes) so that the calibrated
gimbal reads each target. The targets CSV gives target_az_deg, target_el_deg and the
<command>_deg of every other joint. The output adds the solved <command>_deg, their
standard deviations <command>_sd_arcsec (the model's covariance propagated; empty
without one), the miss (miss_az_arcsec, miss_el_arcsec), the flags extrapolated (the
pose leaves the envelope the model was measured over; empty when the model records
none) and in_field (the target lies in the instrument's field), and a status per row:
ok, extrapolated (outside the measured envelope or the field: the model is not known
there), out_of_range (outside the joint's range), no_solution (Newton did not converge:
singular or unreachable) or invalid_target. The envelope is judged on the nominal
commands (the given ones and the solved joints' ideal-gimbal commands: the paper
platform's -turntable), the space the grid was measured in, with a 0.5 deg margin.
extrapolated is a warning: the target is reached. Exit 0 when every target is reached
(ok or extrapolated; the extrapolated rows are named on stderr), 3 when a row is
out_of_range, no_solution or invalid_target (the table is written). The output is a
valid --grid CSV of isp-jax predict."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "correct", help="solve the commands that reach given targets (the inverse)",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("model", metavar="MODEL", help="model.json or a TPOINT .mod file")
    parser.add_argument("--targets", required=True, metavar="FILE.csv",
                        help="target_az_deg, target_el_deg, the given <command>_deg")  # fmt: skip
    parser.add_argument("--latitude-deg", type=float, default=None,
                        help="site latitude for an equatorial .mod file (degrees; such a "
                        "model needs it)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    from isp_jax.workflows import correct  # not at the top: --help imports every parser module

    return finish(args, correct.run(**options_of(args)))
