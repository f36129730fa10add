"""The posterior of ``isp-jax sample`` (one grid or run) as one library call: :func:`run`.

The steps: the input (:func:`isp_jax.data.load_input`; none: the embedded SIMULATED
example grid), its problem as ``isp-jax fit`` builds it (:func:`isp_jax.build.build_problem`),
the least-squares fit the walkers start from (:func:`isp_jax.fitting.single.fit`), the
sampler (:func:`isp_jax.bayes.sample`). The result's ``to_json()`` is ``posterior.json``;
``write(out)`` writes, replacing ``out`` whole, ``posterior.json``, ``chain.npz`` (emcee),
the figures and the report (:mod:`isp_jax.report.posterior_report`), ``model.json`` and,
with ``netcdf``, ``posterior.nc``. An emcee chain is checkpointed while it is drawn beside
the folder it is for (``checkpoint_for``: ``DIR.chain-checkpoint.npz``, continued with
``resume``), so a killed run leaves that folder as it was; the checkpoint becomes
``DIR/chain.npz`` when the result is written there.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from isp_jax._arguments import check_option
from isp_jax.apply.model import CalibrationModel
from isp_jax.bayes import parse_prior, sample
from isp_jax.bayes.emcee_driver import load_checkpoint
from isp_jax.bayes.moves import DEFAULT_MOVES
from isp_jax.bayes.predictive import PredictiveBand, predictive_band
from isp_jax.bayes.registry import DEFAULT_SAMPLER, SAMPLERS
from isp_jax.build import build_problem
from isp_jax.data import example_grid_path, load_input
from isp_jax.errors import InputError, NotConvergedError
from isp_jax.fitting.single import fit
from isp_jax.kinds import default_kind
from isp_jax.outputs import atomic_write_json, short_name
from isp_jax.report.posterior_report import write_posterior_report
from isp_jax.report.summary import posterior_summary
from isp_jax.runtime.persistent import enable_default_cache
from isp_jax.workflows.result import WorkflowResult

__all__ = ["run", "SampleResult", "CHAIN_FILE", "checkpoint_path", "parse_priors"]

CHAIN_FILE = "chain.npz"


@dataclass(frozen=True)
class SampleResult(WorkflowResult):
    """The posterior of one grid or run (:func:`run`).

    Attributes:
        posterior: the :class:`~isp_jax.bayes.Posterior`.
        provenance: the report's input lines (input, format, noise).
        predictive: the posterior predictive band ``predictive.png`` draws
            (:func:`isp_jax.bayes.predictive.predictive_band`).
        netcdf: ``write`` adds ``posterior.nc`` (ArviZ).
        chain_file: the emcee checkpoint the folder's ``chain.npz`` is made from, or None.
        notes: what the user is told of the start (a failed or unconverged fit).
    """

    command: ClassVar[str] = "sample"

    posterior: object
    provenance: dict
    predictive: PredictiveBand
    netcdf: bool = False
    chain_file: Path | None = None
    notes: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return self.posterior.to_json()

    def render(self, folder: Path) -> None:
        if self.chain_file is not None:
            shutil.copyfile(self.chain_file, folder / CHAIN_FILE)
            os.chmod(folder / CHAIN_FILE, 0o644)
        atomic_write_json(folder / "posterior.json", self.to_json())
        write_posterior_report(self.posterior, folder, self.provenance, predictive=self.predictive)
        CalibrationModel.from_posterior(self.posterior).save(folder / "model.json")
        if self.netcdf:
            self.posterior.to_arviz().to_netcdf(str(folder / "posterior.nc"), engine="h5netcdf")

    def write(self, out) -> Path:
        """The result folder at ``out``; the checkpoint is gone once the folder holds it."""
        target = super().write(out)
        if self.chain_file is not None:
            self.chain_file.unlink(missing_ok=True)  # the result holds the chain now
        return target

    def summary(self, out: Path | None = None) -> dict:
        return posterior_summary(self.to_json(), out)

    def remarks(self, out: Path | None = None) -> list[str]:
        """What the user is told of the walkers' start."""
        return list(self.notes)

    def failure(self, out: Path | None = None) -> Exception | None:
        d = self.posterior.diagnostics
        if d.converged:
            return None
        where = "" if out is None else f"; results written to {out}"
        return NotConvergedError(f"{d.message}{where} (converged false)")


def parse_priors(items: Sequence[str] | Mapping | None) -> dict:
    """``["a=normal(0,1)", ...]`` -> ``{"a": Normal(0, 1)}`` (the names are checked later);
    a mapping of name -> prior (or spec text) is taken as it is."""
    if isinstance(items, Mapping):
        return {k: parse_prior(v) if isinstance(v, str) else v for k, v in items.items()}
    out = {}
    for item in items or ():
        name, sep, spec = item.partition("=")
        if not sep or not name.strip() or not spec.strip():
            raise InputError(f"--prior: expected NAME=SPEC such as a='normal(0,600)', got {item!r}")
        out[name.strip()] = parse_prior(spec.strip())
    return out


def checkpoint_path(out) -> Path:
    """Where the chain of a running ``sample --out DIR`` is checkpointed: beside DIR (a long
    name shortened as the result's hidden siblings are, :func:`isp_jax.outputs.short_name`)."""
    out = Path(out)
    return out.parent / f"{short_name(out.name)}.chain-checkpoint.npz"


def _check_checkpoint(path: Path) -> None:
    """InputError when the checkpoint's name is taken by something that is not a chain
    checkpoint of isp-jax (a user's file, a folder, a device): it is never replaced."""
    if not os.path.lexists(path):
        return
    why = None
    if path.is_symlink() or not path.is_file():
        why = "is not a regular file"
    else:
        try:
            load_checkpoint(path)
        except InputError:
            why = "is not a chain checkpoint that isp-jax wrote"
    if why:
        raise InputError(f"--out: the checkpoint beside the result {why}: refusing to replace "
                         "it; move it or name another folder", path=path)  # fmt: skip


def _checkpoint(sampler: str, folder, resume: bool) -> Path | None:
    """The checkpoint file of the result folder ``folder``; ``resume`` of a completed run
    starts from ``folder/chain.npz``."""
    if not SAMPLERS[sampler].checkpoints or folder is None:
        return None
    folder = Path(folder)
    path = checkpoint_path(folder)
    _check_checkpoint(path)
    if resume and not path.is_file() and (folder / CHAIN_FILE).is_file():
        shutil.copyfile(folder / CHAIN_FILE, path)
    return path


def _check_netcdf() -> None:
    """Fail before sampling, not after, when ``netcdf`` cannot be written."""
    missing = [m for m in ("arviz", "h5netcdf") if importlib.util.find_spec(m) is None]
    if missing:
        raise InputError(f"--netcdf needs {' and '.join(missing)}: pip install 'isp_jax[arviz]'")


def _problem(source, format, model, setup, free, fixed, terms, sigma_arcsec):
    """(problem, provenance) of the input, as ``isp-jax fit`` builds it."""
    path = example_grid_path() if source is None else source
    data = load_input(path, format=format)
    is_grid = data.source_kind == "grid"
    model = model or default_kind("grid" if is_grid else "run").name
    names = _names(free, "--free")
    if not is_grid and terms is not None:
        names = _names(terms, "--terms")
    problem = build_problem(data, model=model, setup=setup, free=names,
                            fixed=None if fixed is None else dict(fixed),
                            sigma_arcsec=sigma_arcsec)  # fmt: skip
    shown = f"`{path}`" + (" (embedded SIMULATED example)" if source is None else "")
    return problem, {"input": shown, "format": data.format}


def _names(value, option: str) -> list[str] | None:
    if value is None or not isinstance(value, str):
        return None if value is None else list(value)
    names = [w.strip() for w in value.split(",")]
    if any(not n for n in names):
        raise InputError(f"{option}: expected comma-separated names, got {value!r}")
    return names


def _start(problem) -> tuple[object | None, str | None]:
    """The least-squares fit the walkers start from (None: ``problem.theta0``) and a note."""
    result = fit(problem)
    if not np.all(np.isfinite(result.value)):
        return None, "least-squares fit failed: starting the walkers at the model's start values"
    if not result.converged:
        return result, (f"least-squares fit did not converge ({result.message}); starting "
                        "there anyway")  # fmt: skip
    return result, None


def run(
    source=None,
    *,
    format: str | None = None,
    model: str | None = None,
    setup="paper",
    free: str | Sequence[str] | None = None,
    fixed: Mapping[str, float] | None = None,
    terms: str | Sequence[str] | None = None,
    sigma_arcsec: float | None = None,
    prior: Sequence[str] | Mapping | None = None,
    sigma_prior: str = "log-uniform",
    sampler: str = DEFAULT_SAMPLER,
    walkers: int | None = None,
    steps: int | None = None,
    burn: int | None = None,
    seed: int = 0,
    resume: bool = False,
    moves: str = DEFAULT_MOVES,
    checkpoint_every: int = 500,
    progress: bool = False,
    netcdf: bool = False,
    checkpoint_for: str | os.PathLike | None = None,
    compile_cache: bool = True,
) -> SampleResult:
    """Sample the posterior of the error terms of a grid or a run (module docstring).

    Args:
        source: a grid CSV / TPOINT run path, or None (the embedded SIMULATED example).
        format, model, setup, free, fixed, terms, sigma_arcsec: as :func:`isp_jax.calibrate`
            (``sigma_arcsec`` given: the noise is known; else one sigma per channel is
            sampled with ``sigma_prior``).
        prior: per-term priors, ``["NAME=normal(0,120)", ...]`` or a mapping.
        sampler, walkers, steps, burn, seed, moves, checkpoint_every, progress: as
            :func:`isp_jax.bayes.sample`.
        resume: continue the checkpointed chain (same input, options and seed).
        netcdf: ``write`` adds ``posterior.nc`` (needs arviz and h5netcdf).
        checkpoint_for: the result folder the emcee chain is checkpointed beside (None:
            no checkpoint, the folder gets no ``chain.npz``).

    Raises:
        InputError: a bad input or argument; KeyboardInterrupt: stopped (the checkpoint
        kept, the result folder unchanged).
    """
    for dest, value in (("walkers", walkers), ("steps", steps), ("burn", burn), ("seed", seed),
                        ("checkpoint_every", checkpoint_every),
                        ("sigma_arcsec", sigma_arcsec)):  # fmt: skip
        check_option(dest, value, command="sample")
    if netcdf:
        _check_netcdf()
    priors = parse_priors(prior)
    if compile_cache:
        enable_default_cache()
    problem, provenance = _problem(source, format, model, setup, free, fixed, terms,
                                   sigma_arcsec)  # fmt: skip
    noise = "sampled" if sigma_arcsec is None else "known"
    start, note = _start(problem)
    chain_file = _checkpoint(sampler, checkpoint_for, resume)
    try:
        posterior = sample(
            problem, start=start, sampler=sampler, walkers=walkers, steps=steps, burn=burn,
            seed=seed, priors=priors, noise=noise, sigma_prior=sigma_prior, moves=moves,
            resume=resume, progress=progress, checkpoint=chain_file,
            checkpoint_every=checkpoint_every,
        )  # fmt: skip
    except KeyboardInterrupt as exc:
        said = str(exc) or "stopped"
        if chain_file is not None and chain_file.is_file():
            said += "; run the same command with --resume to continue it"
        where = "" if checkpoint_for is None else f"; {Path(checkpoint_for)} is unchanged"
        raise KeyboardInterrupt(f"{said}{where}") from None
    provenance["noise"] = "known" if noise == "known" else "sampled per channel"
    return SampleResult(posterior=posterior, provenance=provenance,
                        predictive=predictive_band(posterior), netcdf=netcdf,
                        chain_file=chain_file, notes=() if note is None else (note,))  # fmt: skip
