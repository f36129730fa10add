"""``isp-jax fit A.dat B.dat ...``: one pointing model of several nights.

The terms are shared by every night except ``--per-night`` (default IA, IE), fitted per
night (:func:`isp_jax.selection.nights.fit_pooled`). Writes, replacing ``--out`` whole:
``fit.json`` (:func:`isp_jax.selection.nights.pooled_json`) and, for each night, the
night's whole model as a TPOINT file ``model_<k>_<name>.mod`` (shared terms, then the
night's own; TPOINT's sigma convention). Exit 3 when a term is not determined.
"""

from __future__ import annotations

from pathlib import Path

from isp_jax.errors import InputError, NotTrustedError

__all__ = ["run_nights"]


def _refuse(args) -> None:
    """The single-night options that have no meaning for several nights: InputError."""
    given = [opt for opt, value in (
        ("--from", getattr(args, "from_model", None)), ("--refit", getattr(args, "refit", None)),
        ("--prior-from-model", getattr(args, "prior_from_model", False)),
        ("--refit-prior", getattr(args, "refit_prior", None)),
        ("--fix", args.fix), ("--free", args.free), ("--reject", args.reject),
        ("--mask", args.mask), ("--robust", args.robust),
    ) if value]  # fmt: skip
    if given:
        raise InputError(f"{', '.join(given)}: for one night; several nights take --terms and"
                         " --per-night")  # fmt: skip
    from isp_jax.cli.validation import check_several_nights

    check_several_nights(args, "fitted")


def run_nights(args) -> int:
    """Fit ``args.input`` (several pointing runs) as one model (module docstring)."""
    from isp_jax.cli.validation import read_nights
    from isp_jax.io.modfile import tpoint_sigmas, write_mod
    from isp_jax.models.tpoint.drift import split_drift
    from isp_jax.outputs import atomic_write_json, check_output_dir, staged_output_dir
    from isp_jax.selection.nights import fit_pooled, pooled_json

    _refuse(args)
    check_output_dir(args.out)
    runs = read_nights(args)
    pooled = fit_pooled(runs, args.terms, getattr(args, "per_night", None) or "IA,IE")
    result = pooled_json(pooled, args.input, require_arcsec=args.require_arcsec or 60.0)
    n_total = sum(pooled.n_stars)
    n_params = len(pooled.shared) + len(runs) * len(pooled.per_night)
    with staged_output_dir(args.out) as stage:
        for k, (path, night) in enumerate(zip(args.input, result["nights"], strict=True)):
            terms = {**result["shared_terms"], **night["terms"]}
            names = list(terms)
            if any(split_drift(n) for n in names):  # TPOINT's files have no drift terms
                night["model_file"] = None
                continue
            sigmas = tpoint_sigmas([t["stderr"] for t in terms.values()], n_total, n_params)
            name = f"model_{k + 1}_{Path(path).stem}.mod"
            write_mod(stage / name, names, [terms[n]["value"] for n in names], sigmas,
                      caption=runs[k].caption, n_obs=night["n_stars"],
                      rms_arcsec=pooled.sky_rms_arcsec)  # fmt: skip
            night["model_file"] = name
        atomic_write_json(stage / "fit.json", result)
    shared = ", ".join(f"{n} {t['value']:+.3f}" for n, t in result["shared_terms"].items())
    from isp_jax.cli.options import print_summary
    from isp_jax.report.summary import table_summary

    headline = (f"fit of {len(runs)} nights ({n_total} stars): shared {shared}; per night "
                f"{', '.join(pooled.per_night)}")  # fmt: skip
    stats = [{"label": "sky RMS", "value": pooled.sky_rms_arcsec, "unit": "arcsec"}]
    print_summary(args, table_summary("fit", headline, stats, args.out))
    if not result["verdict"]["trusted"]:
        raise NotTrustedError(f"NOT TRUSTED: {result['verdict']['reasons'][0]}; results "
                              f"written to {args.out}")  # fmt: skip
    return 0
