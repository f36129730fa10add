"""The registries of the sampler, defined once: samplers and emcee moves, as objects.

A :class:`Sampler` of :data:`SAMPLERS` (name -> object; the command line's ``--sampler``
choices and help, like emcee's ``moves/`` for its moves) says what
:func:`isp_jax.bayes.sample` needs to know of it (its default steps and burn-in, the
split R-hat its chains must reach, whether it checkpoints, how many starts it takes) and
runs its driver (:mod:`isp_jax.bayes.emcee_driver`, :mod:`isp_jax.bayes.nuts_driver`).
The moves of emcee are :data:`isp_jax.bayes.moves.MOVES`. Adding a sampler is one
subclass here and one entry of :data:`SAMPLERS`.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from isp_jax.bayes.emcee_driver import run_emcee
from isp_jax.bayes.logpost import LogPosterior
from isp_jax.bayes.moves import DEFAULT_MOVES, MOVES, get_move
from isp_jax.bayes.nuts_driver import run_nuts
from isp_jax.bayes.start import Start
from isp_jax.errors import InputError

__all__ = ["Sampler", "Emcee", "Nuts", "SAMPLERS", "DEFAULT_SAMPLER", "get_sampler", "Request",
           "Drawn", "MOVES"]  # fmt: skip


@dataclass(frozen=True)
class Request:
    """What :func:`isp_jax.bayes.sample` asks of a sampler (its arguments of these names;
    ``fingerprint`` names the run a checkpoint belongs to)."""

    steps: int
    burn: int
    seed: int
    moves: str = DEFAULT_MOVES
    checkpoint: str | os.PathLike | None = None
    checkpoint_every: int = 500
    resume: bool = False
    progress: bool = False
    fingerprint: str = ""


@dataclass(frozen=True)
class Drawn:
    """A drawn chain ``(n_steps, n_chains, ndim)`` and its log-densities, the first
    ``n_burn`` steps to discard, the acceptance and the sampler's own statistics."""

    chain: np.ndarray
    log_prob: np.ndarray
    n_burn: int
    acceptance: float
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Sampler(ABC):
    """A sampler: a subclass sets the class attributes and writes :meth:`draw`."""

    name: ClassVar[str]
    help: ClassVar[str]
    #: the default ``steps`` and ``burn`` of :func:`isp_jax.bayes.sample`
    steps: ClassVar[int]
    burn: ClassVar[int]
    #: the largest split R-hat of a converged chain
    rhat_max: ClassVar[float]
    #: whether its chain is written to a checkpoint while drawn (and resumed from one)
    checkpoints: ClassVar[bool] = False

    def steps_and_burn(self, steps: int | None, burn: int | None) -> tuple[int, int]:
        """``steps`` and ``burn``, the defaults where None."""
        steps = int(self.steps if steps is None else steps)
        return steps, int(self.burn if burn is None else burn)

    def n_starts(self, walkers: int, chains: int) -> int:
        """How many starting points it takes: ``walkers`` of an ensemble, or ``chains``."""
        return chains

    def check(self, request: Request, n_walkers: int, ndim: int) -> None:
        """InputError for what it cannot do with ``request``."""
        if request.resume and not self.checkpoints:
            kept = [name for name, s in SAMPLERS.items() if s.checkpoints]
            raise InputError(f"resume: only {', '.join(kept)} chains are checkpointed; "
                             f"{self.name} runs in one go")  # fmt: skip

    @abstractmethod
    def draw(self, logpost: LogPosterior, start: Start, request: Request) -> Drawn:
        """The chains of ``logpost`` from ``start`` as ``request`` asks (the sampler's driver)."""


@dataclass(frozen=True)
class Emcee(Sampler):
    """emcee's affine-invariant ensemble (walkers), with checkpoints and exact resume."""

    name = "emcee"
    help = "emcee's ensemble sampler (default, no gradients)"
    steps = 4000
    burn = 1000
    # emcee's walkers are each short (an ensemble of N walkers of length L has only
    # ~L/τ draws per walker), so split R-hat across walkers is ~1 + τ/L even for a
    # perfect ensemble: 1.01 would demand 100 τ
    rhat_max = 1.05
    checkpoints = True

    def steps_and_burn(self, steps: int | None, burn: int | None) -> tuple[int, int]:
        """An emcee run shorter than the default burns a quarter of its steps."""
        steps = int(self.steps if steps is None else steps)
        return steps, int(min(self.burn, steps // 4) if burn is None else burn)

    def n_starts(self, walkers: int, chains: int) -> int:
        return walkers

    def check(self, request: Request, n_walkers: int, ndim: int) -> None:
        super().check(request, n_walkers, ndim)
        if n_walkers < 2 * ndim + 2:
            raise InputError(
                f"walkers ({n_walkers}) must be at least 2 x parameters + 2 = {2 * ndim + 2}"
            )
        get_move(request.moves)

    def draw(self, logpost: LogPosterior, start: Start, request: Request) -> Drawn:
        run = run_emcee(
            logpost,
            start.walkers,
            steps=request.steps,
            seed=request.seed,
            moves=request.moves,
            checkpoint=request.checkpoint,
            checkpoint_every=request.checkpoint_every,
            resume=request.resume,
            progress=request.progress,
            fingerprint=request.fingerprint,
        )
        extra = {
            "moves": request.moves,
            "n_walkers": start.walkers.shape[0],
            "wall_s": run.wall_s,
            "resumed_from": run.resumed_from,
        }
        return Drawn(run.chain, run.log_prob, request.burn, run.acceptance, extra)


@dataclass(frozen=True)
class Nuts(Sampler):
    """blackjax NUTS (gradients), ``chains`` chains vmapped, after window adaptation."""

    name = "nuts"
    help = "blackjax NUTS (gradients; needs the [nuts] extra)"
    steps = 1000
    burn = 500
    rhat_max = 1.01  # Vehtari et al.'s threshold for independent chains

    def draw(self, logpost: LogPosterior, start: Start, request: Request) -> Drawn:
        run = run_nuts(logpost, start.walkers, start.covariance, n_warmup=request.burn,
                       n_draws=request.steps, seed=request.seed)  # fmt: skip
        extra = {
            "n_warmup": request.burn,
            "divergences": run.divergences,
            "wall_s": run.wall_s,
            "mean_tree_depth": run.mean_tree_depth,
        }
        return Drawn(run.chain, run.log_prob, 0, run.acceptance, extra)


#: sampler name -> sampler (the command line's --sampler choices and help)
SAMPLERS: dict[str, Sampler] = {s.name: s for s in (Emcee(), Nuts())}
#: the sampler of :func:`isp_jax.bayes.sample` and ``--sampler`` when none is named
DEFAULT_SAMPLER = Emcee.name


def get_sampler(name: str) -> Sampler:
    """The registered sampler of ``name``; InputError otherwise."""
    if name not in SAMPLERS:
        raise InputError(f"sampler: expected one of {list(SAMPLERS)}, got {name!r}")
    return SAMPLERS[name]
