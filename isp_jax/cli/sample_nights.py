"""``isp-jax sample A.dat B.dat ...``: the hierarchical model of several nights.

Each night's terms are drawn from a population (means ``mu``, spreads ``tau`` learned from
the nights; :mod:`isp_jax.selection.hierarchical`). Writes, replacing ``--out`` whole:
``posterior.json`` (:func:`isp_jax.selection.hierarchical.posterior_json`), the unseen
night's terms (``unseen_night.json``: per term the population mean, the spread, the
predictive mean, sd, 68 and 95 % intervals; the covariance) and model, ``model.json`` and
``model.mod`` (terms ``E[mu]``, covariance
``Cov(mu) + E[T]``: what ``isp-jax apply`` and ``isp-jax fit NIGHT --from`` read),
``chain.npz``, ``nights.png`` (each night's terms with the population's band),
``report.md`` and ``report.html`` (:mod:`isp_jax.report.nights_report`). Exit 3 when the
chain is not to be trusted (results written).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from isp_jax.bayes.moves import DEFAULT_MOVES
from isp_jax.bayes.registry import DEFAULT_SAMPLER
from isp_jax.errors import InputError, NotConvergedError

__all__ = ["run_nights", "DEFAULT_STEPS"]

DEFAULT_STEPS = 6000


def _refuse(args) -> None:
    """The one-run options that have no meaning for several nights: InputError."""
    given = [opt for opt, value in (
        ("--free", args.free), ("--fix", args.fix), ("--prior", args.prior),
        ("--sigma-arcsec", args.sigma_arcsec), ("--resume", args.resume),
        ("--netcdf", args.netcdf),
        (f"--sampler {args.sampler}", args.sampler != DEFAULT_SAMPLER),
        (f"--moves {args.moves}", args.moves != DEFAULT_MOVES),
    ) if value]  # fmt: skip
    if given:
        raise InputError(f"{', '.join(given)}: for one run; several nights take --terms, "
                         "--noise, --walkers, --steps, --max-steps, --burn and --seed")  # fmt: skip
    from isp_jax.cli.validation import check_several_nights

    check_several_nights(args, "sampled")
    for option in ("steps", "walkers"):
        value = getattr(args, option)
        if value is not None and value < 1:
            raise InputError(f"--{option} must be at least 1, got {value}")
    if args.seed < 0:
        raise InputError(f"--seed must be an integer >= 0, got {args.seed}")
    steps = args.steps or DEFAULT_STEPS
    if args.burn is not None and not 0 <= args.burn < steps:
        raise InputError(f"--burn must be from 0 to --steps - 1 = {steps - 1}, got {args.burn}")
    if args.max_steps is not None and args.max_steps < steps:
        raise InputError(f"--max-steps must be at least --steps = {steps}, got {args.max_steps}")


def _progress(args) -> bool:
    """emcee's progress lines: on a terminal only, not with --no-progress."""
    from isp_jax._progress import showing

    return not args.no_progress and showing()


def unseen_noise(post) -> dict:
    """``model.json``'s ``noise`` of the unseen night (the noise contract): lognormal, its
    population learned from the nights (:meth:`HierarchicalPosterior.noise_population`);
    ``sigma_arcsec`` its median ``exp(log_sigma_mean)``."""
    population = post.noise_population()
    return {"sigma_arcsec": float(np.exp(population["log_sigma_mean"])), "dof": None,
            "statistic": "population", "n_residuals": int(2 * sum(post.n_stars)),
            "population": population}  # fmt: skip


def run_nights(args) -> int:
    """Sample ``args.input`` (several pointing runs) as one hierarchical model."""
    from isp_jax.apply.calibration import Calibration
    from isp_jax.apply.modelfile import write_model
    from isp_jax.cli.options import print_summary
    from isp_jax.cli.validation import read_nights
    from isp_jax.io.modfile import tpoint_sigmas, write_mod
    from isp_jax.outputs import (
        atomic_file,
        atomic_write_json,
        check_output_dir,
        staged_output_dir,
    )
    from isp_jax.report.nights_report import write_nights_report
    from isp_jax.report.summary import table_summary
    from isp_jax.selection.hierarchical import posterior_json, sample_nights

    _refuse(args)
    out = check_output_dir(args.out)
    runs = read_nights(args)
    steps = args.steps or DEFAULT_STEPS
    post = sample_nights(runs, args.terms, walkers=args.walkers, steps=steps, burn=args.burn,
                         max_steps=args.max_steps, seed=args.seed, progress=_progress(args),
                         **({"noise": args.noise} if args.noise else {}))  # fmt: skip
    result = posterior_json(post, args.input)
    value, cov = post.unseen_model()
    names = ("model.json", "model.mod")
    noise = unseen_noise(post)
    # the T record's sky RMS: the one that reads back as the unseen night's noise
    # (isp_jax.apply.noise.noise_of_mod: sigma = RMS sqrt(n / (2n - m))), not 0
    n_all, m = int(sum(post.n_stars)), len(post.terms)
    sky_rms = noise["sigma_arcsec"] * math.sqrt((2 * n_all - m) / n_all)
    model = Calibration(
        kind="tpoint", setup=None, names=post.terms, values=value, covariance=cov,
        mount=post.mount, latitude_rad=post.latitude_rad,
        statistics={"n_obs": int(sum(post.n_stars)), "unseen_night": True,
                    "sky_rms_arcsec": sky_rms},
        provenance={"source": ", ".join(map(str, args.input)),
                    "from": "isp-jax sample (hierarchical model of several nights)"},
        noise=noise,
    )  # fmt: skip
    with staged_output_dir(out) as stage:
        atomic_write_json(stage / "posterior.json", result)
        atomic_write_json(stage / "unseen_night.json", {"sources": result["sources"],
                          "mount": result["mount"], **result["unseen_night"]})  # fmt: skip
        write_model(stage / names[0], model)
        # TPOINT's sigma convention (read back as the predictive sds by read_model_fields)
        sigmas = tpoint_sigmas(np.sqrt(np.diag(cov)), int(sum(post.n_stars)), len(post.terms))
        write_mod(stage / names[1], list(post.terms), list(value), sigmas,
                  caption="unseen night: hierarchical model of " + ", ".join(
                      Path(p).stem for p in args.input), n_obs=int(sum(post.n_stars)),
                  rms_arcsec=sky_rms)  # fmt: skip
        with atomic_file(stage / "chain.npz", "wb") as f:
            np.savez(f, chain=post.chain, log_prob=post.log_prob, names=np.array(post.names[
                len(post.terms):]), draws=post.draws, draw_names=np.array(post.names),
                n_burn=post.n_burn)  # fmt: skip
        write_nights_report(stage, result, names)
    headline = (f"hierarchical model of {len(runs)} nights ({sum(post.n_stars)} stars), "
                f"terms {', '.join(post.terms)}; unseen night's model in {names[0]}")  # fmt: skip
    stats = [{"label": f"{t} population mean", "value": p["mean"]["median"], "unit": "arcsec"}
             for t, p in result["population"].items()]  # fmt: skip
    stats += [{"label": f"{t} spread", "value": p["spread"]["median"], "unit": "arcsec"}
              for t, p in result["population"].items()]  # fmt: skip
    print_summary(args, table_summary("sample", headline, stats, out,
                                      notes=[result["diagnostics"]["message"]]))  # fmt: skip
    if not result["converged"]:
        raise NotConvergedError(f"{result['diagnostics']['message']}; results written to {out}"
                                " (converged false)")  # fmt: skip
    return 0
