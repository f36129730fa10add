"""``isp-jax compare``: two calibrations of one gimbal, the drift of each term in sigma.

A thin shell: :func:`isp_jax.apply.load_model` twice -> :func:`isp_jax.apply.drift.compare`
-> a table on stdout and, with ``--out``, the JSON of the comparison. Exit 3 when the
verdict is not ``holds``.
"""

from __future__ import annotations

from isp_jax.cli.options import print_summary
from isp_jax.errors import NotTrustedError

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
    from isp_jax.apply.drift import compare
    from isp_jax.apply.model import load_model
    from isp_jax.outputs import atomic_write_json
    from isp_jax.report.summary import table_summary

    drift = compare(load_model(args.baseline), load_model(args.current))
    stats = []  # the one drift table: a row per term (A, B and sigma in its label)
    for n, b, c, d, s, z in zip(drift.names, drift.baseline, drift.current, drift.drift,
                                drift.sigma, drift.z, strict=True):  # fmt: skip
        if b or c:
            label = f"{n} drift (A {b:.3f}, B {c:.3f}, sigma {s:.3f}, z {z:+.2f})"
            stats.append({"label": label, "value": float(d), "unit": "arcsec"})
    if args.out is not None:
        atomic_write_json(args.out, {"baseline": args.baseline, "current": args.current}
                          | drift.to_json())  # fmt: skip
    headline = f"{args.current} against {args.baseline}: drift verdict {drift.verdict}"
    print_summary(args, table_summary("compare", headline, stats, notes=[drift.reason]))
    if drift.verdict != "holds":
        raise NotTrustedError(f"drift verdict {drift.verdict}: {drift.reason}")
    return 0
