"""emcee's moves as objects (the registry :data:`MOVES`), and the differential-evolution
move in one compiled call per step.

A :class:`Move` of :data:`MOVES` (name -> object; the command line's ``--moves`` choices
and help) builds the emcee move, or weighted mixture of moves, of its name
(:meth:`Move.build`); adding a move is one subclass here and one entry of :data:`MOVES`.
``de`` is differential evolution (ter Braak 2006) with 10% of the steps at ``γ = 1``
(ter Braak's mode-jumping steps; why this mixture: :mod:`isp_jax.bayes.emcee_driver`),
``stretch`` emcee's default stretch move.

emcee's ``DEMove`` is a red-blue move (Foreman-Mackey et al. 2013): the ensemble is
split at random into two halves, and each half in turn proposes
``q = x_i + γ (x_b - x_a)`` from a random pair ``(a, b)`` of the other half, with
``γ = γ₀ (1 + σ N(0, 1))`` (ter Braak 2006; Nelson et al. 2013), and accepts when
``log p(q) - log p(x_i) > log u``. emcee evaluates the log-posterior once per half and
decides in a Python loop: two calls and a loop per step.

:class:`FusedDEMove` draws the very same random numbers from emcee's generator in the
same order (the split's shuffle; per half the pair choice, the γ normals and one
uniform per walker, none of which depends on the positions) and gives them, with the
ensemble, to one jitted program that proposes, evaluates and accepts both halves, the
second from the first's updated positions. Its chain is emcee's own ``DEMove`` chain of
the same seed, to rounding (tested step for step); emcee still drives the sampler: the
move mixture, the state, the backend and the random state are emcee's.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import emcee
import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.errors import InputError
from isp_jax.runtime.caches import bounded_cache

__all__ = ["Move", "DifferentialEvolution", "Stretch", "MOVES", "DEFAULT_MOVES", "get_move",
           "FusedDEMove"]  # fmt: skip


@bounded_cache(8)
def _nondiagonal_pairs(n: int) -> np.ndarray:
    """The ordered pairs ``(i, j)``, ``i != j``, of ``n`` walkers in emcee's order (its
    ``DEMove``'s private ``_get_nondiagonal_pairs``: lower triangle, then transposed)."""
    rows, cols = np.tril_indices(n, -1)
    return np.column_stack([np.concatenate([rows, cols]), np.concatenate([cols, rows])])


def _half(log_prob, s, c, log_p, draws):
    """Propose, evaluate and accept one half ``s`` against the other half ``c``.

    ``draws`` rows: the pair ``(a, b)`` (rows of ``c``, as floats), γ and log u. Returns the
    half's new positions, log-densities and acceptances.
    """
    a, b = draws[0].astype(jnp.int32), draws[1].astype(jnp.int32)
    # XLA's CPU code contracts `s + γ d` into a fused multiply-add (rounded once, where
    # numpy rounds twice: a quarter of the results differ by an ulp, and the chains part);
    # a select between the product and the sum stops the contraction, and the chain is
    # emcee's to the last bit (the select changes no value: s is NaN in both branches)
    step = draws[2][:, None] * (c[b] - c[a])
    q = s + jnp.where(jnp.isnan(s), 0.0, step)
    new = jax.vmap(log_prob)(q)
    accept = (0.0 + new - log_p) > draws[3]  # emcee's `f + nlp - lp > log u`, with f = 0
    flag = accept + 2 * jnp.isnan(new)  # emcee refuses a NaN density: reported to the host
    return jnp.where(accept[:, None], q, s), jnp.where(accept, new, log_p), flag


@bounded_cache(16)  # one program per density, shared by the moves of a mixture
def _step_program(log_prob: Callable) -> Callable:
    """The step on ``[coords | log p | draws]`` ordered half 0 then half 1, each walker's row
    with its half's draws for it (:func:`_half`: ``a, b, γ, log u``); returns ``[coords |
    log p | flag]`` in that order (flag: 1 when accepted, plus 2 when the proposal's density
    was NaN). One array in, one out: a call's host-to-device copies are per argument."""

    def step(packed):
        n_walkers, ndim = packed.shape[0], packed.shape[1] - 5
        n0 = n_walkers - n_walkers // 2  # emcee's split: np.arange(n) % 2, shuffled
        coords, log_p, draws = packed[:, :ndim], packed[:, ndim], packed[:, ndim + 1 :].T
        s0, lp0, acc0 = _half(log_prob, coords[:n0], coords[n0:], log_p[:n0], draws[:, :n0])
        s1, lp1, acc1 = _half(log_prob, coords[n0:], s0, log_p[n0:], draws[:, n0:])
        log_p, accepted = jnp.concatenate([lp0, lp1]), jnp.concatenate([acc0, acc1])
        return jnp.concatenate([jnp.concatenate([s0, s1]), log_p[:, None], accepted[:, None]], 1)

    # XLA's defaults: `xla_cpu_multi_thread_eigen=False` helped this program but stayed in
    # force for the process, slowing every large program after it
    return jax.jit(step)


class FusedDEMove(emcee.moves.DEMove):
    """``emcee.moves.DEMove(sigma, gamma0)`` for a JAX log-density ``log_prob(x)``
    (scalar, jittable): the same chain, both halves in one call."""

    def __init__(self, log_prob: Callable, sigma: float = 1.0e-5, gamma0: float | None = None):
        super().__init__(sigma=sigma, gamma0=gamma0)
        self._step = _step_program(log_prob)

    def _draws(self, out: np.ndarray, nc: int, random) -> None:
        """One half's draws in emcee's order (pair choice, γ, the uniforms) into the rows
        ``out`` (``(ns, 4)``: ``a, b, γ, log u`` per walker of the half)."""
        ns = out.shape[0]
        pairs = _nondiagonal_pairs(nc)
        out[:, :2] = pairs[random.randint(0, pairs.shape[0], size=ns)]  # = random.choice(len, ns)
        out[:, 2] = self.g0 * (1 + self.sigma * random.randn(ns))
        out[:, 3] = np.log(random.rand(ns))  # the same stream as emcee's ns scalar draws

    def propose(self, model, state):
        nwalkers, ndim = state.coords.shape
        if nwalkers < 2 * ndim and not self.live_dangerously:
            raise RuntimeError(
                "It is unadvisable to use a red-blue move "
                "with fewer walkers than twice the number of dimensions."
            )
        self.setup(state.coords)
        inds = np.arange(nwalkers) % 2
        if self.randomize_split:
            model.random.shuffle(inds)
        order = np.argsort(inds, kind="stable")  # half 0, then half 1, each ascending
        n0 = nwalkers - int(inds.sum())
        packed = np.empty((nwalkers, ndim + 5))
        packed[:, :ndim], packed[:, ndim] = state.coords[order], state.log_prob[order]
        self._draws(packed[:n0, ndim + 1 :], nwalkers - n0, model.random)
        self._draws(packed[n0:, ndim + 1 :], n0, model.random)
        out = np.asarray(self._step(packed))[np.argsort(order)]
        flag = out[:, ndim + 1]
        if np.any(flag > 1.5):
            raise ValueError("Probability function returned NaN")
        new = emcee.State(out[:, :ndim].copy(), log_prob=out[:, ndim].copy(), blobs=state.blobs)
        return new, flag > 0.5


@dataclass(frozen=True)
class Move(ABC):
    """An emcee move by name: :meth:`build` makes it (a move or ``[(move, weight), ...]``)."""

    name: ClassVar[str]
    help: ClassVar[str]

    @abstractmethod
    def build(self, log_prob: Callable | None = None):
        """The emcee move; ``log_prob`` (a JAX log-density, scalar and jittable) lets a move
        compile its proposals with the density (the same chain, fewer calls)."""


@dataclass(frozen=True)
class DifferentialEvolution(Move):
    """emcee's ``DEMove`` at ``γ = 2.38 / sqrt(2 ndim)`` (90%) and ``γ = 1`` (10%); with a
    JAX ``log_prob``, the same mixture of :class:`FusedDEMove`."""

    name = "de"
    help = "differential evolution (default; mixes 2-3x better per step here)"

    def build(self, log_prob: Callable | None = None):
        if log_prob is not None:
            return [(FusedDEMove(log_prob), 0.9), (FusedDEMove(log_prob, gamma0=1.0), 0.1)]
        return [(emcee.moves.DEMove(), 0.9), (emcee.moves.DEMove(gamma0=1.0), 0.1)]


@dataclass(frozen=True)
class Stretch(Move):
    """emcee's default stretch move (Goodman and Weare 2010)."""

    name = "stretch"
    help = "emcee's default stretch move"

    def build(self, log_prob: Callable | None = None):
        return emcee.moves.StretchMove()


#: emcee move name -> move (the command line's --moves choices and help)
MOVES: dict[str, Move] = {m.name: m for m in (DifferentialEvolution(), Stretch())}
#: the moves of :func:`isp_jax.bayes.sample` and ``--moves`` when none is named
DEFAULT_MOVES = DifferentialEvolution.name


def get_move(name: str) -> Move:
    """The registered move of ``name``; InputError otherwise."""
    if name not in MOVES:
        raise InputError(f"moves: unknown {name!r}; use one of {list(MOVES)}")
    return MOVES[name]
