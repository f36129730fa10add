"""Rotation decompositions: the paper's (eqs 30-33) and the exact swing-twist."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from isp_jax import Quaternion, rotation
from isp_jax.algebra.quaternion import qrotate

# jitted once per shape: eager dispatch of the many small ops is slow on this machine
paper_decomposition = jax.jit(rotation.paper_decomposition)
swing_twist = jax.jit(rotation.swing_twist)
twist_angle = jax.jit(rotation.twist_angle)
swing_angle = jax.jit(rotation.swing_angle)

Y = np.array([0.0, 1.0, 0.0])


def _paper_q(theta, alpha):
    """Eq. 30's ``Q_OP = cos θ + (j cos α + k sin α) sin θ``."""
    theta, alpha = np.broadcast_arrays(theta, alpha)
    s = np.sin(theta)
    return np.stack([np.cos(theta), 0 * s, np.cos(alpha) * s, np.sin(alpha) * s], axis=-1)


def _random_unit(rng, shape, dim):
    x = rng.normal(size=(*shape, dim))
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def test_eq33_paper_decomposition_closed_form(rng):
    theta = rng.uniform(0.0, 0.5 * np.pi - 1e-3, 200)
    alpha = rng.uniform(0.0, 0.5 * np.pi, 200)
    rotating, spinning = paper_decomposition(_paper_q(theta, alpha), Y)
    np.testing.assert_allclose(rotating, 2 * np.arcsin(np.sin(theta) * np.sin(alpha)), atol=1e-12)
    np.testing.assert_allclose(spinning, 2 * np.arcsin(np.sin(theta) * np.cos(alpha)), atol=1e-12)


def test_eq33_sin2_gamma_plus_sin2_delta_is_sin2_theta(rng):
    q = _random_unit(rng, (100,), 4)
    q = np.where(q[:, :1] < 0, -q, q)
    v = _random_unit(rng, (100,), 3)
    rotating, spinning = (np.asarray(x) for x in paper_decomposition(q, v))
    sin2_theta = 1.0 - q[:, 0] ** 2
    np.testing.assert_allclose(
        np.sin(rotating / 2) ** 2 + np.sin(spinning / 2) ** 2, sin2_theta, atol=1e-12
    )


def test_rotating_angle_is_angle_between_v_and_its_image(rng):
    """2γ = ∠AOB exactly (the paper's Figure 5), and it equals the swing angle."""
    q = _random_unit(rng, (100,), 4)
    v = _random_unit(rng, (100,), 3)
    image = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply(v)
    angle = np.arccos(np.clip(np.sum(image * v, axis=-1), -1, 1))
    rotating, _ = paper_decomposition(q, v)
    np.testing.assert_allclose(rotating, angle, atol=1e-7)
    np.testing.assert_allclose(swing_angle(q, v), angle, atol=1e-7)


@jax.jit
def _swing_twist_parts(q, v):
    """What the recomposition test checks, in one program per shape (the quaternion
    methods op by op compiled a dozen programs per shape)."""
    swing, twist = rotation.swing_twist(q, v)
    return (swing * twist).wxyz, twist.vector, twist.rotate(v), swing.vector, twist.norm()


@pytest.mark.parametrize("shape", [(), (1,), (5,), (3, 1, 2)])
def test_swing_twist_recompose_q_with_twist_about_v_and_swing_perpendicular(shape, rng):
    q = _random_unit(rng, shape, 4)
    v = _random_unit(rng, shape, 3)
    recomposed, twist_vector, v_twisted, swing_vector, twist_norm = _swing_twist_parts(q, v)
    q_pos = np.where(q[..., :1] < 0, -q, q)
    np.testing.assert_allclose(recomposed, q_pos, atol=1e-13)
    # twist axis is v: its vector part is parallel to v and it leaves v fixed
    np.testing.assert_allclose(np.cross(twist_vector, v), 0.0, atol=1e-13)
    np.testing.assert_allclose(v_twisted, v, atol=1e-13)
    # swing axis perpendicular to v
    np.testing.assert_allclose(np.sum(swing_vector * v, axis=-1), 0.0, atol=1e-13)
    np.testing.assert_allclose(twist_norm, 1.0, atol=1e-13)


def test_twist_angle_closed_form_and_paper_spin_gap(rng):
    """Exact twist 2 atan(tan θ cos α) (docs/paper_errata.md 4); gap to eq. 33: θ³ cos α sin²α."""
    theta = rng.uniform(0.0, 1.4, 100)
    alpha = rng.uniform(0.0, 0.5 * np.pi, 100)
    q = _paper_q(theta, alpha)
    np.testing.assert_allclose(
        twist_angle(q, Y), 2 * np.arctan(np.tan(theta) * np.cos(alpha)), atol=1e-12
    )
    _, twist = swing_twist(q, Y)
    np.testing.assert_allclose(
        2 * np.arctan2(twist.vector[:, 1], twist.scalar), twist_angle(q, Y), atol=1e-12
    )
    small = np.logspace(-3, -1.5, 5)
    a = 0.7
    gap = np.asarray(
        twist_angle(_paper_q(small, a), Y) - paper_decomposition(_paper_q(small, a), Y)[1]
    )
    np.testing.assert_allclose(gap, small**3 * np.cos(a) * np.sin(a) ** 2, rtol=1e-2)


def test_both_decompositions_agree_to_the_order_the_paper_neglects(rng):
    """Paper spin = exact twist + O(θ³); rotating angle = swing angle exactly."""
    v = _random_unit(rng, (50,), 3)
    axis = _random_unit(rng, (50,), 3)
    for half_angle in (1e-2, 1e-3):
        q = np.concatenate([np.full((50, 1), np.cos(half_angle)), np.sin(half_angle) * axis], -1)
        rot, spin = paper_decomposition(q, v)
        # |gap| ~ θ³ cos α sin² α <= 2 / (3 sqrt 3) θ³ = 0.385 θ³
        assert np.max(np.abs(spin - twist_angle(q, v))) < 0.39 * half_angle**3
        np.testing.assert_allclose(rot, swing_angle(q, v), atol=1e-12)


def test_pure_twist_and_pure_swing():
    about_y = Quaternion.from_axis_angle(Y, 0.8).wxyz
    rot, spin = paper_decomposition(about_y, Y)
    assert abs(float(rot)) < 1e-12 and abs(float(spin) - 0.8) < 1e-12
    about_z = Quaternion.from_axis_angle(np.array([0.0, 0.0, 1.0]), 0.8).wxyz
    rot, spin = paper_decomposition(about_z, Y)
    assert abs(float(rot) - 0.8) < 1e-12 and abs(float(spin)) < 1e-12
    swing, twist = swing_twist(about_z, Y)
    np.testing.assert_allclose(twist.wxyz, [1, 0, 0, 0], atol=1e-15)


@jax.jit
def _total_value_and_grad(q):
    def total(q):
        s, t = rotation.swing_twist(q, Y)
        rot, spin = rotation.paper_decomposition(q, Y)
        return jnp.sum(s.wxyz) + jnp.sum(t.wxyz) + rot + spin + rotation.twist_angle(q, Y)

    return jax.value_and_grad(total)(q)


def test_degenerate_points_are_finite_in_value_and_gradient():
    half_turn_perp = jnp.array([0.0, 0.0, 0.0, 1.0])  # turns y to -y: twist undefined
    half_turn_about_v = jnp.array([0.0, 0.0, 1.0, 0.0])  # cos θ = 0: eq. 33 reads 0/0
    identity = jnp.array([1.0, 0.0, 0.0, 0.0])
    for q in (half_turn_perp, half_turn_about_v, identity):
        swing, twist = swing_twist(q, Y)
        np.testing.assert_allclose((swing * twist).wxyz, q, atol=1e-15)

        value, grad = _total_value_and_grad(q)
        assert np.isfinite(value) and np.all(np.isfinite(grad))
    np.testing.assert_allclose(swing_twist(half_turn_perp, Y)[1].wxyz, [1, 0, 0, 0])
    assert abs(float(paper_decomposition(half_turn_about_v, Y)[1]) - np.pi) < 1e-7


def test_gradients_match_finite_differences(rng):
    q0 = jnp.asarray(_random_unit(rng, (), 4))
    v = jnp.asarray(_random_unit(rng, (), 3))

    def f(q):
        return jnp.stack([*rotation.paper_decomposition(q, v), rotation.twist_angle(q, v)])

    h = 1e-6

    @jax.jit
    def jac_and_fd(q):
        steps = h * jnp.eye(4)
        return jax.jacfwd(f)(q), (jax.vmap(f)(q + steps) - jax.vmap(f)(q - steps)).T / (2 * h)

    jac, fd = jac_and_fd(q0)
    np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_accepts_quaternion_type_and_double_cover(rng):
    q = _random_unit(rng, (4,), 4)
    v = _random_unit(rng, (4,), 3)
    for a, b in zip(paper_decomposition(Quaternion(q), v), paper_decomposition(-q, v), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-13)
    np.testing.assert_allclose(qrotate(q, v), Quaternion(q).rotate(v), atol=1e-15)
