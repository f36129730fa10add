"""``isp-jax predict``: a saved calibration's predicted error, with 68/95 % bands, at any poses.

A thin shell: :func:`isp_jax.apply.load_model` -> poses from a grid spec or a CSV
(:func:`isp_jax.apply.tables.pose_table`) -> :func:`isp_jax.apply.predict` -> one CSV row
per pose, written atomically. The rows of ``correct``'s output that it could not solve
come back with their status and empty predictions.
"""

from __future__ import annotations

import sys

import numpy as np

from isp_jax.cli.options import print_summary

__all__ = ["add_parser", "run", "prediction_table", "flag_column", "with_passed_rows"]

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
                        help="grid spec AZ0:AZ1:STEP,EL0:EL1:STEP (deg; write --grid=SPEC when "
                        "it starts with '-') or 'paper', or a CSV file with <command>_deg "
                        "columns")  # fmt: skip
    parser.add_argument("--method", choices=("auto", "linear", "draws"), default="auto",
                        help="bands by linear propagation of the covariance or from the "
                        "posterior draws (auto: draws when the model has them)")  # fmt: skip
    parser.add_argument("--latitude-deg", type=float, default=None,
                        help="site latitude for an equatorial .mod file (degrees; such a "
                        "model needs it)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV")
    parser.set_defaults(func=run)
    return parser


def flag_column(values, shape) -> np.ndarray:
    """``true``/``false`` text cells, all empty when ``values`` is None (not known)."""
    if values is None:
        return np.full(shape, "", dtype=object)
    return np.where(np.asarray(values, bool), "true", "false").astype(object)


def prediction_table(model, commands, *, method="auto") -> tuple[dict, str | None]:
    """The predict CSV columns at ``commands``; and a note when no bands could be given."""
    from isp_jax.apply import extent
    from isp_jax.apply.prediction import predict
    from isp_jax.errors import InputError

    note = None
    try:
        pred = predict(model, commands, uncertainty=True, method=method)
    except InputError as exc:
        if model.covariance is not None or model.draws is not None:
            raise
        pred, note = predict(model, commands), f"no bands: {exc}"
    if model.draws is not None and pred.method == "linear" and method == "auto":
        note = (f"bands by linear propagation of the covariance: the model's "
                f"{len(model.draws)} posterior draws are too few for percentile bands")  # fmt: skip
    table = {f"{c}_deg": np.degrees(v) for c, v in pred.commands.items()}
    table |= {
        "predicted_az_deg": np.degrees(pred.readout_az),
        "predicted_el_deg": np.degrees(pred.readout_el),
        "error_az_arcsec": pred.error_az,
        "error_el_arcsec": pred.error_el,
    }
    nan = np.full(pred.error_az.shape, np.nan)
    for level in ("95", "68"):
        for ch in ("az", "el"):
            for side in ("lo", "hi"):
                band = pred.bands[ch][f"{side}{level}"] if pred.bands else nan
                table[f"error_{ch}_{side}{level}"] = band
    shape = pred.error_az.shape
    table["extrapolated"] = flag_column(extent.extrapolated(model, pred.commands), shape)
    table["in_field"] = flag_column(extent.in_field(model, pred.readout_az, pred.readout_el), shape)
    return table, note


def with_passed_rows(table: dict, poses) -> dict:
    """``table`` (of the predicted rows of ``poses``, a
    :class:`~isp_jax.apply.tables.PoseTable`) over every row: the commands as given, the
    other cells empty in the rows not predicted; ``status`` last when the input had one."""
    rows = poses.predicted
    out = {}
    for name, values in table.items():
        command = name.removesuffix("_deg")
        if name.endswith("_deg") and command in poses.commands:
            out[name] = np.degrees(poses.commands[command])
            continue
        values = np.asarray(values)
        full = np.full(rows.shape, "" if values.dtype == object else np.nan, dtype=values.dtype)
        full[rows] = values
        out[name] = full
    if poses.status is not None:
        out["status"] = poses.status
    return out


def _summary(args, model, table: dict, notes: list[str], rows) -> None:
    from isp_jax.report.summary import table_summary

    n = int(np.sum(rows))
    worst = float(np.max(np.hypot(table["error_az_arcsec"], table["error_el_arcsec"])[rows]))
    bands = ("error_az_lo95", "error_az_hi95", "error_el_lo95", "error_el_hi95")
    edges = np.abs([np.ravel(table[name])[rows] for name in bands])
    widest = float(np.max(edges)) if np.all(np.isfinite(edges)) else None
    stats = [
        {"label": "poses", "value": n, "unit": ""},
        {"label": "largest |predicted error|", "value": worst, "unit": "arcsec"},
        {"label": "largest |edge of the 95% band|", "value": widest, "unit": "arcsec"},
    ]
    headline = f"{model.kind} model {args.model} predicted at {n} poses ({args.grid})"
    print_summary(args, table_summary("predict", headline, stats, args.out, notes=notes))


def run(args) -> int:
    from isp_jax.apply.model import load_model
    from isp_jax.apply.residuals import write_residuals
    from isp_jax.apply.tables import pose_table
    from isp_jax.errors import InputError

    model = load_model(args.model, latitude_deg=args.latitude_deg)
    poses = pose_table(model, args.grid)
    rows = poses.predicted
    if not np.any(rows):
        raise InputError(f"no row has solved commands to predict at (every status is one of "
                         f"correct's unsolved: {', '.join(sorted(set(poses.status)))})",
                         path=args.grid)  # fmt: skip
    commands = {k: v[rows] for k, v in poses.commands.items()}
    table, note = prediction_table(model, commands, method=args.method)
    table = with_passed_rows(table, poses)
    if note:
        print(f"isp-jax predict: {note}", file=sys.stderr)
    comments = (f"isp-jax predict {args.model} --grid {args.grid}",
                "errors and bands in arcsec; angles in degrees")  # fmt: skip
    write_residuals(args.out, {k: np.ravel(v) for k, v in table.items()}, comments)
    n = int(np.sum(rows))
    flags = {"outside the measured envelope": np.ravel(table["extrapolated"]) == "true",
             "outside the instrument's field": np.ravel(table["in_field"]) == "false"}  # fmt: skip
    notes = [note] if note else []
    if not np.all(rows):
        kinds = ", ".join(sorted(set(poses.status[~rows])))
        notes.append(f"{int(np.sum(~rows))} of {rows.size} rows passed through without a "
                     f"prediction: correct did not solve them (status {kinds})")  # fmt: skip
    notes += [f"{int(hit.sum())} of {n} poses {what} (see the 'extrapolated' and "
              "'in_field' columns)" for what, hit in flags.items() if hit.any()]  # fmt: skip
    if not np.any(np.ravel(table["extrapolated"])[rows] != ""):
        notes.append("the model records no measured envelope: 'extrapolated' is empty")
    if model.statistics.get("covariance_note"):  # a .mod file: the bands lack correlations
        notes.append(model.statistics["covariance_note"])
    _summary(args, model, table, notes, rows)
    return 0
