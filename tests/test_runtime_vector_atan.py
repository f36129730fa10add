"""isp_jax.runtime.vector_atan: the vectorisable float64 atan is the same function (to 1 ulp
of the correctly rounded value, 2 of numpy's), and vector_atan_jit uses it only in its own
programs."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import isp_jax  # noqa: F401  (float64)
from isp_jax.runtime.vector_atan import _TAN_3PI_8, atan, vector_atan_jit

TINY_NORMAL = np.finfo(np.float64).tiny


def ulps(got, ref) -> np.ndarray:
    """|got - ref| in units of ref's last place (0 where both are equal or both NaN)."""
    got, ref = np.asarray(got), np.asarray(ref)
    with np.errstate(invalid="ignore"):
        d = np.abs(got - ref) / np.spacing(np.abs(ref))
    d[(got == ref) | (np.isnan(got) & np.isnan(ref))] = 0.0
    return d


def correctly_rounded(x) -> np.ndarray:
    # glibc's atan (math.atan) is an independent implementation, within 1 ulp
    return np.array([math.atan(v) for v in np.asarray(x, dtype=np.float64)])


def dense_inputs() -> np.ndarray:
    rng = np.random.default_rng(20261225)
    n = 40_000
    edges = np.array([0.66, _TAN_3PI_8, 1.0, 2.0**-27, 1e-300, TINY_NORMAL, 1e308])
    around = np.concatenate([np.nextafter(edges, 0.0), edges, np.nextafter(edges, np.inf)])
    special = [0.0, -0.0, np.inf, -np.inf, np.nan, np.finfo(np.float64).max]
    magnitudes = np.concatenate([
        rng.uniform(0.0, 3.0, n),  # all three reduction intervals
        np.exp(rng.uniform(np.log(TINY_NORMAL), np.log(1.7e308), n)),  # every binade
        around, special,
    ])  # fmt: skip
    return np.concatenate([magnitudes, -magnitudes])


def test_atan_is_correctly_rounded_to_one_ulp_over_the_float64_range():
    x = dense_inputs()
    got = np.asarray(vector_atan_jit(jnp.arctan)(x))
    ref = correctly_rounded(x)
    assert ulps(got, ref).max() <= 1.0
    assert ulps(got, np.arctan(x)).max() <= 2.0
    np.testing.assert_array_equal(np.signbit(got), np.signbit(ref))  # ±0, ±π/2 signs
    assert set(got[x == np.inf]) == {math.pi / 2} and np.isnan(got[np.isnan(x)]).all()


_PROGRAM = vector_atan_jit(jnp.arctan)


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False))
def test_atan_is_correctly_rounded_at_any_float(x):
    got = float(_PROGRAM(np.float64(x)))
    ref = math.atan(x) if not math.isnan(x) else math.nan
    assert ulps(np.array([got]), np.array([ref]))[0] <= 1.0
    assert math.copysign(1.0, got) == math.copysign(1.0, ref) or math.isnan(x)


def test_the_jnp_form_alone_is_the_same_function():
    x = dense_inputs()[::7]
    normal = (np.abs(x) >= TINY_NORMAL) | ~np.isfinite(x) | (x == 0)
    assert ulps(np.asarray(jax.jit(atan)(x)), correctly_rounded(x))[normal].max() <= 1.0


def test_subnormal_inputs_pass_through_as_with_xla():
    x = np.array([5e-324, -1e-310, 2.0**-1050])
    np.testing.assert_array_equal(np.asarray(vector_atan_jit(jnp.arctan)(x)), x)


def test_program_uses_the_vectorised_form_and_a_users_jit_keeps_xlas():
    x = jnp.linspace(-4.0, 4.0, 1024)
    ours = vector_atan_jit(lambda v: jnp.sin(v) + jnp.arctan(v))
    np.testing.assert_allclose(ours(x), np.sin(x) + np.arctan(x), rtol=0, atol=4.5e-16)
    vector_atan_jit(jnp.arctan)(x)  # the same function and shape, compiled with ours first
    compiled = jax.jit(jnp.arctan).lower(x).compile().as_text()
    assert "atan2(" in compiled  # the user's program: XLA's arc tangent, as before
    from isp_jax.runtime.vector_atan import _lowering

    if _lowering() is not None:  # this JAX has lowering overrides: ours has no atan op
        text = jax.jit(jnp.arctan).trace(x).lower(_private_parameters=_lowering())
        assert "atan" not in text.compile().as_text().split("ENTRY")[1]


def test_other_dtypes_keep_xlas_lowering():
    x32 = np.linspace(-3, 3, 257, dtype=np.float32)
    got = vector_atan_jit(jnp.arctan)(x32)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, jax.jit(jnp.arctan)(x32))


def test_options_an_xla_rejects_fall_back_to_its_defaults():
    x = np.linspace(-3.0, 3.0, 33)
    program = vector_atan_jit(jnp.arctan, cpu_compiler_options={"xla_cpu_no_such_option": ""})
    assert ulps(program(x), correctly_rounded(x)).max() <= 1.0


def test_derivatives_are_the_primitives():
    x = np.linspace(-5.0, 5.0, 101)
    grad = vector_atan_jit(jax.grad(lambda v: jnp.sum(jnp.arctan(v) ** 2)))(x)
    np.testing.assert_allclose(grad, 2 * np.arctan(x) / (1 + x**2), rtol=1e-14, atol=1e-16)


def test_one_program_per_signature_and_outer_traces_inline():
    calls = []

    def f(v):
        calls.append(v.shape)  # traced once per signature
        return jnp.arctan(v)

    g = vector_atan_jit(f)
    for _ in range(3):
        g(jnp.ones(4))
    g(jnp.ones(5))
    assert calls == [(4,), (5,)]
    np.testing.assert_allclose(jax.jit(lambda v: g(v) * 2)(jnp.ones(3)), 2 * np.arctan(1.0))
    with pytest.raises(TypeError, match="static"):
        vector_atan_jit(f, static_argnums=0)


@pytest.mark.parametrize("rows", [1, 37])
def test_eta_surface_is_numpys_closed_form_to_1e_12_rad(rows):
    from isp_jax.sweep import pose_surface

    omega = np.linspace(-180.0, 180.0, 301)
    alpha = np.linspace(-90.0, 90.0, 211)
    got = np.deg2rad(pose_surface("eta", omega, alpha, chunk_size=rows * omega.size))
    om, al = np.deg2rad(omega)[None, :], np.deg2rad(alpha)[:, None]
    expected = om - 2.0 * np.arcsin(np.sin(0.5 * om) * np.cos(al))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
