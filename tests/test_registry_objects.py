"""Criteria, samplers and moves are objects: adding one is one class and one registry entry.

A new design criterion (the largest variance of one term, "MV": Atkinson, Donev and Tobias
2007, sec. 10.9) and a new sampler (independent draws from the least-squares Laplace
approximation, exact for a linear-Gaussian posterior) are written here as one class each
and registered; ``design(...)``, ``sample(...)`` and the command line's choices take them
with no other change, and their results are checked against numpy and the analytic
posterior.
"""

from dataclasses import dataclass

import emcee
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax.bayes import sample
from isp_jax.bayes.moves import MOVES
from isp_jax.bayes.registry import SAMPLERS, Drawn, Sampler
from isp_jax.cli import _build_parser
from isp_jax.design import design
from isp_jax.design.criteria import CRITERIA, Criterion
from isp_jax.problem import Problem, ProblemInfo


@dataclass(frozen=True)
class MinimaxVariance(Criterion):
    """``max_i C_ii``: the largest variance of one term."""

    name = "MV"
    help = "MV-optimal: minimise the largest variance of one term"

    def of(self, cov, logdet, sens, xp):
        return xp.max(xp.diagonal(cov, axis1=-2, axis2=-1), axis=-1)


@pytest.fixture
def mv(monkeypatch):
    monkeypatch.setitem(CRITERIA, MinimaxVariance.name, MinimaxVariance())
    return CRITERIA["MV"]


def _choices(argv, flag):
    sub = next(a for a in _build_parser(argv)._actions if a.dest == "command")
    parser = sub.choices[argv[0]]
    return next(a for a in parser._actions if flag in a.option_strings).choices


def test_a_registered_criterion_plans_a_design_and_is_a_cli_choice(mv):
    d = design(setup="altaz", n_poses=10, envelope="-60:60,10:70", criterion="mv",
               restarts=1, refine_steps=0)  # fmt: skip
    assert d.criterion == "MV" and d.to_json()["criterion"] == "MV"
    variances = np.array(list(d.result.stderr_arcsec.values())) ** 2  # the uncertainty rule
    assert d.result.criterion_value == pytest.approx(variances.max(), rel=1e-9)
    # the exchange minimised it: better than the same number of poses spread uniformly
    assert d.result.criterion_value < d.baselines["uniform"].criterion_value
    assert "MV" in _choices(["design"], "--criterion")


def test_a_registered_criterion_is_differentiable_for_the_refinement(mv):
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(20, 4))
    info = jac.T @ jac
    want = np.max(np.diag(np.linalg.inv(info)))
    assert float(mv.traced(info)) == pytest.approx(want, rel=1e-10)
    assert float(mv.log_traced(info)) == pytest.approx(np.log(want), rel=1e-10)
    assert mv.values(np.zeros((4, 4))) == np.inf  # singular: not identifiable


@dataclass(frozen=True)
class Laplace(Sampler):
    """Independent draws from ``N(centre, laplace covariance)`` of the least-squares fit."""

    name = "laplace"
    help = "independent draws from the Laplace approximation"
    steps = 2000
    burn = 0
    rhat_max = 1.01

    def draw(self, logpost, start, request):
        rng = np.random.default_rng(request.seed)
        chol = np.linalg.cholesky(start.laplace_covariance)
        z = rng.standard_normal((request.steps, start.walkers.shape[0], logpost.ndim))
        chain = start.center + z @ chol.T
        log_prob = np.asarray(logpost.batch(chain.reshape(-1, logpost.ndim)))
        return Drawn(chain, log_prob.reshape(chain.shape[:2]), 0, 1.0, {"draws": "iid"})


def _linear_problem(sigma=2.0, n=40):
    """``y = X θ + noise`` with a known σ: under sample()'s default Normal(0, 600) priors
    the posterior is Gaussian with the precision ``XᵀX/σ² + I/600²``."""
    x = np.linspace(-1.0, 1.0, n)
    X = np.stack([10 + 0 * x, 10 * x + 8, 10 * x**2], axis=1)
    y = X @ np.array([12.0, -7.0, 3.0]) + np.random.default_rng(1).normal(0.0, sigma, n)
    data = {"X": jnp.asarray(X), "y": jnp.asarray(y), "sigma": jnp.full(n, sigma),
            "mask": jnp.ones(n)}  # fmt: skip
    problem = Problem(names=("a", "b", "c"), units=("arcsec",) * 3,
                      residual_fn=lambda th, d: d["y"] - d["X"] @ th, data=data,
                      channels=np.array(["az"] * n), theta0=jnp.zeros(3), model="linear",
                      info=ProblemInfo(sigma_stated=True))  # fmt: skip
    cov = np.linalg.inv(X.T @ X / sigma**2 + np.eye(3) / 600.0**2)
    return problem, cov @ X.T @ y / sigma**2, cov


def test_a_registered_sampler_is_sampled_and_diagnosed_with_no_other_change(monkeypatch):
    monkeypatch.setitem(SAMPLERS, Laplace.name, Laplace())
    problem, mean, cov = _linear_problem()
    post = sample(problem, sampler="laplace", seed=2, chains=4)
    assert post.meta["sampler"] == "laplace" and post.diagnostics.sampler == "laplace"
    assert post.samples.shape == (2000 * 4, 3)  # its own default steps, no burn-in
    assert post.converged, post.diagnostics.message
    # 8000 independent draws: the mean within 4 standard errors, the sds within 4 of theirs
    sd, n = np.sqrt(np.diag(cov)), len(post.samples)
    assert np.all(np.abs(post.samples.mean(axis=0) - mean) < 4 * sd / np.sqrt(n))
    assert np.all(np.abs(post.samples.std(axis=0) / sd - 1) < 4 / np.sqrt(2 * n))
    assert "laplace" in _choices(["sample"], "--sampler")


def test_every_move_builds_an_emcee_move_or_a_weighted_mixture():
    for move in MOVES.values():
        built = move.build()
        mixture = built if isinstance(built, list) else [(built, 1.0)]
        assert all(isinstance(m, emcee.moves.Move) for m, _ in mixture)
        assert sum(w for _, w in mixture) == pytest.approx(1.0)


def test_registry_option_takes_registries_of_objects_and_of_help_strings():
    import argparse

    from isp_jax.cli.options import registry_option

    parser = argparse.ArgumentParser()
    registry_option(parser, "--criterion", CRITERIA, default="D", what="criterion",
                    type=str.upper)  # fmt: skip
    registry_option(parser, "--colour", {"red": "warm", "blue": "cold"}, default=None,
                    what="colour")  # fmt: skip
    args = parser.parse_args(["--criterion", "g", "--colour", "blue"])
    assert (args.criterion, args.colour) == ("G", "blue")
    text = " ".join(parser.format_help().split())  # argparse wraps the help
    assert all(f"{c.name}: {c.help}" in text for c in CRITERIA.values())
    assert "red: warm" in text
    with pytest.raises(SystemExit):
        parser.parse_args(["--criterion", "Z"])
