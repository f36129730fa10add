"""Continuous refinement of the pose angles by the gradient of the criterion.

The exchange (:mod:`isp_jax.design.exchange`) is limited to its candidate grid.
Here each pose moves freely inside the envelope: the angles are
``x = lo + (hi - lo) · sigmoid(u)`` (a smooth box transform, so every iterate lies in the
envelope) and ``u`` follows Adam (Kingma and Ba, ICLR 2015) on

    L(u) = log-criterion(M(x)) + w · (Σ visibility excess² + Σ spacing deficit²),

with ``M(x) = M_given + Σ_i J_i(x)ᵀ J_i(x)`` from the exact model's Jacobian
(:meth:`isp_jax.design.model.DesignModel.rows`), the criterion's
:meth:`~isp_jax.design.criteria.Criterion.log_traced` (its log; D is already one), the
autocollimator's field as a soft penalty (degrees beyond
:data:`isp_jax.data.MAX_READOUT_DEG`) and the minimum spacing likewise. All
restarts run in one ``vmap``-ed, ``jit``-ed ``lax.scan`` (the step decays linearly to a
tenth), which returns the best iterate that met the constraints. The caller re-checks
every result exactly (numpy criterion, hard constraints) and keeps it only when
it is feasible and better than where it started.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from isp_jax.design.criteria import Criterion
from isp_jax.runtime.caches import bounded_cache
from isp_jax.runtime.compile_options import small_program_jit

__all__ = ["refine", "REFINE_STEPS"]

REFINE_STEPS = 150
LEARNING_RATE = 0.01
PENALTY = 100.0
#: the refinement aims this far inside the autocollimator's field (degrees) ...
MARGIN_DEG = 0.02
#: ... and this much (relative) beyond the minimum spacing, so that the exact check passes
SPACING_MARGIN = 0.01
#: logits are clipped here when a start sits on the envelope's edge
EDGE = 1e-3


def _angles(u, lo, hi):
    return lo + (hi - lo) * jax.nn.sigmoid(u)


def _gaps_deg(a, b):
    d = (a[:, None, :] - b[None, :, :]) / jnp.pi * 180.0
    d = d.at[..., 0].set((d[..., 0] + 180.0) % 360.0 - 180.0)
    return jnp.sqrt(jnp.sum(d**2, axis=-1) + 1e-12)


def _spacing_deficit(x, given, min_spacing_deg):
    """Σ (spacing - distance)² over close pairs of poses and of poses and given poses."""
    n = x.shape[0]
    gap = jnp.where(jnp.eye(n) > 0, jnp.inf, _gaps_deg(x, x))
    own = jnp.sum(jnp.maximum(min_spacing_deg - gap, 0.0) ** 2) / 2.0
    return own + jnp.sum(jnp.maximum(min_spacing_deg - _gaps_deg(x, given), 0.0) ** 2)


def _loss_fn(dm, criterion, given_info, given, sens, lo, hi, min_spacing):
    def loss(u):
        x = _angles(u, lo, hi)
        rows = dm.rows(x[:, 0], x[:, 1])
        info = given_info + jnp.einsum("kcp,kcq->pq", rows, rows)
        value = criterion.log_traced(info, sens, smooth=50.0)
        excess = dm.readout_excess_deg(x[:, 0], x[:, 1], margin_deg=MARGIN_DEG)
        spacing = _spacing_deficit(x, given, min_spacing * (1.0 + SPACING_MARGIN))
        penalty = jnp.sum(excess**2) + spacing
        return value + PENALTY * penalty, (value, penalty)

    return loss


@bounded_cache(16)
def _program(dm, criterion: Criterion, steps: int, min_spacing: float):
    def run(u0, given_info, given, sens, lo, hi):
        loss = _loss_fn(dm, criterion, given_info, given, sens, lo, hi, min_spacing)
        grad = jax.value_and_grad(loss, has_aux=True)

        def step(carry, t):
            u, m, v, best_u, best = carry
            (_, (value, penalty)), g = grad(u)
            # the best iterate that meets the constraints (with their margins) so far
            better = (penalty == 0.0) & jnp.isfinite(value) & (value < best)
            best_u, best = jnp.where(better, u, best_u), jnp.where(better, value, best)
            g = jnp.where(jnp.isfinite(g), g, 0.0)
            m = 0.9 * m + 0.1 * g
            v = 0.999 * v + 0.001 * g**2
            m_hat, v_hat = m / (1 - 0.9 ** (t + 1)), v / (1 - 0.999 ** (t + 1))
            rate = LEARNING_RATE * (0.1 + 0.9 * (1.0 - t / steps))
            return (u - rate * m_hat / (jnp.sqrt(v_hat) + 1e-8), m, v, best_u, best), None

        zeros = jnp.zeros_like(u0)
        start = (u0, zeros, zeros, u0, jnp.inf)
        (u, _, _, best_u, best), _ = jax.lax.scan(step, start, jnp.arange(steps))
        return _angles(best_u, lo, hi)

    # a small program (a few poses, R restarts): XLA's small-program options compile it in
    # about half the CPU time and run it faster, the same numbers to rounding
    return small_program_jit(jax.vmap(run, in_axes=(0, None, None, None, None, None)))


def refine(
    dm,
    criterion: Criterion,
    starts,
    given_info,
    given,
    sens,
    lo,
    hi,
    *,
    min_spacing: float = 0.0,
    steps: int = REFINE_STEPS,
) -> np.ndarray:
    """Refined poses ``(R, N, 2)`` (rad) from starts ``(R, N, 2)``; see the module docstring.

    ``given`` ``(n_given, 2)`` (rad) are poses already measured (kept apart by the
    spacing); ``sens`` is the envelope of a criterion that ``needs_envelope``
    (``(n_eval, n_channels, n_free)``; ignored by the others).
    """
    lo, hi = (jnp.asarray(v, dtype=jnp.float64) for v in (lo, hi))
    frac = np.clip((np.asarray(starts) - np.asarray(lo)) / np.asarray(hi - lo), EDGE, 1 - EDGE)
    u0 = jnp.asarray(np.log(frac) - np.log1p(-frac))
    sens = jnp.zeros((1, 1, len(dm.names))) if sens is None else jnp.asarray(sens)
    program = _program(dm, criterion, int(steps), float(min_spacing))
    given = jnp.asarray(np.asarray(given, dtype=np.float64).reshape(-1, 2))
    return np.asarray(program(u0, jnp.asarray(given_info), given, sens, lo, hi))
