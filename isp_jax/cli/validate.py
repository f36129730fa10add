"""``isp-jax validate``: leave-one-night-out validation of pointing models over many nights.

A thin shell over :func:`isp_jax.selection.nights.validate_nights`: the nights are read
(:func:`isp_jax.data.load_input`), each is held out in turn, the models made without it
are refreshed on its first K stars and scored on the others; the table is printed and
written atomically as JSON.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parser", "run"]

DESCRIPTION = """\
Leave-one-night-out validation of pointing models: for each held-out night, every model
made without it (each other night's own fit of the --terms, and the pooled fit of all the
other nights: shared terms plus the --per-night terms of each night) has its per-night
terms refitted on the night's first K stars (--refresh K, file order), the other terms
held, and predicts the night's remaining stars; the hierarchical model of the other
nights (isp-jax sample A.dat B.dat ...: each night's terms drawn from a population) takes
the K stars as one more night, so all the new night's terms are refreshed with shrinkage
(--no-hierarchical skips it). Printed and written to --out (JSON): the
on-sky RMS of those stars and the fraction of their residuals inside the predicted 68 % and
95 % bands (noise plus the refreshed and carried terms' uncertainty), per night and model,
and the means over held-out nights. Exit 2 on bad input (nothing written), 3 when a
hierarchical chain did not converge (the table is written, its rows say "converged":
false)."""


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
    parser.add_argument("--format", default=None, help="input format (default: by content)")
    parser.add_argument("--out", required=True, metavar="FILE.json", help="output JSON")
    parser.set_defaults(func=run)
    return parser


def summary(rows: list[dict]) -> list[dict]:
    """The mean RMS and band coverage of each model over the held-out nights."""
    import numpy as np

    out = []
    single = [r for r in rows if r["model"].startswith("night ")]
    by_night = {}
    for r in single:
        by_night.setdefault(r["held_out"], []).append(r)
    for label, pick in (("single night carried (mean)", np.mean), ("best single night", min)):
        if by_night:
            chosen = [{k: pick([r[k] for r in rs]) if label.endswith("(mean)") else
                       min(rs, key=lambda r: r["rms_arcsec"])[k]
                       for k in ("rms_arcsec", "inside_68", "inside_95")}
                      for rs in by_night.values()]  # fmt: skip
            out.append({"model": label, "n_nights": len(chosen),
                        **{k: float(np.mean([c[k] for c in chosen]))
                           for k in ("rms_arcsec", "inside_68", "inside_95")}})  # fmt: skip
    for model in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == model]
        out.append({"model": model, "n_nights": len(mine),
                    **{k: float(np.mean([r[k] for r in mine]))
                       for k in ("rms_arcsec", "inside_68", "inside_95")}})  # fmt: skip
    return out


def table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table."""
    lines = [f"{'held out':>18s} {'model':>24s} stars RMS (arcsec)   68 %   95 %"]
    for r in rows:
        lines.append(
            f"{r['held_out']:>18s} {r['model']:>24s} {r['n_stars']:5d} "
            f"{r['rms_arcsec']:12.3f} {r['inside_68']:6.2f} {r['inside_95']:6.2f}"
        )
    return "\n".join(lines)


def run(args) -> int:
    from isp_jax.cli.validation import read_nights
    from isp_jax.errors import InputError
    from isp_jax.outputs import atomic_write_json
    from isp_jax.selection.nights import validate_nights

    if Path(args.out).is_dir():
        raise InputError("--out must be a file (JSON), not a folder", path=args.out)
    runs = read_nights(args, args.nights)  # no grid, no night twice
    labels = [Path(p).stem for p in args.nights]
    if len(set(labels)) != len(labels):
        labels = [str(p) for p in args.nights]
    rows = validate_nights(runs, refresh=args.refresh, terms=args.terms,
                           per_night=args.per_night, labels=labels,
                           hierarchical=not args.no_hierarchical)  # fmt: skip
    means = summary(rows)
    atomic_write_json(args.out, {"refresh_stars": args.refresh, "terms": args.terms,
                                 "per_night": args.per_night, "nights": list(args.nights),
                                 "rows": rows, "summary": means})  # fmt: skip
    from isp_jax.cli.options import print_summary, say
    from isp_jax.report.summary import table_summary

    say(args, table(rows))
    stats = []
    for m in means[:2] + [m for m in means if m["model"] in ("pooled", "hierarchical")]:
        stats += [{"label": f"{m['model']}: RMS", "value": m["rms_arcsec"], "unit": "arcsec"},
                  {"label": f"{m['model']}: inside 95 %", "value": m["inside_95"],
                   "unit": ""}]  # fmt: skip
    headline = (f"leave-one-night-out over {len(runs)} nights, refreshed from the first "
                f"{args.refresh} stars; mean over held-out nights:")  # fmt: skip
    unsure = [r["held_out"] for r in rows if r.get("converged") is False]
    notes = [f"written: {args.out}"]
    if unsure:
        notes.insert(0, "NOT TRUSTED: the hierarchical chain did not converge for "
                        + ", ".join(unsure))  # fmt: skip
    print_summary(args, table_summary("validate", headline, stats, notes=notes))
    if unsure:
        from isp_jax.errors import NotConvergedError

        raise NotConvergedError(f"{notes[0]}; the table is written to {args.out}")
    return 0
