"""NUTS via blackjax on the same log-posterior: window adaptation, chains vmapped.

Each chain runs Stan-style window adaptation (step size and a dense inverse
mass matrix, seeded with the start covariance) for ``n_warmup`` steps, then
draws ``n_draws`` NUTS samples; the chains run together under one
``jax.vmap`` inside one ``jax.jit``. Outside the prior box the density is
``-inf`` and such a trajectory is simply rejected (a divergence), the
gradients there stay finite (see ``logpost``). Deterministic per seed
(``jax.random.key(seed)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.bayes.logpost import LogPosterior

__all__ = ["NutsRun", "run_nuts"]


@dataclass(frozen=True)
class NutsRun:
    """``chain (n_draws, n_chains, ndim)`` after warm-up and the sampler's statistics."""

    chain: np.ndarray
    log_prob: np.ndarray  # (n_draws, n_chains)
    acceptance: float  # mean Metropolis acceptance probability of the draws
    divergences: int
    mean_tree_depth: float
    step_size: np.ndarray  # (n_chains,)
    wall_s: float


def _one_chain(logpost: LogPosterior, n_warmup: int, n_draws: int, inv_mass):
    import blackjax  # optional dependency (extra "nuts"); imported only when used

    def run(key, x0):
        warm_key, draw_key = jax.random.split(key)
        warmup = blackjax.window_adaptation(
            blackjax.nuts,
            logpost.log_prob,
            is_mass_matrix_diagonal=False,
            initial_inverse_mass_matrix=inv_mass,
        )
        (state, params), _ = warmup.run(warm_key, x0, num_steps=n_warmup)
        kernel = blackjax.nuts(logpost.log_prob, **params)

        def step(state, k):
            state, info = kernel.step(k, state)
            return state, (
                state.position,
                state.logdensity,
                info.acceptance_rate,
                info.is_divergent,
                info.num_trajectory_expansions,
            )

        _, out = jax.lax.scan(step, state, jax.random.split(draw_key, n_draws))
        return out + (params["step_size"],)

    return run


def run_nuts(
    logpost: LogPosterior,
    x0: np.ndarray,
    inv_mass: np.ndarray,
    *,
    n_warmup: int,
    n_draws: int,
    seed: int,
) -> NutsRun:
    """``len(x0)`` NUTS chains from the rows of ``x0`` (``(n_chains, ndim)``)."""
    run = _one_chain(logpost, int(n_warmup), int(n_draws), jnp.asarray(inv_mass))
    keys = jax.random.split(jax.random.key(seed), x0.shape[0])
    t0 = time.perf_counter()
    pos, lp, acc, div, depth, step = jax.jit(jax.vmap(run))(keys, jnp.asarray(x0))
    pos = np.asarray(pos)
    wall = time.perf_counter() - t0
    return NutsRun(
        chain=np.swapaxes(pos, 0, 1),
        log_prob=np.swapaxes(np.asarray(lp), 0, 1),
        acceptance=float(np.mean(acc)),
        divergences=int(np.sum(div)),
        mean_tree_depth=float(np.mean(depth)),
        step_size=np.asarray(step),
        wall_s=wall,
    )
