"""The hierarchical model's ensemble sampler, its steps compiled together.

The moves are emcee's differential-evolution red-blue moves as
:mod:`isp_jax.bayes.emcee_driver` runs them (ter Braak 2006; Nelson et al. 2013): each step
splits the walkers at random into two halves, and each half in turn proposes ``q = x_i +
gamma (x_b - x_a)`` from a random pair ``a != b`` of the other half (the second half
against the first's updated positions), ``gamma = gamma_0 (1 + 1e-5 N(0, 1))``, ``gamma_0
= 2.38 / sqrt(2 ndim)`` and, on 10 % of the steps, 1 (mode-jumping steps), accepted when
``log p(q) - log p(x_i) > log u``. Proposal and acceptance are emcee's; its random
numbers are not (``jax.random``, a key per step folded from the seed, so a chain
continued is the chain drawn at once).

The hierarchical density has a dozen parameters and costs microseconds per walker: driven
step by step from Python (emcee) its chain was mostly call overhead. Here
:data:`CHUNK` steps are one ``lax.scan`` of one compiled program per density and
ensemble shape (:func:`_chunk_program`, cached), the density's data passed as arguments,
so that the nights held out in turn, and a chain lengthened, reuse it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.runtime.caches import bounded_cache

__all__ = ["Chain", "run_chain", "CHUNK", "JUMP_RATE"]

CHUNK = 500  # steps per compiled call (a shorter request masks the rest of the chunk)
JUMP_RATE = 0.1  # the fraction of DE steps at gamma_0 = 1
#: with a proposal, the fraction of steps that are independence moves
INDEPENDENT_RATE = 0.5
GAMMA_SIGMA = 1.0e-5


@dataclass(frozen=True)
class Chain:
    """A drawn chain: ``chain (n_steps, n_walkers, ndim)``, ``log_prob (n_steps,
    n_walkers)``, ``accepted (n_walkers,)`` proposals; ``key`` continues it."""

    chain: np.ndarray
    log_prob: np.ndarray
    accepted: np.ndarray
    wall_s: float
    key: object

    @property
    def n_steps(self) -> int:
        return self.chain.shape[0]

    @property
    def acceptance(self) -> float:
        return float(np.mean(self.accepted) / max(self.n_steps, 1))


def _student_log_density(x, proposal):
    """The multivariate Student-t proposal's log-density (to a constant) at ``x (n, d)``."""
    centre, chol, df = proposal
    z = jax.scipy.linalg.solve_triangular(chol, (x - centre).T, lower=True)
    return -0.5 * (df + x.shape[-1]) * jnp.log1p(jnp.sum(z * z, axis=0) / df)


def _independent(log_prob, data, coords, log_p, key, proposal):
    """Every walker proposes a draw of the Student-t ``proposal`` (centre, Cholesky of its
    scale, degrees of freedom), accepted by the independence Metropolis-Hastings ratio
    ``p(q) g(x) / (p(x) g(q))``."""
    centre, chol, df = proposal
    k_z, k_w, k_u = jax.random.split(key, 3)
    n, d = coords.shape
    z = jax.random.normal(k_z, (n, d))
    w = jax.random.gamma(k_w, df / 2.0, (n,)) / (df / 2.0)
    q = centre + (z @ chol.T) / jnp.sqrt(w)[:, None]
    new = jax.vmap(log_prob, in_axes=(0, None))(q, data)
    ratio = new - log_p + _student_log_density(coords, proposal)
    ratio = ratio - _student_log_density(q, proposal)
    accept = jnp.log(jax.random.uniform(k_u, (n,))) < ratio
    new_coords, new_lp = jnp.where(accept[:, None], q, coords), jnp.where(accept, new, log_p)
    return new_coords, new_lp, accept.astype(jnp.float64)


def _half(log_prob, data, s, lp_s, c, key, gamma0):
    """Propose, evaluate and accept half ``s`` against the other half ``c``."""
    k_a, k_b, k_g, k_u = jax.random.split(key, 4)
    n, m = s.shape[0], c.shape[0]
    a = jax.random.randint(k_a, (n,), 0, m)
    b = jax.random.randint(k_b, (n,), 0, m - 1)
    b = b + (b >= a)  # a pair of two different walkers
    gamma = gamma0 * (1.0 + GAMMA_SIGMA * jax.random.normal(k_g, (n,)))
    q = s + gamma[:, None] * (c[b] - c[a])
    new = jax.vmap(log_prob, in_axes=(0, None))(q, data)
    accept = jnp.log(jax.random.uniform(k_u, (n,))) < new - lp_s  # False for NaN and -inf
    return jnp.where(accept[:, None], q, s), jnp.where(accept, new, lp_s), accept


@bounded_cache(8)
def _chunk_program(log_prob: Callable, n_walkers: int, ndim: int) -> Callable:
    """``CHUNK`` steps from ``(coords, log_p)``, the steps from ``n_active`` on leaving the
    state as it is: ``(coords, log_p, chain, log_probs, accepted)``."""
    half = n_walkers // 2
    gamma_de = 2.38 / np.sqrt(2.0 * ndim)

    def de(coords, log_p, key, data):
        k_split, k_jump, k0, k1 = jax.random.split(key, 4)
        order = jax.random.permutation(k_split, n_walkers)
        one, two = order[:half], order[half:]
        gamma0 = jnp.where(jax.random.uniform(k_jump) < JUMP_RATE, 1.0, gamma_de)
        s0, lp0, acc0 = _half(log_prob, data, coords[one], log_p[one], coords[two], k0, gamma0)
        s1, lp1, acc1 = _half(log_prob, data, coords[two], log_p[two], s0, k1, gamma0)
        new = coords.at[one].set(s0).at[two].set(s1)
        new_lp = log_p.at[one].set(lp0).at[two].set(lp1)
        return new, new_lp, jnp.zeros(n_walkers).at[one].set(acc0).at[two].set(acc1)

    def step(carry, i):
        coords, log_p, key, start, n_active, data, proposal = carry
        k_move, k_step = jax.random.split(jax.random.fold_in(key, start + i))
        if proposal is None:
            new, new_lp, accepted = de(coords, log_p, k_step, data)
        else:
            new, new_lp, accepted = jax.lax.cond(
                jax.random.uniform(k_move) < INDEPENDENT_RATE,
                lambda: _independent(log_prob, data, coords, log_p, k_step, proposal),
                lambda: de(coords, log_p, k_step, data))  # fmt: skip
        live = i < n_active
        coords, log_p = jnp.where(live, new, coords), jnp.where(live, new_lp, log_p)
        out = (coords, log_p, jnp.where(live, accepted, 0.0))
        return (coords, log_p, key, start, n_active, data, proposal), out

    def chunk(coords, log_p, key, start, n_active, data, proposal):
        carry = (coords, log_p, key, start, n_active, data, proposal)
        (coords, log_p, *_), (chain, lps, acc) = jax.lax.scan(step, carry, jnp.arange(CHUNK))
        return coords, log_p, chain, lps, acc.sum(axis=0)

    return jax.jit(chunk)


@bounded_cache(8)
def _batch_program(log_prob: Callable) -> Callable:
    return jax.jit(jax.vmap(log_prob, in_axes=(0, None)))


def run_chain(
    log_prob: Callable,
    data,
    start: np.ndarray,
    *,
    steps: int,
    seed: int,
    proposal: tuple | None = None,
    resume: Chain | None = None,
    progress: bool = False,
) -> Chain:
    """``steps`` ensemble steps in all of ``log_prob(x, data)`` (a module-level JAX
    function: the compiled program is cached by it), from the walkers ``start (n_walkers,
    ndim)``, or ``resume``'s chain continued to ``steps``."""
    t0 = time.perf_counter()
    n_walkers, ndim = start.shape
    program = _chunk_program(log_prob, n_walkers, ndim)
    if resume is None:
        coords = jnp.asarray(start, dtype=jnp.float64)
        log_p = _batch_program(log_prob)(coords, data)
        key, chains, lps, accepted = jax.random.PRNGKey(seed), [], [], np.zeros(n_walkers)
    else:
        coords, log_p = jnp.asarray(resume.chain[-1]), jnp.asarray(resume.log_prob[-1])
        key, chains, lps = resume.key, [resume.chain], [resume.log_prob]
        accepted = np.asarray(resume.accepted, dtype=np.float64)
    done = 0 if resume is None else resume.n_steps
    while done < steps:
        n = min(CHUNK, steps - done)
        coords, log_p, chain, lp, acc = program(coords, log_p, key, done, n, data, proposal)
        chains.append(np.asarray(chain)[:n])
        lps.append(np.asarray(lp)[:n])
        accepted = accepted + np.asarray(acc)
        done += n
        if progress:
            print(f"sampler: {done}/{steps} steps, {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr, flush=True)  # fmt: skip
    return Chain(np.concatenate(chains), np.concatenate(lps), accepted,
                 time.perf_counter() - t0, key)  # fmt: skip
