"""``isp-jax export``: a saved calibration as a controller loads it (no JAX needed there).

A thin shell: :func:`isp_jax.apply.load_model` -> the grid (:func:`isp_jax.export.grid_axes`)
-> :func:`isp_jax.export.correction_table` -> the folder of
:func:`isp_jax.export.write_export`, staged by :func:`isp_jax.outputs.staged_output_dir`.
Exit 3 when a node of the grid is not ``ok`` (the folder is written; those rows say why).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from isp_jax.cli.options import print_summary
from isp_jax.errors import InputError, NotConvergedError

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
    from isp_jax.apply.model import load_model
    from isp_jax.export.table import correction_table, grid_axes, write_export
    from isp_jax.outputs import staged_output_dir

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError("--out must be a folder; this is a file", path=args.out)
    model = load_model(args.model, latitude_deg=args.latitude_deg)
    axes = grid_axes(model, args.grid, args.step_deg)
    table = correction_table(model, axes)
    with staged_output_dir(args.out) as stage:
        write_export(stage, model, table)
    n, bad = table.status.size, int(np.sum(table.status != "ok"))
    worst = max(table.interpolation_error.values())
    from isp_jax.report.summary import table_summary

    (a, b) = axes
    headline = (f"exported {n} nodes ({table.names[0]} {a[0]:g}:{a[-1]:g}:{a[1] - a[0]:g}, "
                f"{table.names[1]} {b[0]:g}:{b[-1]:g}:{b[1] - b[0]:g} deg)")  # fmt: skip
    stats = [{"label": "nodes", "value": int(n), "unit": ""},
             {"label": "nodes not ok", "value": bad, "unit": ""},
             {"label": "largest interpolation error", "value": float(worst),
              "unit": "arcsec"}]  # fmt: skip
    kinds = ", ".join(f"{int(np.sum(table.status == s))} {s}"
                      for s in np.unique(table.status) if s != "ok")  # fmt: skip
    notes = [f"{bad} of {n} nodes not ok ({kinds}); see 'status'"] if bad else []
    print_summary(args, table_summary("export", headline, stats, args.out, notes=notes))
    if bad:
        raise NotConvergedError(f"{bad} nodes not ok; folder written to {args.out}")
    return 0
