"""The scale-aware spread priors of the hierarchical model
(:func:`isp_jax.selection.hierarchical.nights_spread_scales`): the half-Cauchy scale of each
term's night-to-night spread is the spread the nights' own fits show, never below what one
night measures, from determined nights only."""

import numpy as np
import pytest

from isp_jax.errors import InputError
from isp_jax.selection import hierarchical as H


def _nights(rng, theta, n_rows=40, noise=1.0):
    out = []
    for t in theta:
        x = rng.normal(size=(n_rows, t.size))
        out.append((x, x @ t + noise * rng.normal(size=n_rows)))
    return out


def test_scale_follows_a_large_spread():
    rng = np.random.default_rng(0)
    tau = np.array([50.0, 5.0, 0.5])
    theta = tau * rng.normal(size=(60, 3))
    scales = H.nights_spread_scales(_nights(rng, theta, noise=0.01), np.ones(3))
    # 60 nights: the sample SD of a normal scatters by 1/sqrt(2 * 59) = 9 % of tau
    np.testing.assert_allclose(scales, tau, rtol=0.3)


def test_scale_never_below_one_nights_standard_error():
    rng = np.random.default_rng(1)
    theta = np.zeros((6, 2))  # no spread at all: each night differs by its noise only
    designs = _nights(rng, theta, n_rows=30, noise=2.0)
    scales = H.nights_spread_scales(designs, np.ones(2))
    # the SE of a coefficient of 30 unit-normal rows at noise 2 is about 2 / sqrt(30)
    se = 2.0 / np.sqrt(30)
    assert np.all(scales >= 0.6 * se) and np.all(scales <= 1.8 * se)


def test_undetermined_nights_are_left_out_and_too_few_fall_back():
    rng = np.random.default_rng(2)
    theta = rng.normal(size=(3, 4)) * 10
    good = _nights(rng, theta[:1])
    few = [(np.ones((6, 4)), np.zeros(6)), (rng.normal(size=(3, 4)), np.zeros(3))]  # rank, dof
    fallback = np.array([60.0, 10.0, 10.0, 10.0])
    np.testing.assert_array_equal(H.nights_spread_scales(good + few, fallback), fallback)
    two = good + _nights(rng, theta[1:2])
    assert not np.array_equal(H.nights_spread_scales(two + few, fallback), fallback)
    np.testing.assert_allclose(H.nights_spread_scales(two + few, fallback),
                               H.nights_spread_scales(two, fallback))  # fmt: skip


def test_unknown_spread_prior_is_refused():
    with pytest.raises(InputError, match="spread_prior"):
        H.sample_nights([None, None], spread_prior="wide")
