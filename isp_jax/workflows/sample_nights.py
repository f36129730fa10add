"""The hierarchical model of several nights (``isp-jax sample A.dat B.dat ...``) as one
library call: :func:`run`.

Each night's terms are drawn from a population (means ``mu``, spreads ``tau`` learned from
the nights; :mod:`isp_jax.selection.hierarchical`). The result's ``to_json()`` is
``posterior.json`` (:func:`isp_jax.selection.hierarchical.posterior_json`); ``write(out)``
writes, replacing ``out`` whole: ``posterior.json``, the unseen night's terms
(``unseen_night.json``: per term the population mean, the spread, the predictive mean,
sd, 68 and 95 % intervals; the covariance) and model, ``model.json`` and ``model.mod``
(terms ``E[mu]``, covariance ``Cov(mu) + E[T]``: what ``isp-jax apply`` and ``isp-jax fit
NIGHT --from`` read), ``chain.npz``, ``nights.png`` (each night's terms with the
population's band), ``report.md`` and ``report.html`` (:mod:`isp_jax.report.nights_report`).
Not converged (exit 3) when the chain is not to be trusted.
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.modelfile import write_model
from isp_jax.errors import InputError, NotConvergedError
from isp_jax.io.modfile import tpoint_sigmas, write_mod
from isp_jax.outputs import atomic_file, atomic_write_json
from isp_jax.report.nights_report import write_nights_report
from isp_jax.report.summary import table_summary
from isp_jax.runtime.persistent import enable_default_cache
from isp_jax.selection.hierarchical import HierarchicalPosterior, posterior_json, sample_nights
from isp_jax.workflows._nights import check_nights_model, read_nights
from isp_jax.workflows.result import WorkflowResult

__all__ = ["run", "NightsPosterior", "DEFAULT_STEPS", "MODEL_FILES", "unseen_noise"]

DEFAULT_STEPS = 6000
#: the unseen night's model files
MODEL_FILES = ("model.json", "model.mod")


@dataclass(frozen=True)
class NightsPosterior(WorkflowResult):
    """The hierarchical model of several nights (:func:`run`).

    Attributes:
        posterior: the :class:`~isp_jax.selection.hierarchical.HierarchicalPosterior`.
        sources: the nights' paths.
        posterior_json: ``posterior.json``.
        model: the unseen night's model (a :class:`~isp_jax.apply.calibration.Calibration`).
        mod_sigmas: its TPOINT sigmas (``model.mod``'s convention).
    """

    command: ClassVar[str] = "sample"

    posterior: HierarchicalPosterior
    sources: tuple[str, ...]
    posterior_json: dict
    model: Calibration
    mod_sigmas: list

    def to_json(self) -> dict:
        return copy.deepcopy(self.posterior_json)

    def render(self, folder: Path) -> None:
        post, result, model = self.posterior, self.posterior_json, self.model
        atomic_write_json(folder / "posterior.json", result)
        atomic_write_json(folder / "unseen_night.json", {"sources": result["sources"],
                          "mount": result["mount"], **result["unseen_night"]})  # fmt: skip
        write_model(folder / MODEL_FILES[0], model)
        caption = "unseen night: hierarchical model of " + ", ".join(
            Path(p).stem for p in self.sources)  # fmt: skip
        write_mod(folder / MODEL_FILES[1], list(post.terms), list(model.values), self.mod_sigmas,
                  caption=caption, n_obs=model.statistics["n_obs"],
                  rms_arcsec=model.statistics["sky_rms_arcsec"])  # fmt: skip
        with atomic_file(folder / "chain.npz", "wb") as f:
            np.savez(f, chain=post.chain, log_prob=post.log_prob,
                     names=np.array(post.names[len(post.terms):]), draws=post.draws,
                     draw_names=np.array(post.names), n_burn=post.n_burn)  # fmt: skip
        write_nights_report(folder, result, MODEL_FILES)

    def summary(self, out: Path | None = None) -> dict:
        post, result = self.posterior, self.posterior_json
        headline = (f"hierarchical model of {len(self.sources)} nights ({sum(post.n_stars)} "
                    f"stars), terms {', '.join(post.terms)}; unseen night's model in "
                    f"{MODEL_FILES[0]}")  # fmt: skip
        population = result["population"].items()
        stats = [{"label": f"{t} population mean", "value": p["mean"]["median"],
                  "unit": "arcsec"} for t, p in population]  # fmt: skip
        stats += [{"label": f"{t} spread", "value": p["spread"]["median"], "unit": "arcsec"}
                  for t, p in population]  # fmt: skip
        return table_summary("sample", headline, stats, out,
                             notes=[result["diagnostics"]["message"]])  # fmt: skip

    def failure(self, out: Path | None = None) -> Exception | None:
        if self.posterior_json["converged"]:
            return None
        where = "" if out is None else f"; results written to {out}"
        return NotConvergedError(f"{self.posterior_json['diagnostics']['message']}{where}"
                                 " (converged false)")  # fmt: skip


def unseen_noise(post) -> dict:
    """``model.json``'s ``noise`` of the unseen night (the noise contract): lognormal, its
    population learned from the nights (:meth:`HierarchicalPosterior.noise_population`);
    ``sigma_arcsec`` its median ``exp(log_sigma_mean)``."""
    population = post.noise_population()
    return {"sigma_arcsec": float(np.exp(population["log_sigma_mean"])), "dof": None,
            "statistic": "population", "n_residuals": int(2 * sum(post.n_stars)),
            "population": population}  # fmt: skip


def _unseen_model(post, sources) -> tuple[Calibration, list]:
    """The unseen night's model and its TPOINT sigmas."""
    value, cov = post.unseen_model()
    noise = unseen_noise(post)
    # the T record's sky RMS: the one that reads back as the unseen night's noise
    # (isp_jax.apply.noise.noise_of_mod: sigma = RMS sqrt(n / (2n - m))), not 0
    n_all, m = int(sum(post.n_stars)), len(post.terms)
    sky_rms = noise["sigma_arcsec"] * math.sqrt((2 * n_all - m) / n_all)
    model = Calibration(
        kind="tpoint", setup=None, names=post.terms, values=value, covariance=cov,
        mount=post.mount, latitude_rad=post.latitude_rad,
        statistics={"n_obs": n_all, "unseen_night": True, "sky_rms_arcsec": sky_rms},
        provenance={"source": ", ".join(map(str, sources)),
                    "from": "isp-jax sample (hierarchical model of several nights)"},
        noise=noise,
    )  # fmt: skip
    # TPOINT's sigma convention (read back as the predictive sds by read_model_fields)
    return model, tpoint_sigmas(np.sqrt(np.diag(cov)), n_all, m)


def run(
    sources: Sequence[str | os.PathLike],
    *,
    terms: str | None = None,
    noise: str | None = None,
    walkers: int | None = None,
    steps: int | None = None,
    burn: int | None = None,
    max_steps: int | None = None,
    seed: int = 0,
    progress: bool = False,
    format: str | None = None,
    model: str | None = None,
    compile_cache: bool = True,
) -> NightsPosterior:
    """Sample the pointing runs ``sources`` (several nights) as one hierarchical model.

    Args:
        sources: two or more TPOINT runs or MMT logs, one night each.
        terms: the TPOINT terms (default the mount's standard terms).
        noise: ``"shared"`` (one noise for all nights, the default), ``"per-night"`` or
            ``"auto"`` (the one of larger evidence on the nights).
        walkers, steps (default 6000), burn, seed, progress: the emcee chain.
        max_steps: the chain is lengthened from ``steps`` until its diagnostics pass, up
            to this (default 4 x ``steps``).
        format: the input format; model: None or a kind with TPOINT's terms.

    Raises:
        InputError: a bad input or argument.
    """
    for dest, value in (("walkers", walkers), ("steps", steps), ("burn", burn), ("seed", seed),
                        ("max_steps", max_steps)):  # fmt: skip
        check_option(dest, value, command="sample")
    check_nights_model(model, terms, "sampled")
    steps = steps or DEFAULT_STEPS
    if burn is not None and not 0 <= burn < steps:
        raise InputError(f"--burn must be from 0 to --steps - 1 = {steps - 1}, got {burn}")
    if max_steps is not None and max_steps < steps:
        raise InputError(f"--max-steps must be at least --steps = {steps}, got {max_steps}")
    if compile_cache:
        enable_default_cache()
    sources = tuple(os.fspath(p) for p in sources)
    runs = read_nights(sources, format)
    post = sample_nights(runs, terms, walkers=walkers, steps=steps, burn=burn,
                         max_steps=max_steps, seed=seed, progress=progress,
                         **({"noise": noise} if noise else {}))  # fmt: skip
    unseen, sigmas = _unseen_model(post, sources)
    return NightsPosterior(posterior=post, sources=sources,
                           posterior_json=posterior_json(post, sources), model=unseen,
                           mod_sigmas=list(sigmas))  # fmt: skip
