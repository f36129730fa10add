"""FusedDEMove: emcee's DEMove chain, both halves of a step in one compiled call."""

from __future__ import annotations

import emcee
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax.bayes.emcee_driver import make_moves
from isp_jax.bayes.moves import FusedDEMove

_A = np.array([[2.0, 0.6, 0.0], [0.6, 1.0, -0.3], [0.0, -0.3, 0.5]])


def _log_prob_jax(x):
    return -0.5 * x @ jnp.asarray(_A) @ x


def _log_prob_numpy(xs):
    return -0.5 * np.einsum("wi,ij,wj->w", xs, _A, xs)


def _chain(moves, n_walkers: int, steps: int, seed: int):
    start = np.random.default_rng(seed).normal(size=(n_walkers, 3))
    sampler = emcee.EnsembleSampler(n_walkers, 3, _log_prob_numpy, vectorize=True, moves=moves)
    sampler.random_state = np.random.RandomState(seed).get_state()
    sampler.run_mcmc(start, steps)
    return sampler


@pytest.mark.parametrize("n_walkers", [8, 11])  # equal halves, and halves of 6 and 5
def test_fused_chain_is_emcees_demove_chain(n_walkers):
    """Same seed, same start: the same positions (bit for bit), log-densities, acceptances
    and random state after 200 steps of the 90/10 mixture of γ₀ = 2.38/√(2d) and γ₀ = 1."""
    ref = _chain(make_moves("de"), n_walkers, 200, 3)
    fused = _chain(make_moves("de", _log_prob_jax), n_walkers, 200, 3)
    assert isinstance(make_moves("de", _log_prob_jax)[0][0], FusedDEMove)
    np.testing.assert_array_equal(fused.get_chain(), ref.get_chain())  # bit for bit
    np.testing.assert_allclose(fused.get_log_prob(), ref.get_log_prob(), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fused.backend.accepted, ref.backend.accepted)
    assert 0.1 < fused.acceptance_fraction.mean() < 0.9  # the test exercises both outcomes
    for a, b in zip(fused.random_state, ref.random_state, strict=True):
        np.testing.assert_array_equal(a, b)


def test_fused_move_samples_the_target():
    """Posterior covariance of the Gaussian target (inverse of A) within Monte Carlo error."""
    sampler = _chain(make_moves("de", _log_prob_jax), 16, 3000, 5)
    samples = sampler.get_chain(discard=500, flat=True)
    cov = np.linalg.inv(_A)
    np.testing.assert_allclose(samples.mean(0), 0.0, atol=0.12)
    np.testing.assert_allclose(np.cov(samples.T), cov, atol=0.15 * np.max(np.diag(cov)))


def test_fused_move_rejects_nan_density():
    def nan_prob(x):
        return jnp.where(x[0] > 10.0, 0.0, jnp.nan)

    with pytest.raises(ValueError, match="NaN"):
        emcee.EnsembleSampler(
            8, 3, lambda xs: np.zeros(len(xs)), vectorize=True, moves=FusedDEMove(nan_prob)
        ).run_mcmc(np.random.default_rng(0).normal(size=(8, 3)), 2)


def test_fused_move_keeps_emcees_walker_rule():
    with pytest.raises(RuntimeError, match="fewer walkers"):
        emcee.EnsembleSampler(
            4, 3, _log_prob_numpy, vectorize=True, moves=FusedDEMove(_log_prob_jax)
        ).run_mcmc(np.random.default_rng(0).normal(size=(4, 3)), 2)
