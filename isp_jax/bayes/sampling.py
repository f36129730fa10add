"""``sample(problem, ...) -> Posterior``: the one verb of Bayesian uncertainty."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import replace

import jax
import numpy as np

from isp_jax._float64 import float64
from isp_jax.bayes.diagnostics import diagnose
from isp_jax.bayes.logpost import LogPosterior, channel_index, make_log_posterior
from isp_jax.bayes.moves import DEFAULT_MOVES
from isp_jax.bayes.posterior import Posterior
from isp_jax.bayes.priors import (
    DEFAULT_TERM_PRIOR,
    SIGMA_PRIORS,
    Prior,
    resolve_priors,
)
from isp_jax.bayes.registry import DEFAULT_SAMPLER, SAMPLERS, Request, get_sampler
from isp_jax.bayes.start import initial_walkers
from isp_jax.errors import InputError
from isp_jax.problem import Problem

__all__ = ["sample", "SAMPLERS", "DEFAULTS"]

# Defaults: emcee ``steps`` ensemble steps of which ``burn`` are discarded; NUTS
# ``steps`` draws per chain after ``burn`` warm-up steps (each sampler's own).
DEFAULTS = {name: {"steps": s.steps, "burn": s.burn} for name, s in SAMPLERS.items()}


def _fingerprint(problem: Problem, logpost: LogPosterior) -> str:
    """A hash of the data, the free terms and the priors: a checkpoint belongs to one run."""
    h = hashlib.sha256()
    h.update(repr((logpost.names, [p.describe() for p in logpost.priors])).encode())
    for key in sorted(problem.data):
        for leaf in jax.tree_util.tree_leaves(problem.data[key]):
            h.update(key.encode() + np.ascontiguousarray(np.asarray(leaf)).tobytes())
    return h.hexdigest()[:16]


def _posterior_model(problem, priors, noise, sigma_prior) -> LogPosterior:
    if noise not in ("known", "sampled"):
        raise InputError(f"noise: expected 'known' or 'sampled', got {noise!r}")
    term_priors, rest = resolve_priors(problem.names, priors, DEFAULT_TERM_PRIOR)
    sigma_priors = None
    if noise == "sampled":
        if sigma_prior not in SIGMA_PRIORS:
            raise InputError(f"sigma_prior: expected one of {sorted(SIGMA_PRIORS)}")
        channels, _ = channel_index(problem)
        names = [f"sigma_{c}" for c in channels]
        sigma_priors, rest = resolve_priors(names, rest, SIGMA_PRIORS[sigma_prior])
    if rest:
        raise InputError(
            f"priors: {sorted(rest)} are not parameters of this problem "
            f"(free terms: {list(problem.names)})"
        )
    return make_log_posterior(problem, term_priors, sigma_priors)


def _is_int(x) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _check_arguments(problem, seed, steps, burn, walkers, checkpoint_every, chains) -> None:
    """API misuse -> InputError naming the argument (never a failure deep in numpy)."""
    if not isinstance(problem, Problem):
        raise InputError(
            f"sample needs a Problem, got a {type(problem).__name__}: build one with "
            "isp_jax.build_problem(grid_or_run)"
        )
    if not _is_int(seed) or seed < 0:
        raise InputError(f"seed must be an integer >= 0, got {seed!r}")
    for name, value in (("steps", steps), ("burn", burn), ("walkers", walkers)):
        if value is not None and (not _is_int(value) or value < (0 if name == "burn" else 1)):
            raise InputError(f"{name} must be an integer >= {0 if name == 'burn' else 1}, "
                             f"got {value!r}")  # fmt: skip
    for name, value in (("checkpoint_every", checkpoint_every), ("chains", chains)):
        if not _is_int(value) or value < 1:
            raise InputError(f"{name} must be an integer >= 1, got {value!r}")


def _noise(problem, noise) -> str:
    """``None``: the noise is sampled unless the problem was built with a stated sigma."""
    if noise is None:
        return "known" if problem.info.sigma_stated else "sampled"
    return noise


def _check_sizes(burn: int, steps: int) -> None:
    if not 0 <= burn < steps:
        raise InputError(f"burn ({burn}) must be >= 0 and below steps ({steps})")


@float64
def sample(
    problem: Problem,
    *,
    start=None,
    sampler: str = DEFAULT_SAMPLER,
    walkers: int | None = None,
    steps: int | None = None,
    burn: int | None = None,
    seed: int = 0,
    priors: Mapping[str, Prior | str] | None = None,
    noise: str | None = None,
    sigma_prior: str = "log-uniform",
    moves: str = DEFAULT_MOVES,
    chains: int = 4,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 500,
    resume: bool = False,
    progress: bool = False,
) -> Posterior:
    """Sample the posterior of ``problem``'s free terms.

    Args:
        problem: the least-squares problem (its ``whitened`` residuals give the
            Gaussian likelihood).
        start: a ``FitResult`` (walkers drawn from its value and covariance), a
            mapping name -> value, an array of the terms, an ``(n_walkers, ndim)``
            array of walker positions, or ``None``: the least-squares fit of
            ``problem`` (:func:`isp_jax.fitting.fit`; ``problem.theta0`` if it fails).
        sampler: a name of :data:`~isp_jax.bayes.registry.SAMPLERS`: ``"emcee"``
            (default; no gradients) or ``"nuts"`` (blackjax).
        walkers: emcee walkers (default ``max(32, 4 ndim)``).
        steps, burn: emcee: total steps per walker and how many to discard
            (defaults 4000, 1000); NUTS: draws per chain and warm-up steps
            (defaults 1000, 500).
        seed: an integer >= 0; the same seed gives the same chain.
        priors: by parameter name, a prior or a string (``"normal(0, 100)"``);
            default ``Normal(0, 600) on [-36000, 36000]`` in the term's unit.
        noise: ``"known"`` (the data's sigma) or ``"sampled"`` (one sigma per
            channel, ``sigma_prior`` ``"log-uniform"`` or ``"half-normal"``);
            default ``None``: sampled unless ``problem`` was built with a stated
            ``sigma_arcsec`` (as ``isp-jax sample`` does with ``--sigma-arcsec``).
        moves: emcee moves, a name of :data:`~isp_jax.bayes.moves.MOVES`: ``"de"``
            (default: differential evolution) or ``"stretch"``.
        chains: NUTS chains (vmapped).
        checkpoint, checkpoint_every, resume: emcee only; write the chain to the
            ``.npz`` file every so many steps and continue it with ``resume``.
        progress: report progress on stderr: tqdm's bar when stderr is a terminal
            (and tqdm is installed), plain lines otherwise.

    Raises:
        InputError: wrong argument types or values (a non-Problem, a negative
            seed, ``steps`` < 1, ...), unknown priors, or a checkpoint that does
            not belong to this run.
    """
    _check_arguments(problem, seed, steps, burn, walkers, checkpoint_every, chains)
    chosen = get_sampler(sampler)
    noise = _noise(problem, noise)
    logpost = _posterior_model(problem, priors, noise, sigma_prior)
    steps, burn = chosen.steps_and_burn(steps, burn)
    n_walkers = int(walkers or max(32, 4 * logpost.ndim))
    _check_sizes(burn, steps)
    request = Request(steps, burn, seed, moves, checkpoint, checkpoint_every, resume, progress)
    chosen.check(request, n_walkers, logpost.ndim)
    if chosen.checkpoints:  # a checkpoint belongs to one run
        request = replace(request, fingerprint=_fingerprint(problem, logpost))
    rng = np.random.default_rng(seed)
    start_ = initial_walkers(logpost, problem, start, chosen.n_starts(n_walkers, chains), rng)
    drawn = chosen.draw(logpost, start_, request)
    chain, log_prob, n_burn = drawn.chain, drawn.log_prob, drawn.n_burn
    diag = diagnose(chain[n_burn:], names=logpost.names, acceptance=drawn.acceptance,
                    sampler=chosen.name, n_burn=n_burn, extra=drawn.extra)  # fmt: skip
    return Posterior(
        names=logpost.names,
        units=logpost.units,
        samples=chain[n_burn:].reshape(-1, logpost.ndim),
        chain=chain,
        log_prob=log_prob,
        n_burn=n_burn,
        diagnostics=diag,
        laplace_stderr=start_.laplace_stderr,
        laplace_center=start_.center,
        laplace_covariance=start_.laplace_covariance,
        priors=logpost.priors,
        problem=problem,
        n_terms=logpost.n_terms,
        meta={"sampler": chosen.name, "seed": seed, "noise": noise, "start": start_.source},
    )
