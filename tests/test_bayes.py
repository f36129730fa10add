"""Posterior sampling: analytic linear-Gaussian posterior, NaN -> -inf, support,
determinism, checkpoint + resume, sampled noise, non-Gaussian detection, the report."""

import json
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax.bayes import Normal, Uniform, parse_prior, sample
from isp_jax.bayes.emcee_driver import load_checkpoint
from isp_jax.bayes.moves import FusedDEMove
from isp_jax.bayes.sampling import _posterior_model
from isp_jax.errors import InputError
from isp_jax.outputs import atomic_write_json
from isp_jax.problem import Problem, ProblemInfo

SIGMA = 2.0
PRIOR_SD = 600.0
START = np.array([12.0, -7.0, 3.0])  # near the truth: skips the least-squares fit where not tested


def linear_problem(n=40, seed=1, sigma=SIGMA, design=None, names=("a", "b", "c")):
    """y = X theta + noise: the posterior under Normal(0, 600) priors is known exactly."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-1.0, 1.0, n)
    X = design(x) if design else np.stack([10 + 0 * x, 10 * x + 8, 10 * x**2], axis=1)
    truth = np.array([12.0, -7.0, 3.0])[: X.shape[1]]
    y = X @ truth + rng.normal(0.0, sigma, n)
    data = {"X": jnp.asarray(X), "y": jnp.asarray(y), "sigma": jnp.full(n, sigma),
            "mask": jnp.ones(n)}  # fmt: skip
    return Problem(
        names=tuple(names[: X.shape[1]]), units=("arcsec",) * X.shape[1],
        residual_fn=lambda th, d: d["y"] - d["X"] @ th, data=data,
        channels=np.array(["az"] * n), theta0=jnp.zeros(X.shape[1]), model="linear",
        info=ProblemInfo(sigma_stated=True),  # sigma known: sample() keeps it unless told otherwise
    )  # fmt: skip


def analytic_posterior(problem, sigma=SIGMA, prior_sd=PRIOR_SD):
    X, y = np.asarray(problem.data["X"]), np.asarray(problem.data["y"])
    precision = X.T @ X / sigma**2 + np.eye(X.shape[1]) / prior_sd**2
    cov = np.linalg.inv(precision)
    return cov @ X.T @ y / sigma**2, cov


def moments_match(post, mean, cov, n_sigma=4.0) -> bool:
    """Sampled mean and sds within Monte Carlo error of the target's (n_eff per parameter)."""
    n_eff = np.array([post.diagnostics.n_eff[n] for n in post.names])
    s = post.samples
    sd = np.sqrt(np.diag(cov))
    mean_ok = np.all(np.abs(s.mean(0) - mean) < n_sigma * sd / np.sqrt(n_eff))
    sd_ok = np.all(np.abs(s.std(0) / sd - 1.0) < n_sigma / np.sqrt(2.0 * n_eff))
    corr_target = cov / np.outer(sd, sd)
    corr_ok = np.allclose(np.corrcoef(s.T), corr_target, atol=n_sigma / np.sqrt(n_eff.min()))
    return bool(mean_ok and sd_ok and corr_ok)


@pytest.fixture(scope="module")
def lin():
    return linear_problem()


@pytest.fixture(scope="module")
def lin_post(lin):
    return sample(lin, steps=1200, burn=200, seed=3)


def test_linear_gaussian_posterior_matches_analytic_mean_and_covariance(lin, lin_post):
    mean, cov = analytic_posterior(lin)
    assert lin_post.converged, lin_post.diagnostics.message
    assert moments_match(lin_post, mean, cov)


def test_wrong_target_fails_the_same_check(lin, lin_post):
    """The check has power: a posterior with 1.3x the noise, or shifted by 1 sd, fails it."""
    mean, cov = analytic_posterior(lin, sigma=1.3 * SIGMA)
    assert not moments_match(lin_post, mean, cov)
    mean, cov = analytic_posterior(lin)
    assert not moments_match(lin_post, mean + np.sqrt(np.diag(cov)), cov)


def test_posterior_agrees_with_laplace_on_a_gaussian_problem(lin_post):
    assert not lin_post.non_gaussian
    for name, check in lin_post.shape.items():
        assert 0.9 < check.width_vs_laplace < 1.1, name
        assert not check.laplace_disagrees and not check.prior_dominated


def test_same_seed_same_chain_other_seed_other_chain(lin, lin_post):
    """A shorter run of the same seed is the start of the longer chain, bit for bit."""
    a = sample(lin, steps=120, burn=20, seed=3)
    c = sample(lin, steps=120, burn=20, seed=4, start=START)
    np.testing.assert_array_equal(a.chain, lin_post.chain[:120])
    assert not np.array_equal(a.chain, c.chain)


def test_log_posterior_maps_nan_to_minus_inf_and_keeps_gradients_finite():
    """A model that returns NaN (sqrt of a negative) gives -inf, never NaN."""
    base = linear_problem()
    nan_model = lambda th, d: d["y"] - d["X"] @ th + jnp.sqrt(th[0] - 10.0)  # noqa: E731
    problem = Problem(**{**base.__dict__, "residual_fn": nan_model})
    logpost = _posterior_model(problem, None, "known", "log-uniform")
    xs = np.array([[12.0, -7.0, 3.0], [5.0, -7.0, 3.0], [50000.0, 0.0, 0.0]])
    lp = logpost.batch(xs)
    assert np.isfinite(lp[0]) and lp[1] == -np.inf and lp[2] == -np.inf  # NaN, outside box
    grad = jax.grad(logpost.log_prob)(jnp.array([50000.0, 0.0, 0.0]))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_start_outside_prior_support_is_an_input_error(lin):
    with pytest.raises(InputError, match="outside the prior support"):
        sample(lin, start={"a": 40000.0, "b": 0.0, "c": 0.0}, steps=50)
    with pytest.raises(InputError, match="outside the prior support"):
        sample(lin, start=np.array([0.0, 0.0, 0.0]), priors={"a": "uniform(1, 2)"}, steps=50)
    with pytest.raises(InputError, match="not parameters"):
        sample(lin, priors={"nope": Normal(0, 1)}, steps=50)
    with pytest.raises(InputError, match="walkers"):
        sample(lin, walkers=4, steps=50)
    with pytest.raises(InputError, match="burn"):
        sample(lin, steps=50, burn=50)


def test_parse_prior_strings():
    assert parse_prior("normal(0, 100)") == Normal(0.0, 100.0)
    assert parse_prior(" Uniform(-5,5) ") == Uniform(-5.0, 5.0)
    for bad in ("normal(0)", "gauss(0, 1)", "uniform(3, 1)", "normal(0, -1)", "loguniform(0, 1)"):
        with pytest.raises(InputError):
            parse_prior(bad)


def test_interrupted_then_resumed_chain_equals_the_uninterrupted_one(lin, tmp_path, monkeypatch):
    """A real SIGINT mid-chunk: the chain up to that step is saved, emcee prints nothing,
    and resuming gives bit for bit the uninterrupted chain."""
    import os
    import signal

    whole = sample(lin, steps=300, burn=50, seed=5, start=START)
    path = tmp_path / "chain.npz"
    real = FusedDEMove.propose
    calls = {"n": 0}

    def interrupt_at_step_230(self, model, state):  # one proposal per DE step
        calls["n"] += 1
        if calls["n"] == 230:
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, model, state)

    monkeypatch.setattr(FusedDEMove, "propose", interrupt_at_step_230)
    with pytest.raises(KeyboardInterrupt, match=r"stopped after 230 of 300 steps"):
        sample(lin, steps=300, burn=50, seed=5, checkpoint=path, checkpoint_every=100,
               start=START)  # fmt: skip
    monkeypatch.setattr(FusedDEMove, "propose", real)
    assert load_checkpoint(path)["chain"].shape[0] == 230
    resumed = sample(lin, steps=300, burn=50, seed=5, checkpoint=path, checkpoint_every=100,
                     resume=True, start=START)  # fmt: skip
    np.testing.assert_array_equal(resumed.chain, whole.chain)
    np.testing.assert_array_equal(resumed.log_prob, whole.log_prob)
    assert resumed.diagnostics.acceptance == pytest.approx(whole.diagnostics.acceptance)
    assert resumed.diagnostics.extra["resumed_from"] == 230
    assert oct(path.stat().st_mode & 0o777) == "0o644"


def test_resume_refuses_another_problem_or_seed(lin, tmp_path):
    path = tmp_path / "chain.npz"
    sample(lin, steps=60, burn=10, seed=1, checkpoint=path, start=START)
    with pytest.raises(InputError, match="another seed"):
        sample(lin, steps=120, burn=10, seed=2, checkpoint=path, resume=True, start=START)
    other = linear_problem(seed=9)
    with pytest.raises(InputError, match="another fingerprint"):
        sample(other, steps=120, burn=10, seed=1, checkpoint=path, resume=True, start=START)
    with pytest.raises(InputError, match="no chain checkpoint"):
        sample(lin, steps=120, seed=1, checkpoint=tmp_path / "none.npz", resume=True, start=START)


def test_sampled_noise_recovers_the_true_sigma():
    problem = linear_problem(n=200, seed=2, sigma=SIGMA)
    problem = problem.with_data({**problem.data, "sigma": jnp.ones(200)})  # sigma unknown
    post = sample(problem, noise="sampled", steps=800, burn=200, seed=2, start=START)
    assert post.names[-1] == "sigma_az"
    s = post.summary()["sigma_az"]
    assert s["lo95"] < SIGMA < s["hi95"]
    assert s["sd"] == pytest.approx(SIGMA / np.sqrt(2 * 200), rel=0.3)


def weakly_identified_problem():
    """Only a + b is measured: under uniform priors each term's posterior is flat."""
    return linear_problem(design=lambda x: np.stack([10 * x, 10 * x], axis=1), names=("a", "b"))


def test_weakly_identified_free_set_is_visibly_non_gaussian_and_the_report_says_so(tmp_path):
    from isp_jax.bayes.predictive import predictive_band
    from isp_jax.report.posterior_report import write_posterior_report

    problem = weakly_identified_problem()
    priors = {"a": "uniform(-50, 50)", "b": "uniform(-50, 50)"}
    post = sample(problem, priors=priors, steps=800, burn=200, seed=4, start=np.zeros(2))
    assert set(post.non_gaussian) == {"a", "b"}
    assert np.all(np.isinf(post.laplace_stderr))  # least squares cannot separate them
    files = write_posterior_report(
        post, tmp_path, {"source": "weakly identified test"}, predictive=predictive_band(post)
    )
    text = files["report.md"].read_text()
    assert "visibly non-Gaussian" in text and "excess kurtosis" in text
    assert "the grid does not identify them" in text
    for name in ("corner.png", "trace.png", "predictive.png"):
        assert files[name].read_bytes()[:4] == b"\x89PNG"
    assert "<table>" in files["report.html"].read_text()


def test_posterior_json_has_the_issue_schema_and_is_strict_json(lin_post, tmp_path):
    obj = lin_post.to_json()
    for name in lin_post.names:
        row = obj["parameters"][name]
        assert {"median", "lo68", "hi68", "lo95", "hi95", "unit"} <= set(row)
        assert row["lo95"] < row["lo68"] < row["median"] < row["hi68"] < row["hi95"]
    diag = obj["diagnostics"]
    assert {"acceptance", "tau", "n_eff", "converged"} <= set(diag)
    assert set(diag["tau"]) == set(lin_post.names) and diag["converged"] is True
    atomic_write_json(tmp_path / "posterior.json", obj)
    assert json.loads((tmp_path / "posterior.json").read_text()) == obj


@pytest.mark.slow
def test_nuts_agrees_with_emcee_and_the_analytic_posterior(lin, lin_post):
    """blackjax NUTS on the same log-posterior (compiles for ~10-30 s: slow)."""
    nuts = sample(lin, sampler="nuts", steps=1000, burn=400, seed=3)
    mean, cov = analytic_posterior(lin)
    assert nuts.converged, nuts.diagnostics.message
    assert nuts.diagnostics.extra["divergences"] == 0
    assert moments_match(nuts, mean, cov)
    sd = np.sqrt(np.diag(cov))
    err = sd * np.sqrt(1 / np.array(list(nuts.diagnostics.n_eff.values()))
                       + 1 / np.array(list(lin_post.diagnostics.n_eff.values())))  # fmt: skip
    assert np.all(np.abs(nuts.samples.mean(0) - lin_post.samples.mean(0)) < 4 * err)


@pytest.mark.slow
def test_nuts_with_sampled_noise_and_weak_identification():
    problem = weakly_identified_problem()
    priors = {"a": "uniform(-50, 50)", "b": "uniform(-50, 50)"}
    post = sample(problem, sampler="nuts", priors=priors, noise="sampled", steps=1000, seed=1,
                  start=np.zeros(2))  # fmt: skip
    s = post.summary()
    assert s["sigma_az"]["lo95"] < SIGMA < s["sigma_az"]["hi95"]
    assert {"a", "b"} <= set(post.non_gaussian)


@pytest.fixture(scope="module")
def simulated_grid_posterior():
    """The kinematic model on a simulated paper grid (10 arcsec noise, sigma known; compiling
    the kinematic chain costs ~15 s of CPU, hence slow), with
    three identified terms and the exactly degenerate pair ac_zero_az = -turntable_az_zero."""
    from isp_jax.build import build_problem
    from isp_jax.simulate import simulate_grid

    truth = {"ac_zero_az": 100.0, "platform_el_tilt_y": 300.0, "platform_az_tilt_y": -240.0,
             "ac_zero_el": 60.0}  # fmt: skip
    grid = simulate_grid(truth_arcsec=truth, noise_arcsec=10.0, seed=3)
    free = ["ac_zero_az", "turntable_az_zero", "platform_el_tilt_y", "platform_az_tilt_y",
            "ac_zero_el"]  # fmt: skip
    problem = build_problem(grid, free=free, sigma_arcsec=10.0)
    priors = {"ac_zero_az": "uniform(-300, 300)", "turntable_az_zero": "uniform(-300, 300)"}
    start = np.array([100.0, 0.0, 300.0, -240.0, 60.0])
    return truth, sample(problem, start=start, priors=priors, steps=1500, burn=300, seed=1)


@pytest.mark.slow
def test_simulated_grid_posterior_agrees_with_laplace_where_gaussian(simulated_grid_posterior):
    truth, post = simulated_grid_posterior
    summary = post.summary()
    for name in ("platform_el_tilt_y", "platform_az_tilt_y", "ac_zero_el"):
        check = post.shape[name]
        assert not check.non_gaussian, (name, check)
        assert 0.85 < check.width_vs_laplace < 1.15, (name, check.width_vs_laplace)
        assert summary[name]["lo95"] < truth[name] < summary[name]["hi95"]


@pytest.mark.slow
def test_simulated_grid_weakly_identified_pair_is_non_gaussian(simulated_grid_posterior):
    _, post = simulated_grid_posterior
    assert {"ac_zero_az", "turntable_az_zero"} <= set(post.non_gaussian)
    assert np.isinf(post.laplace_stderr[:2]).all()
    a, t = post.samples[:, 0], post.samples[:, 1]
    known = min(np.std(a + t), np.std(a - t))  # only one combination is measured
    assert known < 0.1 * np.std(a)


def test_sample_returns_float64_with_the_global_x64_flag_off(lin):
    """``sample`` is a public entry point: float64 inside, whatever the user's global flag."""
    with jax.enable_x64(False):
        post = sample(lin, steps=60, burn=10, seed=1, start=START)
    assert post.samples.dtype == np.float64 and post.log_prob.dtype == np.float64
    assert np.all(np.isfinite(post.log_prob))


def test_noise_is_sampled_unless_the_problem_states_sigma(lin):
    """One set of defaults: the API samples sigma as the CLI does without --sigma-arcsec."""
    unstated = replace(lin, info=ProblemInfo())
    post = sample(unstated, steps=40, burn=10, seed=0, start=START)
    assert post.names[-1] == "sigma_az" and post.meta["noise"] == "sampled"
    assert sample(lin, steps=40, burn=10, seed=0, start=START).meta["noise"] == "known"


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"seed": 1.5}, "seed must be an integer"),
        ({"steps": 0}, "steps must be an integer >= 1"),
        ({"burn": -3}, "burn must be an integer >= 0"),
        ({"walkers": 0}, "walkers must be"),
        ({"checkpoint_every": 0}, "checkpoint_every must be an integer >= 1"),
        ({"chains": 0}, "chains must be"),
        ({"noise": "guess"}, "noise: expected"),
    ],
)
def test_api_misuse_raises_input_error(lin, kwargs, needle):
    with pytest.raises(InputError, match=needle):
        sample(lin, start=START, **kwargs)


def test_sample_and_fit_of_a_grid_say_build_a_problem():
    from isp_jax.data import example_grid_path, read_grid
    from isp_jax.fitting.single import fit

    grid = read_grid(example_grid_path())
    with pytest.raises(InputError, match="build_problem"):
        sample(grid)
    with pytest.raises(InputError, match="build_problem"):
        fit(grid)


def test_fit_refuses_max_steps_below_one(lin):
    from isp_jax.fitting.single import fit

    with pytest.raises(InputError, match="max_steps must be an integer >= 1"):
        fit(lin, max_steps=0)


def test_predictive_band_matches_the_analytic_gaussian_bands(lin, lin_post):
    """y = X theta + noise, theta ~ N(m, C): the residual at row i has sd sqrt(x_i C x_i^T)
    over the posterior, and sqrt(that^2 + sigma^2) with a new measurement's noise."""
    from isp_jax.bayes.predictive import predictive_band

    band = predictive_band(lin_post, n_draws=4000, seed=2)
    X, y = np.asarray(lin.data["X"]), np.asarray(lin.data["y"])
    mean, cov = analytic_posterior(lin)
    sd_theta = np.sqrt(np.einsum("ij,jk,ik->i", X, cov, X))
    sd_pred = np.hypot(sd_theta, SIGMA)
    (channel,) = band.channels.values()
    assert band.n_draws == 4000 and band.unit == lin.residual_unit
    np.testing.assert_allclose(channel.observed, y - X @ np.median(lin_post.samples, 0))
    for key, sd, z in (("predictive_95", sd_pred, 1.959964), ("predictive_68", sd_pred, 0.994458),
                       ("calibration_95", sd_theta, 1.959964)):  # fmt: skip
        lo, hi = channel.bands[key]
        width = (hi - lo) / (2 * z * sd)
        # 4000 correlated draws: each end's quantile within a few percent of the width
        assert np.mean(width) == pytest.approx(1.0, abs=0.06), key
        assert np.all(np.abs(width - 1.0) < 0.2), key
        centre = 0.5 * (lo + hi) - (y - X @ mean)
        assert np.all(np.abs(centre) < 0.2 * z * sd), key


def test_diagnostics_length_in_tau_is_what_the_report_states():
    from isp_jax.bayes.diagnostics import MIN_TAU_MULTIPLE, Diagnostics
    from isp_jax.report.posterior_report import _diagnostics_section

    d = Diagnostics(sampler="emcee", acceptance=0.3, tau={"a": 8.0, "b": 16.0},
                    n_eff={"a": 1.0, "b": 1.0}, rhat={"a": 1.0, "b": 1.0}, n_steps=1000,
                    n_burn=200, n_chains=4, converged=True, message="ok")  # fmt: skip
    assert d.length_in_tau == (1000 - 200) / 16.0
    post = type("P", (), {"diagnostics": d, "names": ("a", "b"), "samples": np.zeros((3, 2))})
    text = "\n".join(_diagnostics_section(post))
    assert f"is 50 τ long ({MIN_TAU_MULTIPLE} τ needed)" in text
