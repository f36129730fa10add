"""``isp-jax apply``: check a saved calibration on a grid or a TPOINT run, without refitting.

A thin shell: the options -> :func:`isp_jax.workflows.apply.run` ->
:func:`isp_jax.cli.options.finish` (the folder, the summary and the check's verdict; exit 3
when the check says recalibrate or the drift verdict is not ``holds``).
"""

from __future__ import annotations

from isp_jax.cli.options import add_format_option, finish, options_of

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


def run(args) -> int:
    from isp_jax.workflows import apply  # not at the top: --help imports every parser module

    return finish(args, apply.run(**options_of(args)))
