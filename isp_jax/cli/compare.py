"""``isp-jax compare``: two calibrations of one gimbal, the drift of each term in sigma.

A thin shell over :func:`isp_jax.workflows.compare.run` (two calibrations loaded, the
drift of each term): a table on stdout and, with ``--out``, the JSON of the comparison
(:func:`isp_jax.cli.options.finish`). Exit 3 when the verdict is not ``holds``.
"""

from __future__ import annotations

from isp_jax import workflows  # light: each workflow loads on first use (--help stays fast)
from isp_jax.cli.options import finish

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Compare two calibrations of the same instrument (model.json of isp-jax fit or sample, or
TPOINT .mod files): for every term the drift (B minus A, arcsec), its sigma from both
covariances (the two calibrations independent) and the drift in sigma, then a joint
chi-square test at the 1 % level: holds (no drift beyond the uncertainty), recalibrate
(the terms moved; those beyond 3 sigma named) or undetermined (no covariance, different
models). --out FILE.json writes the comparison. Exit 3 when the verdict is not holds."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "compare", help="the drift between two calibrations, with a recalibration verdict",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("baseline", metavar="A", help="the earlier model.json or .mod file")
    parser.add_argument("current", metavar="B", help="the later model.json or .mod file")
    parser.add_argument("--out", metavar="FILE.json", default=None, help="write the comparison")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    return finish(args, workflows.compare.run(args.baseline, args.current))
