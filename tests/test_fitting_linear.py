"""The closed-form linear solve against independent numpy: lstsq, the ridge normal
equations, brute-force leave-one-out refits and the hat matrix built explicitly."""

import numpy as np
import pytest

from isp_jax.fitting.linear import solve_linear


def _problem(rng, n=40, p=5):
    # columns of very different sizes, as the terms' sensitivities are
    a = rng.normal(size=(n, p)) * np.logspace(-3, 2, p)
    truth = rng.normal(size=p) * 3.0
    return a, a @ truth + rng.normal(size=n)


def _brute_loo(a, y, prior):
    out = np.empty(len(y))
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        coef = np.linalg.solve(a[keep].T @ a[keep] + prior, a[keep].T @ y[keep])
        out[i] = y[i] - a[i] @ coef
    return out


def test_unpenalised_solve_matches_lstsq_and_explicit_hat_matrix():
    rng = np.random.default_rng(1)
    a, y = _problem(rng)
    sol = solve_linear(a, y, sigma=2.0)
    coef, rss, rank, _ = np.linalg.lstsq(a, y, rcond=None)
    np.testing.assert_allclose(sol.coef, coef, rtol=1e-10)
    np.testing.assert_allclose(sol.rss, rss[0], rtol=1e-10)
    assert sol.rank == rank == 5
    hat = a @ np.linalg.inv(a.T @ a) @ a.T
    np.testing.assert_allclose(sol.hat_diag, np.diag(hat), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(sol.effective_terms, 5.0, rtol=1e-10)
    np.testing.assert_allclose(sol.dof, 35.0, rtol=1e-10)
    np.testing.assert_allclose(sol.covariance, 4.0 * np.linalg.inv(a.T @ a), rtol=1e-9)
    np.testing.assert_allclose(sol.loo_residuals, _brute_loo(a, y, 0.0), rtol=1e-8)
    np.testing.assert_allclose(sol.press, np.sum(_brute_loo(a, y, 0.0) ** 2), rtol=1e-8)


@pytest.mark.parametrize("full", [False, True])
def test_prior_precision_is_the_ridge_of_the_normal_equations(full):
    rng = np.random.default_rng(2)
    a, y = _problem(rng, n=25, p=6)
    diag = np.array([0.0, 0.0, 3.0, 10.0, 0.5, 100.0])  # two unpenalised terms
    prior = np.diag(diag)
    if full:  # a correlated prior, still singular (one unpenalised direction)
        q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        prior = q @ np.diag([0.0, 1.0, 2.0, 3.0, 4.0, 50.0]) @ q.T
        prior = (prior + prior.T) / 2
    sol = solve_linear(a, y, prior_precision=prior if full else diag)
    normal = a.T @ a + prior
    np.testing.assert_allclose(sol.coef, np.linalg.solve(normal, a.T @ y), rtol=1e-9)
    np.testing.assert_allclose(sol.covariance, np.linalg.inv(normal), rtol=1e-8, atol=1e-14)
    hat = a @ np.linalg.solve(normal, a.T)
    np.testing.assert_allclose(sol.effective_terms, np.trace(hat), rtol=1e-10)
    assert sol.effective_terms < 6.0
    np.testing.assert_allclose(sol.dof, 25.0 - np.trace(hat), rtol=1e-10)
    # the shortcut r/(1-h) is exact for a ridge fit as well
    np.testing.assert_allclose(sol.loo_residuals, _brute_loo(a, y, prior), rtol=1e-8)


def test_masked_rows_are_left_out_and_predicted():
    rng = np.random.default_rng(3)
    a, y = _problem(rng, n=30, p=4)
    mask = np.ones(30, bool)
    mask[[2, 7, 19]] = False
    y[[2, 7, 19]] += 500.0  # outliers that must not move the fit
    sol = solve_linear(a, y, mask=mask)
    coef = np.linalg.lstsq(a[mask], y[mask], rcond=None)[0]
    np.testing.assert_allclose(sol.coef, coef, rtol=1e-10)
    np.testing.assert_allclose(sol.residuals, y - a @ coef, rtol=1e-9)
    assert np.all(sol.hat_diag[~mask] == 0)
    np.testing.assert_allclose(sol.loo_residuals[~mask], sol.residuals[~mask])
    np.testing.assert_allclose(sol.dof, 27.0 - 4.0, rtol=1e-10)
    brute = _brute_loo(a[mask], y[mask], 0.0)
    np.testing.assert_allclose(sol.loo_residuals[mask], brute, rtol=1e-8)


def test_rank_deficient_design_gives_lstsq_fitted_values_and_its_rank():
    rng = np.random.default_rng(4)
    a, y = _problem(rng, n=20, p=4)
    a = np.column_stack([a, a[:, 0] + 2 * a[:, 1]])  # a combination of two columns
    sol = solve_linear(a, y)
    coef, _, rank, _ = np.linalg.lstsq(a, y, rcond=None)
    assert sol.rank == rank == 4
    np.testing.assert_allclose(a @ sol.coef, a @ coef, rtol=1e-8)
    np.testing.assert_allclose(sol.effective_terms, 4.0, rtol=1e-8)


def test_a_star_that_alone_determines_a_term_has_no_loo_residual():
    a = np.column_stack([np.ones(6), np.eye(6)[:, 5]])
    y = np.arange(6.0)
    sol = solve_linear(a, y)
    assert np.isnan(sol.loo_residuals[5])
    assert np.all(np.isfinite(sol.loo_residuals[:5]))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sigma": -1.0}, "sigma"),
        ({"sigma": np.ones(10)}, "sigma"),
        ({"prior_precision": -np.ones(2)}, "prior_precision"),
        ({"prior_precision": np.ones((3, 3))}, "prior_precision"),
        ({"prior_precision": np.array([[1.0, 2.0], [0.0, 1.0]])}, "symmetric"),
        ({"prior_precision": np.array([[1.0, 2.0], [2.0, 1.0]])}, "semi-definite"),
        ({"mask": np.ones(3, bool)}, "mask"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    a = np.random.default_rng(5).normal(size=(10, 2))
    with pytest.raises(ValueError, match=match):
        solve_linear(a, np.zeros(10), **kwargs)
