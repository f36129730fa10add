"""``isp-jax validate``: leave-one-night-out validation of pointing models over many nights.

A thin shell over :func:`isp_jax.selection.nights.validate_nights`: the nights are read
(:func:`isp_jax.data.load_input`), each is held out in turn, the models made without it
are refreshed on its first K stars and scored on the others; the table is printed and
written atomically as JSON.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parser", "run", "table"]

#: the hierarchical model's default noise (:data:`isp_jax.selection.hierarchical.DEFAULT_NOISE`,
#: not imported here so that ``--help`` stays light)
DEFAULT_NOISE = "shared"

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
        "--noise", choices=("per-night", "shared"), default=None,
        help="the hierarchical model's noise: each night its own, drawn from a population "
             "learned from the nights (per-night), or one for all nights (shared); default "
             f"{DEFAULT_NOISE}",
    )  # fmt: skip
    parser.add_argument(
        "--max-steps", type=int, default=None, metavar="N",
        help="the bound on each hierarchical chain: it is lengthened from 8000 steps until "
             "its diagnostics pass (50 autocorrelation times, split R-hat), up to N steps "
             "(default 4 x 8000); a chain still failing is NOT TRUSTED (exit 3)",
    )  # fmt: skip
    parser.add_argument("--format", default=None, help="input format (default: by content)")
    parser.add_argument("--out", required=True, metavar="FILE.json", help="output JSON")
    parser.set_defaults(func=run)
    return parser


def table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table (columns as wide as their longest label)."""
    wide_held = max([len("held out"), *(len(r["held_out"]) for r in rows)])
    wide_model = max([len("model"), *(len(_model_label(r)) for r in rows)])
    lines = [f"{'held out':>{wide_held}s} {'model':>{wide_model}s} stars RMS (arcsec)   68 %"
             "   95 %"]  # fmt: skip
    for r in rows:
        lines.append(
            f"{r['held_out']:>{wide_held}s} {_model_label(r):>{wide_model}s} {r['n_stars']:5d} "
            f"{r['rms_arcsec']:12.3f} {r['inside_68']:6.2f} {r['inside_95']:6.2f}"
            + ("  (not converged)" if r.get("converged") is False else "")
        )
    return "\n".join(lines)


def _model_label(row: dict) -> str:
    return f"{row['model']} ({row['chosen']})" if "chosen" in row else row["model"]


def run(args) -> int:
    from isp_jax.data import Grid, load_input
    from isp_jax.errors import InputError
    from isp_jax.outputs import atomic_write_json
    from isp_jax.selection.nights import HIERARCHICAL_STEPS, summarise, validate_nights

    if Path(args.out).is_dir():
        raise InputError("--out must be a file (JSON), not a folder", path=args.out)
    runs = []
    for path in args.nights:
        source = load_input(path, args.format, setup="altaz")
        if isinstance(source, Grid):
            raise InputError("validate takes pointing runs (TPOINT or MMT logs), not grids",
                             path=path)  # fmt: skip
        runs.append(source)
    labels = [Path(p).stem for p in args.nights]
    if len(set(labels)) != len(labels):
        labels = [str(p) for p in args.nights]
    if args.max_steps is not None and args.max_steps < HIERARCHICAL_STEPS:
        raise InputError(f"--max-steps must be at least {HIERARCHICAL_STEPS} (the chain's "
                         f"first length), got {args.max_steps}")  # fmt: skip
    rows = validate_nights(runs, refresh=args.refresh, terms=args.terms,
                           per_night=args.per_night, labels=labels,
                           hierarchical=not args.no_hierarchical, noise=args.noise,
                           max_steps=args.max_steps)  # fmt: skip
    means = summarise(rows)
    atomic_write_json(args.out, {"refresh_stars": args.refresh, "terms": args.terms,
                                 "per_night": args.per_night, "nights": list(args.nights),
                                 "noise": args.noise, "rows": rows, "summary": means})  # fmt: skip
    from isp_jax.cli.options import print_summary, say
    from isp_jax.report.summary import table_summary

    say(args, table(rows))
    stats = []
    for m in means:
        if m["rms_arcsec"] is None:
            continue
        stats += [{"label": f"{m['model']}: RMS", "value": m["rms_arcsec"], "unit": "arcsec"},
                  {"label": f"{m['model']}: inside 68 %", "value": m["inside_68"], "unit": ""},
                  {"label": f"{m['model']}: inside 95 %", "value": m["inside_95"],
                   "unit": ""}]  # fmt: skip
    headline = (f"leave-one-night-out over {len(runs)} nights, refreshed from the first "
                f"{args.refresh} stars; mean over held-out nights:")  # fmt: skip
    unsure = [r["held_out"] for r in rows if r.get("converged") is False]
    notes = [f"written: {args.out}"]
    if unsure:
        notes.insert(0, "NOT TRUSTED: the hierarchical chain did not converge (within "
                        "--max-steps) for " + ", ".join(unsure)
                        + "; left out of the means")  # fmt: skip
    print_summary(args, table_summary("validate", headline, stats, notes=notes))
    if unsure:
        from isp_jax.errors import NotConvergedError

        raise NotConvergedError(f"{notes[0]}; the table is written to {args.out}")
    return 0
