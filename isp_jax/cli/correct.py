"""``isp-jax correct``: the commands that make the calibrated gimbal read given targets.

A thin shell: :func:`isp_jax.apply.load_model` -> the targets CSV
(:func:`isp_jax.apply.tables.read_angle_table`) -> :func:`isp_jax.apply.correct` -> the
targets with the solved commands, the miss and a status per row. Exit 3 when a target
could not be reached (the table is written; those rows say why); ``extrapolated`` rows are
reached, a warning.
"""

from __future__ import annotations

import sys

import numpy as np

from isp_jax.cli.options import print_summary
from isp_jax.errors import InputError, NotConvergedError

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


def _summary(args, corr, bad: int) -> None:
    from isp_jax.report.summary import table_summary

    ok = np.isin(corr.status, REACHED)
    miss = np.hypot(corr.miss_az, corr.miss_el)[ok]
    stats = [{"label": "targets solved", "value": int(corr.status.size - bad), "unit": ""},
             {"label": "of which extrapolated (a warning)",
              "value": int(np.sum(corr.status == "extrapolated")), "unit": ""},
             {"label": "targets not reached", "value": bad, "unit": ""},
             {"label": "largest miss of a solved target",
              "value": float(np.max(miss)) if miss.size else None, "unit": "arcsec"}]  # fmt: skip
    headline = f"{corr.status.size} targets, solved for {', '.join(corr.solved)}"
    print_summary(args, table_summary("correct", headline, stats, args.out))


def run(args) -> int:
    from isp_jax.apply.model import load_model
    from isp_jax.apply.residuals import write_residuals
    from isp_jax.apply.tables import read_angle_table
    from isp_jax.cli.predict import flag_column

    model = load_model(args.model, latitude_deg=args.latitude_deg)
    table = read_angle_table(args.targets)
    missing = [c for c in ("target_az", "target_el") if c not in table]
    if missing:
        raise InputError(f"missing column {missing[0]}_deg", path=args.targets)
    given = {k: v for k, v in table.items() if k in model.commands}
    corr = model.correct(table["target_az"], table["target_el"], given)
    out = {"target_az_deg": np.degrees(table["target_az"]),
           "target_el_deg": np.degrees(table["target_el"])}  # fmt: skip
    out |= {f"{c}_deg": np.degrees(v) for c, v in corr.commands.items()}
    shape = corr.status.shape
    for name in corr.solved:
        out[f"{name}_sd_arcsec"] = np.full(shape, np.nan) if corr.sd is None else corr.sd[name]
    out |= {"miss_az_arcsec": corr.miss_az, "miss_el_arcsec": corr.miss_el}
    comments = (
        f"isp-jax correct {args.model} --targets {args.targets}",
        f"solved: {', '.join(corr.solved)}; status per row; sd from the covariance",
    )
    text_table = out | {
        "extrapolated": flag_column(corr.extrapolated, shape),
        "in_field": flag_column(corr.in_field, shape),
        "status": corr.status,
    }
    write_residuals(args.out, text_table, comments)
    failed = ~np.isin(corr.status, REACHED)
    bad = int(np.sum(failed))
    _summary(args, corr, bad)
    warned = np.flatnonzero(corr.status == "extrapolated")
    if warned.size:
        print(f"isp-jax correct: warning: {warned.size} solved targets outside the measured "
              f"envelope or the field (rows {_rows(warned)}): the model is not known there; "
              "see 'extrapolated' and 'in_field'", file=sys.stderr)  # fmt: skip
    if bad:
        print(f"isp-jax correct: {bad} targets not reached (rows {_rows(np.flatnonzero(failed))});"
              " see 'status'", file=sys.stderr)  # fmt: skip
        raise NotConvergedError(f"{bad} targets not reached; table written to {args.out}")
    return 0


#: the statuses of a reached target: exit 0
REACHED = ("ok", "extrapolated")


def _rows(index) -> str:
    shown = ", ".join(str(i + 1) for i in index[:10])
    return shown + (f", ... ({len(index)} in all)" if len(index) > 10 else "")
