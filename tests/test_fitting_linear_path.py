"""A model linear in its terms is fitted in one linear solve: the same optimum, errors and
verdict as the iterative solver and as numpy's lstsq of the terms' columns; a model that
only claims to be linear falls back to the iterative solve; a repeated fit in one
process compiles nothing."""

import dataclasses

import jax
import numpy as np
import pytest
from helpers import generic_problem

import isp_jax
from isp_jax.build import build_problem
from isp_jax.data import load_input
from isp_jax.fitting import single
from isp_jax.selection.selection import design

RUN = "tests/data/auxtel_20220406.dat"


@pytest.fixture(scope="module")
def run():
    return load_input(RUN)


@pytest.fixture
def linear_solves(monkeypatch):
    """Whether each fit's linear solve was taken (True) or refused (False), in order."""
    taken, solve = [], single._linear_solve

    def recording(*args, **kwargs):
        solved = solve(*args, **kwargs)
        taken.append(solved is not None)
        return solved

    monkeypatch.setattr(single, "_linear_solve", recording)
    return taken


def _iterative(problem):
    """The fit through the optimistix solve, the linear path turned off."""
    orig = single._is_linear
    single._is_linear = lambda p: False
    try:
        return isp_jax.fit(problem)
    finally:
        single._is_linear = orig


def test_tpoint_fit_is_the_lstsq_of_the_term_columns_and_the_iterative_optimum(run, linear_solves):
    problem = build_problem(run, model="tpoint")
    got = isp_jax.fit(problem)
    assert linear_solves == [True] and got.converged
    matrix, target = design(run, problem.names)
    coef, rss, *_ = np.linalg.lstsq(matrix, target, rcond=None)
    np.testing.assert_allclose(got.value, coef, rtol=0, atol=1e-9 * np.max(np.abs(coef)))
    np.testing.assert_allclose(got.cost, rss[0], rtol=1e-9)  # sigma 1 arcsec
    cov = rss[0] / (target.size - coef.size) * np.linalg.inv(matrix.T @ matrix)
    np.testing.assert_allclose(got.covariance, cov, rtol=1e-8)
    ref = _iterative(problem)
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-8 * np.max(ref.stderr))
    np.testing.assert_allclose(got.stderr, ref.stderr, rtol=1e-8)
    assert got.verdict.to_json() == ref.verdict.to_json()


def test_masked_and_held_terms_go_through_the_linear_path(run, linear_solves):
    masked = dataclasses.replace(run, masked=run.masked | (np.arange(run.n_obs) % 7 == 0))
    problem = build_problem(masked, model="tpoint", free=["IA", "IE", "CA", "AN", "AW"],
                            fixed={"NPAE": 12.0})  # fmt: skip
    got, ref = isp_jax.fit(problem), _iterative(problem)
    assert linear_solves == [True]
    np.testing.assert_allclose(got.value, ref.value, rtol=0, atol=1e-8 * np.max(ref.stderr))
    np.testing.assert_allclose(got.residuals, ref.residuals, rtol=0, atol=1e-8)


def test_a_nonlinear_model_labelled_linear_falls_back_to_the_iterative_solve(linear_solves):
    problem = dataclasses.replace(generic_problem(np.random.default_rng(0)), model="tpoint")
    got = isp_jax.fit(problem)
    assert linear_solves == [False] and got.converged  # the linear check refused it
    ref = _iterative(problem)
    np.testing.assert_allclose(got.value, ref.value, rtol=1e-10)


def test_a_repeated_calibrate_compiles_and_lowers_nothing(linear_solves):
    """Regression: every calibrate turned the program cache on again, which emptied the
    loaded programs, so each fit lowered its program and read the persistent cache."""
    isp_jax.calibrate(RUN)
    events = []

    def listen(name, secs, **kw):
        events.append(name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        again = isp_jax.calibrate(RUN)
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert [e for e in events if "compil" in e or "lower" in e or "mlir" in e] == []
    assert again.fit.verdict.trusted and linear_solves and all(linear_solves)
