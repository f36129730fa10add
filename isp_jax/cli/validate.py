"""``isp-jax validate``: leave-one-night-out validation of pointing models over many nights.

A thin shell over :func:`isp_jax.workflows.validate.run`: the nights are read, each is
held out in turn, the models made without it are refreshed on its first K stars and
scored on the others; the table is printed and written atomically as JSON
(:func:`isp_jax.cli.options.finish`).
"""

from __future__ import annotations

from isp_jax import workflows  # light: each workflow loads on first use (--help stays fast)
from isp_jax.cli.options import finish, say

__all__ = ["add_parser", "run"]

#: the hierarchical model's default noise (:data:`isp_jax.selection.hierarchical.DEFAULT_NOISE`,
#: not imported here so that ``--help`` stays light)
DEFAULT_NOISE = "shared"
#: a hierarchical chain's first length and its bound (:data:`isp_jax.selection.nights.
#: HIERARCHICAL_STEPS`, ``HIERARCHICAL_MAX_STEPS``; copied for the same reason, tested equal)
HIERARCHICAL_STEPS, HIERARCHICAL_MAX_STEPS = 2000, 32000

DESCRIPTION = """\
Leave-one-night-out validation of pointing models: for each held-out night, every model
made without it (each other night's own fit of the --terms, and the pooled fit of all the
other nights: shared terms plus the --per-night terms of each night) has its per-night
terms refitted on the night's first K stars (--refresh K, file order), the other terms
held, and predicts the night's remaining stars; the single night carried
in the summary is the one chosen on the training nights alone (its model carried to each
other training night: least mean RMS); the hierarchical model of the other nights
(isp-jax sample A.dat B.dat ...: each night's terms drawn from a population) takes the K
stars as one more night, so all the new night's terms and its noise are refreshed with
shrinkage (--no-hierarchical skips it). Printed and written to --out (JSON): the on-sky RMS
of those stars and the fraction of their residuals inside the predicted 68 % and 95 %
bands (the night's own noise, estimated from its K refresh stars, integrated over its
uncertainty, plus the refreshed and carried terms' uncertainty), per night and model, and
the means over held-out nights. Exit 2 on bad input (nothing written), 3 when a
hierarchical chain did not converge within --max-steps (the table is written, its rows say
"converged": false and the means leave them out, naming them)."""


def add_parser(subparsers):
    parser = subparsers.add_parser(
        "validate", help="leave-one-night-out validation of pointing models over many nights",
        description=DESCRIPTION,
    )  # fmt: skip
    parser.add_argument("nights", nargs="+", metavar="NIGHT", help="TPOINT runs or MMT logs")
    parser.add_argument("--refresh", type=int, default=5, metavar="K",
                        help="stars of the held-out night used to refresh (default 5)")  # fmt: skip
    parser.add_argument(
        "--terms",
        metavar="IA,IE,...",
        help="the model's TPOINT terms (default the mount's standard terms)",
    )
    parser.add_argument(
        "--per-night",
        default="IA,IE",
        metavar="IA,IE,...",
        help="terms fitted per night and refreshed (default IA,IE)",
    )
    parser.add_argument(
        "--no-hierarchical", action="store_true",
        help="skip the hierarchical model (sampled once per held-out night: the slow row)",
    )  # fmt: skip
    parser.add_argument(
        "--noise", choices=("per-night", "shared", "auto"), default=None,
        help="the hierarchical model's noise: each night its own, drawn from a population "
             "learned from the nights, the held-out night's a draw of it (per-night: its "
             "refresh stars cannot tell it), one for all nights (shared), or per held-out "
             "night the one of the two of larger evidence on its training nights alone "
             f"(auto; the row's noise_model says which); default {DEFAULT_NOISE}",
    )  # fmt: skip
    parser.add_argument(
        "--max-steps", type=int, default=None, metavar="N",
        help=f"the bound on each hierarchical chain: it is lengthened from {HIERARCHICAL_STEPS} "
             "steps until its diagnostics pass (50 autocorrelation times, split R-hat), up to N "
             f"steps (default {HIERARCHICAL_MAX_STEPS}); a chain still failing is NOT TRUSTED "
             "(exit 3)",
    )  # fmt: skip
    parser.add_argument("--format", default=None, help="input format (default: by content)")
    parser.add_argument("--out", required=True, metavar="FILE.json", help="output JSON")
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    result = workflows.validate.run(
        args.nights, refresh=args.refresh, terms=args.terms, per_night=args.per_night,
        hierarchical=not args.no_hierarchical, noise=args.noise, max_steps=args.max_steps,
        format=args.format,
    )  # fmt: skip
    say(args, workflows.validate.table(result.rows))
    return finish(args, result)
