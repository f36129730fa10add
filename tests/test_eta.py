"""η of eq. 34: closed form, symmetries, small-angle order, broadcasting, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax.models.eta import eta, eta_deg

# Jitted once per shape: called op by op each test compiled a program per primitive and
# shape (190 in this file). What is asserted is η's values; eager calls are the first
# test's, and test_eq34_broadcasts_and_jits holds the jitted η to the numpy closed form.
eta_jit, eta_deg_jit = jax.jit(eta), jax.jit(eta_deg)


def closed_form(omega, alpha):
    return omega - 2 * np.arcsin(np.sin(omega / 2) * np.cos(alpha))


def test_eq34_closed_form_at_random_angles(rng):
    omega, alpha = rng.uniform(-np.pi, np.pi, 500), rng.uniform(-np.pi / 2, np.pi / 2, 500)
    np.testing.assert_allclose(eta(omega, alpha), closed_form(omega, alpha), atol=1e-15)


def test_eq34_vanishes_without_elevation_or_azimuth(rng):
    x = rng.uniform(-1.0, 1.0, 50)
    np.testing.assert_allclose(eta_jit(x, np.zeros_like(x)), 0.0, atol=1e-15)
    np.testing.assert_allclose(eta_jit(np.zeros_like(x), x), 0.0, atol=1e-15)


def test_eq34_odd_in_omega_even_in_alpha(rng):
    omega, alpha = rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50)
    np.testing.assert_allclose(eta_jit(-omega, alpha), -eta_jit(omega, alpha), atol=1e-15)
    np.testing.assert_allclose(eta_jit(omega, -alpha), eta_jit(omega, alpha), atol=1e-15)


def test_eq34_small_angle_leading_order_is_omega_alpha_squared_over_two():
    """η = Ω α² / 2 (1 + O(h²)) for (Ω, α) = h (u, v)."""
    h = np.logspace(-3, -1, 5)
    for u, v in [(1.0, 1.0), (-0.4, 0.9)]:
        ratio = np.asarray(eta_jit(h * u, h * v)) / (h * u * (h * v) ** 2 / 2)
        assert np.all(np.abs(ratio - 1.0) < 0.1 * h**2 + 1e-9)


def test_eq34_figure7_range_extremes():
    """Over Figure 7 (Ω ±40°, α ±20°) η peaks at the corners: 40° - 2 asin(sin 20° cos 20°)."""
    corner = 40.0 - np.rad2deg(2 * np.arcsin(np.sin(np.deg2rad(20)) * np.cos(np.deg2rad(20))))
    o, a = np.meshgrid(np.linspace(-40, 40, 81), np.linspace(-20, 20, 41))
    values = np.asarray(eta_deg_jit(o, a))
    np.testing.assert_allclose(values.max(), corner, rtol=1e-12)
    np.testing.assert_allclose(values.min(), -corner, rtol=1e-12)


@pytest.mark.parametrize("shape", [(), (1,), (5,), (3, 1, 2)])
def test_eq34_broadcasts_and_jits(shape, rng):
    omega = rng.uniform(-1, 1, shape)
    alpha = rng.uniform(-0.5, 0.5, (*shape[:-1], 1) if shape else ())
    out = eta_jit(omega, alpha)
    assert out.shape == np.broadcast_shapes(omega.shape, np.shape(alpha))
    assert out.dtype == jnp.float64
    np.testing.assert_allclose(out, closed_form(omega, alpha), atol=1e-15)


def test_eq34_gradient_matches_closed_form_derivatives(rng):
    omega, alpha = rng.uniform(-1, 1, 20), rng.uniform(-0.5, 0.5, 20)
    d_omega, d_alpha = jax.jit(jax.vmap(jax.grad(eta, argnums=(0, 1))))(omega, alpha)
    s, c = np.sin(omega / 2), np.cos(alpha)
    root = np.sqrt(1 - (s * c) ** 2)
    np.testing.assert_allclose(d_omega, 1 - np.cos(omega / 2) * c / root, atol=1e-13)
    np.testing.assert_allclose(d_alpha, 2 * s * np.sin(alpha) / root, atol=1e-13)


def test_eta_deg_is_eta_in_degrees(rng):
    o, a = rng.uniform(-40, 40, 10), rng.uniform(-20, 20, 10)
    np.testing.assert_allclose(eta_deg_jit(o, a), np.rad2deg(eta_jit(np.deg2rad(o), np.deg2rad(a))))


def test_asin_form_is_numpys_arcsin_to_a_few_ulp():
    from isp_jax.models.eta import _asin

    x = np.concatenate([np.linspace(-1.0, 1.0, 200_001), [1.0 - 2**-52, -1.0 + 2**-53, 1e-300]])
    asin = jax.jit(_asin)
    got, ref = np.asarray(asin(jnp.asarray(x))), np.arcsin(x)
    ulp = np.spacing(np.abs(ref))
    assert np.max(np.abs(got - ref) / np.maximum(ulp, np.spacing(1.0) * 1e-300)) <= 4.0
    assert got[0] == -np.pi / 2 and got[200_000] == np.pi / 2
    assert np.all(np.isnan(np.asarray(asin(jnp.asarray([1.0 + 1e-15, -2.0])))))
    # its derivative is asin's, 1 / sqrt(1 - x²), away from ±1
    inner = np.linspace(-0.99, 0.99, 101)
    d = jax.jit(jax.vmap(jax.grad(_asin)))(jnp.asarray(inner))
    np.testing.assert_allclose(d, 1.0 / np.sqrt(1.0 - inner**2), rtol=1e-13)
