"""The hierarchical model's compiled ensemble sampler (``isp_jax.selection.night_sampler``):
its draws against the analytic moments of a correlated Gaussian and of a skewed density,
with and without the independence moves, and a continued chain being one chain."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

from isp_jax.bayes.diagnostics import autocorr_time
from isp_jax.selection import night_sampler as S

COV = np.array([[1.0, 0.8, 0.0], [0.8, 1.0, -0.3], [0.0, -0.3, 2.0]])
MEAN = np.array([1.0, -2.0, 0.5])


def gaussian(x, data):
    mean, prec = data
    r = x - mean
    return -0.5 * r @ prec @ r


def skewed(x, data):
    """``log x_0 ~ N(0, 1)`` in ``x_0``'s log (a Gamma-like skew), ``x_1 | x_0 ~ N(x_0, 1)``."""
    del data
    return -0.5 * x[0] ** 2 + x[0] - 0.5 * (x[1] - jnp.exp(x[0])) ** 2


def _moments_within_error(chain, burn, mean, cov):
    flat = chain.chain[burn:].reshape(-1, chain.chain.shape[-1])
    tau = np.max(autocorr_time(chain.chain[burn:]))
    n_eff = flat.shape[0] / tau
    se = np.sqrt(np.diag(cov) / n_eff)
    assert np.all(np.abs(flat.mean(0) - mean) < 5 * se)
    assert np.allclose(
        np.cov(flat, rowvar=False), cov, atol=8 * np.max(np.diag(cov)) / np.sqrt(n_eff)
    )


@pytest.mark.slow  # two compilations of the chunk program: seconds
def test_draws_have_the_gaussian_moments_with_and_without_independence_moves():
    data = (jnp.asarray(MEAN), jnp.asarray(np.linalg.inv(COV)))
    start = np.random.default_rng(0).normal(size=(16, 3)) * 0.1
    de = S.run_chain(gaussian, data, start, steps=2000, seed=1)
    _moments_within_error(de, 500, MEAN, COV)
    # a deliberately poor proposal (off-centre, too narrow): still the target's moments
    proposal = (jnp.asarray(MEAN + 0.5), jnp.asarray(0.7 * np.linalg.cholesky(COV)), 4.0)
    mixed = S.run_chain(gaussian, data, start, steps=2000, seed=2, proposal=proposal)
    _moments_within_error(mixed, 500, MEAN, COV)
    assert 0.1 < mixed.acceptance < 1.0


@pytest.mark.slow
def test_skewed_density_and_a_continued_chain_is_the_chain_drawn_at_once():
    start = np.random.default_rng(3).normal(size=(12, 2)) * 0.1
    proposal = (jnp.asarray([0.5, 1.5]), jnp.asarray(np.diag([1.0, 2.0])), 4.0)
    whole = S.run_chain(skewed, None, start, steps=3000, seed=4, proposal=proposal)
    # x_0 ~ N(1, 1) (the density above); E[x_1] = E[exp x_0] = e^1.5
    flat = whole.chain[750:].reshape(-1, 2)
    assert abs(flat[:, 0].mean() - 1.0) < 0.1 and abs(flat[:, 0].std() - 1.0) < 0.1
    assert abs(np.mean(flat[:, 0] < 1.0 + norm.ppf(0.9)) - 0.9) < 0.03
    part = S.run_chain(skewed, None, start, steps=1200, seed=4, proposal=proposal)
    rest = S.run_chain(skewed, None, start, steps=3000, seed=4, proposal=proposal, resume=part)
    assert rest.chain.shape == whole.chain.shape
    np.testing.assert_allclose(rest.chain, whole.chain, rtol=1e-9, atol=1e-9)
