"""``isp-jax apply``: check a saved calibration on a grid or a TPOINT run, without refitting.

A thin shell: :func:`isp_jax.apply.load_model` -> :func:`isp_jax.data.load_input` ->
:func:`isp_jax.apply.residuals.evaluate` (and, with ``--baseline``,
:func:`isp_jax.apply.drift.compare`) -> the folder of
:func:`isp_jax.report.apply_report.write_apply_outputs`, staged by
:func:`isp_jax.outputs.staged_output_dir`. Exit 3 when the drift verdict is not ``holds``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from isp_jax.cli.options import add_format_option, print_summary, say
from isp_jax.errors import InputError, NotTrustedError

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Check a saved calibration (DIR/model.json of isp-jax fit or sample, or a TPOINT .mod
file) on a measured grid or a TPOINT run without refitting. Writes DIR/residuals.csv
(one row per pose or star: commands, observed and predicted readout, residuals in
arcsec, weight, flags), DIR/apply.json (the 'residuals' statistics block of fit.json,
before and after the correction; for runs also sky_rms_arcsec and popn_sd_arcsec), the
figures (the residual maps of the saved model and of the ideal gimbal) and
DIR/report.md and report.html, with the forecast check (apply.json 'check'): the night's
residuals against the model's predictive distribution, C = J Sigma J^T + sigma^2 I (its
terms' covariance and the noise it carries), by Q = r^T C^-1 r against chi2(n) (noise
given), F(n, dof) (noise estimated with dof degrees of freedom) or the mixture over a
many-night model's lognormal noise; one-sided at false-alarm rate --alpha (default
0.01): holds, recalibrate (the night scatters more than forecast: observed against
predicted RMS and the p-value) or undetermined (the model carries no noise). With
--baseline MODEL (an earlier calibration) it adds the drift of every term in sigma and
a verdict, holds, recalibrate or undetermined (apply.json 'drift'). Exit 3 when the
check says recalibrate or the drift verdict is not holds (the folder is written)."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "apply", help="check a saved calibration on a grid or a TPOINT run",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("model", metavar="MODEL", help="model.json or a TPOINT .mod file")
    parser.add_argument("data", metavar="GRID.csv|RUN.dat", help="a measured grid or TPOINT run")
    add_format_option(parser)
    parser.add_argument("--baseline", metavar="MODEL", default=None,
                        help="an earlier calibration of the same instrument: the drift of "
                        "each term in sigma and a recalibration verdict")  # fmt: skip
    parser.add_argument("--alpha", type=float, default=None, metavar="P",
                        help="false-alarm rate of the forecast check: the probability that "
                        "a night as good as the model claims is called recalibrate "
                        "(default 0.01)")  # fmt: skip
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run)
    return parser


def _run_latitude(args) -> float | None:
    """The site latitude of a TPOINT run (what an equatorial ``.mod`` model needs); None
    for a model.json (it stores its own) or a grid."""
    from isp_jax.data import load_input

    if Path(args.model).suffix.lower() == ".json":
        return None
    try:
        source = load_input(args.data, args.format)
    except InputError:
        return None  # read again below with the model's setup, and reported there
    return None if source.source_kind == "grid" else source.site.get("latitude_deg")


def check_alpha(alpha: float | None) -> float:
    """``--alpha``: a false-alarm rate strictly between 0 and 1 (default 0.01)."""
    from isp_jax.apply.forecast import ALPHA

    if alpha is None:
        return ALPHA
    if not 0.0 < alpha < 1.0:
        raise InputError(f"--alpha must be a false-alarm rate between 0 and 1, got {alpha:g}")
    return float(alpha)


def run(args) -> int:
    from isp_jax.apply.drift import compare
    from isp_jax.apply.model import load_model
    from isp_jax.apply.residuals import evaluate
    from isp_jax.data import load_input
    from isp_jax.outputs import staged_output_dir
    from isp_jax.report.apply_report import write_apply_outputs

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise InputError("--out must be a folder; this is a file", path=args.out)
    alpha = check_alpha(args.alpha)
    model = load_model(args.model, latitude_deg=_run_latitude(args))
    baseline = None if args.baseline is None else load_model(args.baseline)
    setup = model.setup if model.setup is not None else "paper"
    source = load_input(args.data, args.format, setup=setup)
    evaluation = evaluate(model, source)
    drift = None if baseline is None else compare(baseline, model)
    header = {"model": str(args.model), "kind": model.kind, "source": str(args.data),
              "n_free": len(model.names)}  # fmt: skip
    if baseline is not None:
        header["baseline"] = str(args.baseline)
    with staged_output_dir(args.out) as stage:
        out = write_apply_outputs(stage, model=model, source=source, evaluation=evaluation,
                                  header=header, drift=drift, alpha=alpha)  # fmt: skip
    if "constant_offset" in evaluation.statistics:
        from isp_jax.pointing.offsets import offset_warning

        warning = offset_warning(evaluation.statistics["constant_offset"])
        if warning:
            print(warning, file=sys.stderr)
    from isp_jax.report.summary import apply_summary

    print_summary(args, apply_summary(out, args.out))
    check = out["check"]
    say(args, f"check: {check['verdict']} ({check['reason']})")
    note = model.statistics.get("covariance_note")
    if note:
        say(args, f"note: {note}")
    if drift is not None:
        say(args, f"drift against {args.baseline}: {drift.verdict} ({drift.reason})")
    failed = [f"check recalibrate, {check['reason']}"] if check["verdict"] == "recalibrate" else []
    failed += [f"drift {drift.verdict}"] if drift is not None and drift.verdict != "holds" else []
    if failed:
        raise NotTrustedError(f"the calibration does not hold: {'; '.join(failed)}; see "
                              f"{args.out}/report.md")  # fmt: skip
    return 0
