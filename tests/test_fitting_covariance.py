"""The one uncertainty rule: numpy and traced entries agree with each other, with scipy's
Jacobian-based covariance and with the analytic linear-Gaussian covariance; fit and the
posterior's start agree on identifiability and standard errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize as so
from helpers import generic_problem

from isp_jax.bayes import sample
from isp_jax.fitting import fit
from isp_jax.information.covariance import (
    RANK_RTOL,
    predicted_covariance,
    residual_variance,
    traced_residual_variance,
    traced_uncertainty,
    uncertainty,
)
from isp_jax.information.identifiability import DEFAULT_RTOL
from isp_jax.problem import Problem

SIGMA = 2.0
X = np.linspace(-1.0, 1.0, 40)


def _jacobians(rng):
    base = rng.normal(size=(30, 4))
    return {
        "well_conditioned": base,
        "badly_scaled_columns": base * [1e-4, 1.0, 1e3, 1e6],
        "near_the_tolerance": np.column_stack([base[:, :3], base[:, 0] + 1e-5 * base[:, 3]]),
        "duplicate_column": np.column_stack([base[:, :3], -2.0 * base[:, 1]]),
        "zero_column": np.column_stack([base[:, :3], np.zeros(30)]),
    }


def test_rank_tolerance_is_the_identifiability_rule():
    assert RANK_RTOL == DEFAULT_RTOL == 1e-6


@pytest.mark.parametrize(
    "case",
    ["well_conditioned", "badly_scaled_columns", "near_the_tolerance", "duplicate_column",
     "zero_column"],
)  # fmt: skip
def test_numpy_and_traced_entries_agree(rng, case):
    jac = _jacobians(rng)[case]
    names = ("a", "b", "c", "d")
    unc = uncertainty(jac, names, s2=2.5)
    traced = jax.jit(traced_uncertainty)(jnp.asarray(jac), 2.5)
    assert bool(traced["identifiable"]) == unc.identifiability.identifiable
    assert unc.identifiability.identifiable == (case in {"well_conditioned", "badly_scaled_columns",
                                                        "near_the_tolerance"})  # fmt: skip
    if unc.identifiability.identifiable:
        np.testing.assert_allclose(traced["stderr"], unc.stderr, rtol=1e-9)
        np.testing.assert_allclose(unc.stderr_or_inf, unc.stderr)
        # the rule is s2 (J^T J)^-1 = s2 J⁺ J⁺ᵀ, here from numpy's pseudo-inverse of the
        # unscaled J (not the normal equations, which square the condition number)
        pinv = np.linalg.pinv(jac, rcond=1e-15)
        np.testing.assert_allclose(unc.covariance, 2.5 * pinv @ pinv.T, rtol=1e-6)
        np.testing.assert_allclose(traced["cond"], unc.identifiability.condition_number)
    else:
        assert unc.covariance is None and unc.stderr is None and unc.correlation is None
        assert np.isnan(traced["stderr"]).all()
        assert np.isinf(unc.stderr_or_inf[list(names).index("d")])


def test_covariance_matches_scipy_least_squares_finite_difference_jacobian(rng):
    """scipy's own (3-point) Jacobian at its optimum gives s2 (J^T J)^-1: the same numbers."""
    problem = generic_problem(rng)
    white = jax.jit(problem.whitened)
    tight = {"xtol": 1e-15, "ftol": 1e-15, "gtol": 1e-15}
    ref = so.least_squares(
        lambda t: np.asarray(white(jnp.asarray(t))), problem.theta0, jac="3-point", **tight
    )
    dof = 63 - 4
    s2 = float(np.sum(ref.fun**2)) / dof
    scipy_cov = s2 * np.linalg.inv(ref.jac.T @ ref.jac)
    ours = predicted_covariance(problem, ref.x)  # s2 = 1 at the problem's sigma
    np.testing.assert_allclose(s2 * ours.covariance, scipy_cov, rtol=1e-6)
    result = fit(problem)
    np.testing.assert_allclose(result.covariance, scipy_cov, rtol=1e-6)
    # the traced entries jitted, as the batch runs them (op by op: 44 programs compiled)
    jac = np.asarray(jax.jit(jax.jacfwd(problem.whitened))(jnp.asarray(ref.x)))
    traced = jax.jit(lambda j, chi2: traced_uncertainty(j, traced_residual_variance(chi2, dof)))(
        jnp.asarray(jac), s2 * dof
    )
    np.testing.assert_allclose(traced["stderr"], np.sqrt(np.diag(scipy_cov)), rtol=1e-6)
    assert residual_variance(s2 * dof, dof) == pytest.approx(s2)
    assert residual_variance(1.0, 0) is None and np.isnan(traced_residual_variance(1.0, 0))


def linear_problem(design, seed=1, names=("a", "b", "c")):
    """y = X theta + N(0, SIGMA²) with SIGMA known: the covariance is SIGMA² (XᵀX)⁻¹ exactly."""
    X_ = design(X)
    y = X_ @ np.array([12.0, -7.0, 3.0]) + np.random.default_rng(seed).normal(0, SIGMA, X.size)
    data = {"X": jnp.asarray(X_), "y": jnp.asarray(y), "sigma": jnp.full(X.size, SIGMA),
            "mask": jnp.ones(X.size)}  # fmt: skip
    return Problem(
        names=names, units=("arcsec",) * 3, residual_fn=lambda th, d: d["y"] - d["X"] @ th,
        data=data, channels=np.array(["az"] * X.size), theta0=jnp.zeros(3), model="linear",
    )  # fmt: skip


def identified(x):
    return np.stack([10 + 0 * x, 10 * x + 8, 10 * x**2], axis=1)


def pair_not_separable(x):
    return np.stack([10 * x, 10 * x, 10 * x**2], axis=1)  # only a + b is measured


def test_predicted_covariance_is_the_analytic_linear_gaussian_one():
    problem = linear_problem(identified)
    X_ = identified(X)
    expect = SIGMA**2 * np.linalg.inv(X_.T @ X_)
    got = predicted_covariance(problem, np.zeros(3))
    np.testing.assert_allclose(got.covariance, expect, rtol=1e-10, atol=1e-15)
    # another sigma: the covariance scales with sigma², with no residual-variance scaling
    half = predicted_covariance(problem, np.zeros(3), sigma=SIGMA / 2)
    np.testing.assert_allclose(half.covariance, expect / 4, rtol=1e-10, atol=1e-15)
    assert half.s2 == 1.0


def test_unseparated_pair_is_infinite_and_the_rest_keeps_its_error():
    """c is determined whatever a and b do: its error is that of the model y = s·10x + c·10x²."""
    problem = linear_problem(pair_not_separable)
    unc = predicted_covariance(problem, np.zeros(3))
    assert not unc.identifiability.identifiable and unc.covariance is None
    assert unc.identifiability.unseparated == ("a", "b")
    reduced = pair_not_separable(X)[:, 1:]
    sd_c = SIGMA * np.sqrt(np.linalg.inv(reduced.T @ reduced)[1, 1])
    assert np.isinf(unc.stderr_or_inf[:2]).all()
    assert unc.stderr_or_inf[2] == pytest.approx(sd_c, rel=1e-9)
    assert np.isinf(uncertainty(np.ones((5, 2)), ("a", "b"), s2=None).stderr_or_inf).all()


@pytest.mark.parametrize("design", [identified, pair_not_separable], ids=["identified", "pair"])
def test_fit_and_the_posterior_start_agree_on_identifiability_and_stderr(design):
    problem = linear_problem(design)
    result = fit(problem)
    post = sample(problem, steps=60, burn=10, seed=1, noise="known")  # the known-sigma start
    ident = result.identifiability
    assert np.isfinite(post.laplace_stderr).all() == ident.identifiable
    assert tuple(np.array(problem.names)[np.isinf(post.laplace_stderr)]) == ident.unseparated
    if ident.identifiable:
        # the start uses the known sigma (s2 = 1), the fit the residual variance s2
        s2 = result.residual_variance
        np.testing.assert_allclose(post.laplace_stderr, result.stderr / np.sqrt(s2), rtol=1e-8)
        np.testing.assert_allclose(post.laplace_covariance * s2, result.covariance, rtol=1e-8)
    else:
        assert result.stderr is None and post.laplace_covariance is None


def test_propagate_matches_monte_carlo_of_the_linear_map(rng):
    """diag(S C Sᵀ) is the variance of S θ for θ ~ N(0, C): checked by sampling."""
    from isp_jax.information.covariance import propagate, traced_propagate

    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.1 * np.eye(3)
    sens = rng.normal(size=(4, 3))
    draws = rng.multivariate_normal(np.zeros(3), cov, size=200_000) @ sens.T
    np.testing.assert_allclose(propagate(sens, cov), draws.var(axis=0), rtol=0.02)
    np.testing.assert_allclose(traced_propagate(sens, cov), propagate(sens, cov), rtol=1e-12)
