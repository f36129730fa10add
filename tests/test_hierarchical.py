"""The hierarchical many-night model (``isp_jax.selection.hierarchical``): the JAX marginal
likelihood against a dense independent one, the per-night conditioning against textbook
Gaussian algebra, and recovery of simulated population means and spreads."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_collapsed_marginal_is_the_dense_gaussian, run_with_offsets
from scipy.optimize import minimize
from scipy.stats import multivariate_normal

from isp_jax.data import load_input
from isp_jax.errors import InputError
from isp_jax.selection import hierarchical as H
from isp_jax.selection import night_marginal as L
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
# compiled once per shape, as the sampler runs them (op by op, one test compiled ~100 programs)
log_marginal = jax.jit(L.log_marginal)
collapsed_log_marginal = jax.jit(L.collapsed_log_marginal)
mean_posterior = jax.jit(L.mean_posterior)


def _random_nights(rng, sizes=(7, 4, 10), p=3):
    return [(rng.normal(size=(m, p)), rng.normal(size=m) * 5.0) for m in sizes]


def _dense(nights, mu, tau, s):
    """``sum_n log N(y_n; X_n mu, X_n T X_n^T + s_n^2 I)`` with scipy, full covariances."""
    return sum(
        multivariate_normal.logpdf(y, x @ mu, x @ np.diag(tau**2) @ x.T + sn**2 * np.eye(y.size))
        for (x, y), sn in zip(nights, s, strict=True)
    )


@pytest.mark.parametrize("seed", range(4))
def test_marginal_likelihood_equals_dense_scipy_and_padding_changes_nothing(seed):
    rng = np.random.default_rng(seed)
    nights = _random_nights(rng)
    mu, tau = rng.normal(size=3) * 3, np.exp(rng.normal(size=3))
    tau[0] = 1e-6 * (seed == 0) + tau[0] * (seed != 0)  # a spread near 0 stays finite
    s = np.exp(rng.normal(size=3) * 0.5)
    padded = L.night_statistics(*L.pad_nights(nights))
    got = float(log_marginal(jnp.asarray(mu), jnp.asarray(tau), jnp.asarray(s), padded))
    assert got == pytest.approx(_dense(nights, mu, tau, s), rel=1e-10, abs=1e-8)
    one_by_one = sum(
        float(log_marginal(mu, tau, s[n : n + 1], L.night_statistics(x[None], y[None],
                                                                        np.ones((1, y.size)))))
        for n, (x, y) in enumerate(nights)
    )  # fmt: skip
    assert got == pytest.approx(one_by_one, rel=1e-12)
    # padding to 30 rows with garbage under the mask changes nothing
    x, y, mask = L.pad_nights(nights)
    wide = [np.concatenate([a, rng.normal(size=(3, 30 - a.shape[1], *a.shape[2:]))], axis=1)
            for a in (x, y)]  # fmt: skip
    mask = np.concatenate([mask, np.zeros((3, 30 - mask.shape[1]))], axis=1)
    again = float(log_marginal(mu, tau, s, L.night_statistics(*wide, mask)))
    assert again == pytest.approx(got, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_mean_integrated_out_equals_the_stacked_dense_gaussian(seed):
    """``mu ~ N(0, M^2 I)`` integrated out: the stacked nights are one Gaussian with
    covariance ``M^2 X X^T + blockdiag(S_n)``."""
    rng = np.random.default_rng(10 + seed)
    nights = _random_nights(rng, sizes=(6, 5, 8))
    tau, s = np.exp(rng.normal(size=3)), np.exp(rng.normal(size=3) * 0.3)
    assert_collapsed_marginal_is_the_dense_gaussian(nights, tau, s, collapsed_log_marginal,
                                                    mean_posterior)  # fmt: skip


def test_night_terms_are_the_gaussian_posterior_of_one_night():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(9, 3)), rng.normal(size=9)
    mu, tau, s = rng.normal(size=3), np.array([0.5, 2.0, 7.0]), 0.8
    mean, cov = L.night_terms(jnp.asarray(mu), jnp.asarray(tau), s, x.T @ x, x.T @ y)
    prec = np.diag(tau**-2.0) + x.T @ x / s**2
    want = np.linalg.inv(prec)
    np.testing.assert_allclose(cov, want, rtol=1e-10)
    np.testing.assert_allclose(mean, want @ (mu / tau**2 + x.T @ y / s**2), rtol=1e-10)


# ---------------------------------------------------------------- simulated nights
TERMS = ("IA", "IE", "CA", "AN", "AW")
TRUE_MU = np.array([-280.0, -230.0, 20.0, 40.0, 65.0])
TRUE_TAU = np.array([30.0, 25.0, 4.0, 2.0, 3.0])
TRUE_S = 2.0


def _simulated_night(base, rng, theta, noise=TRUE_S):
    """``base``'s sky positions with offsets from ``theta`` (TERMS) plus noise ``noise``."""
    x, _ = design(base, TERMS)
    y = x @ theta + rng.normal(size=x.shape[0]) * noise  # 2n: azimuths, then elevations
    return run_with_offsets(base, y)


@pytest.fixture(scope="module")
def simulated():
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng = np.random.default_rng(7)
    nights = [_simulated_night(base, rng, TRUE_MU + TRUE_TAU * rng.normal(size=5))
              for _ in range(10)]  # fmt: skip
    post = H.sample_nights(nights, TERMS, noise="shared", steps=3000, seed=1)
    return base, rng, nights, post


@pytest.mark.slow
def test_simulated_population_means_and_spreads_inside_their_intervals(simulated):
    _, _, _, post = simulated
    assert post.diagnostics.converged, post.diagnostics.message
    part = post.parts()
    for j in range(len(TERMS)):
        lo, hi = np.quantile(part["mu"][:, j], [0.005, 0.995])
        assert lo <= TRUE_MU[j] <= hi, TERMS[j]
        lo, hi = np.quantile(part["tau"][:, j], [0.005, 0.995])
        assert lo <= TRUE_TAU[j] <= hi, TERMS[j]
    lo, hi = np.quantile(part["s"][:, 0], [0.005, 0.995])
    assert lo <= TRUE_S <= hi


@pytest.mark.slow
def test_empirical_bayes_optimum_of_the_dense_likelihood_lies_in_the_posterior(simulated):
    """scipy's maximum of the dense marginal likelihood over (mu, log tau, log s)."""
    _, _, nights, post = simulated
    dense_nights = [design(n, TERMS) for n in nights]
    p = len(TERMS)

    def nll(v):
        return -_dense(dense_nights, v[:p], np.exp(v[p : 2 * p]), np.full(10, np.exp(v[-1])))

    start = np.concatenate([np.median(post.parts()["mu"], 0), post.mode])
    bounds = [(None, None)] * p + [(-10.0, 10.0)] * (p + 1)
    best = minimize(nll, start, method="L-BFGS-B", bounds=bounds)
    assert best.success, best.message
    draws = post.draws  # mu, log tau, log s
    for j in range(2 * p + 1):
        lo, hi = np.quantile(draws[:, j], [0.005, 0.995])
        if j >= p and j < 2 * p and best.x[j] < lo:  # a spread's optimum may sit at 0
            assert best.x[j] < np.log(TRUE_TAU[j - p]) + 1.0
            continue
        assert lo <= best.x[j] <= hi, post.names[j]


def _at_truth(n_draws=500):
    """A posterior whose every draw is the truth: the predictive is then exact."""
    truth = np.concatenate([TRUE_MU, np.log(TRUE_TAU), [np.log(TRUE_S)]])
    names = tuple(f"mu_{t}" for t in TERMS) + tuple(f"log_tau_{t}" for t in TERMS) + ("log_s",)
    return H.HierarchicalPosterior(
        terms=TERMS, names=names, noise="shared", per_night=("IA", "IE"), chain=None,
        log_prob=None, n_burn=0, draws=np.tile(truth, (n_draws, 1)), diagnostics=None,
        stats={}, spread_scales=np.ones(5), n_stars=(1,) * 10,
    )  # fmt: skip


def test_unseen_night_bands_at_the_true_population_cover_68_and_95_percent():
    """Each held-out residual is ``N(x^T mu, x^T T x + s^2)`` at the truth: 300 simulated
    nights' residuals (correlated within a night) fall in the bands at the nominal rates."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng, post = np.random.default_rng(5), _at_truth(8)  # identical draws: one Gaussian
    found = [
        H.predict_unseen(post, _simulated_night(base, rng, TRUE_MU + TRUE_TAU * rng.normal(size=5)))
        for _ in range(300)
    ]
    assert np.mean([f["inside_68"] for f in found]) == pytest.approx(0.683, abs=0.03)
    assert np.mean([f["inside_95"] for f in found]) == pytest.approx(0.954, abs=0.02)
    rms = np.sqrt(np.mean([f["rms_arcsec"] ** 2 for f in found]))  # on-sky, two coordinates
    x, _ = design(base, TERMS)
    want = np.sqrt(2 * (np.mean(np.sum(x**2 * TRUE_TAU**2, axis=1)) + TRUE_S**2))
    assert rms == pytest.approx(want, rel=0.1)


@pytest.mark.slow
def test_unseen_night_bands_of_the_posterior_cover_simulated_held_out_nights(simulated):
    """With spreads learned from 10 nights (relative sd of a spread about 1 / sqrt(20)),
    the coverage of 100 new nights is near nominal within what that uncertainty allows."""
    base, rng, _, post = simulated
    found = [
        H.predict_unseen(post, _simulated_night(base, rng, TRUE_MU + TRUE_TAU * rng.normal(size=5)))
        for _ in range(100)
    ]
    assert np.mean([f["inside_68"] for f in found]) == pytest.approx(0.683, abs=0.1)
    assert np.mean([f["inside_95"] for f in found]) == pytest.approx(0.954, abs=0.05)


@pytest.mark.slow
def test_refreshed_hierarchical_model_beats_the_nights_carried_on_a_real_mmt_night():
    """Held out: MMT 2023-07-02, refreshed on its first 5 stars. Measured: hierarchical
    (with the start-of-night offsets) 4.54" RMS, 95 % bands covering 96 % of its residuals
    (5.68" and 86 % without the offsets); the three other nights carried
    13.8-15.9", their pooled model 13.97" (with the night's noise from its refresh stars,
    95 % bands covering at most 69 %)."""
    from isp_jax.selection.nights import _split, carry, fit_night, fit_pooled

    runs = [load_input(p, None, setup="altaz") for p in sorted(DATA.glob("mmt_raw_*.dat"))]
    held, others = runs[1], [runs[0], *runs[2:]]
    post, got = H.predict_night(others, *_split(held, 5), seed=0, steps=8000)
    assert post.diagnostics.converged, post.diagnostics.message
    single = [carry(fit_night(r), held, 5) for r in others]
    pooled = carry(fit_pooled(others), held, 5)
    assert got["rms_arcsec"] < 0.6 * min(s["rms_arcsec"] for s in single)
    assert got["inside_95"] > max(pooled["inside_95"], *(s["inside_95"] for s in single)) + 0.1
    assert got["n_stars"] == pooled["n_stars"]


# ---------------------------------------------------------------- per-night noise
def test_noise_population_mean_integrated_out_equals_quadrature():
    """The per-night prior with ``lambda`` (flat) integrated out analytically equals scipy's
    quadrature of ``prod_n N(log s_n; lambda, omega^2)`` over ``lambda``, up to a constant."""
    import jax
    from scipy.integrate import quad
    from scipy.stats import norm

    layout = H._Layout(("IA", "IE"), 4, "per-night")
    prior = jax.jit(lambda x: H._log_prior(layout, x, jnp.asarray([60.0, 60.0])))
    rng = np.random.default_rng(2)
    got, want = [], []
    for _ in range(5):
        log_s, log_omega = rng.normal(size=4) * 0.7, rng.normal() * 0.5 - 0.5
        x = np.concatenate([[1.0, 2.0], log_s, [log_omega]])
        got.append(float(prior(jnp.asarray(x))))
        omega = np.exp(log_omega)
        lam = quad(lambda m, ls=log_s, om=omega: np.prod(norm.pdf(ls, m, om)), -20, 20,
                   points=[log_s.mean()])[0]  # fmt: skip
        tau = np.exp(x[:2])
        want.append(np.log(lam) + log_omega - 0.5 * omega**2
                    + np.sum(x[:2] - np.log1p((tau / 60.0) ** 2)))  # fmt: skip
    np.testing.assert_allclose(np.diff(got), np.diff(want), rtol=1e-9, atol=1e-9)


TRUE_LAMBDA, TRUE_OMEGA = np.log(2.0), 0.6


def _at_truth_per_night(n_draws=8, n_nights=10):
    """A per-night-noise posterior whose every draw is the truth (noise population included)."""
    truth = np.concatenate([TRUE_MU, np.log(TRUE_TAU), np.full(n_nights, TRUE_LAMBDA),
                            [np.log(TRUE_OMEGA), TRUE_LAMBDA]])  # fmt: skip
    layout = H._Layout(TERMS, n_nights, "per-night")
    names = tuple(f"mu_{t}" for t in TERMS) + layout.names + ("lambda",)
    return H.HierarchicalPosterior(
        terms=TERMS, names=names, noise="per-night", per_night=("IA", "IE"), chain=None,
        log_prob=None, n_burn=0, draws=np.tile(truth, (n_draws, 1)), diagnostics=None,
        stats={}, spread_scales=np.ones(5), n_stars=(1,) * n_nights,
    )  # fmt: skip


def test_unseen_night_bands_with_a_noise_population_cover_68_and_95_percent():
    """Nights whose noise is lognormal (median 2", factor e^0.6 between nights): at the true
    population the unseen night's bands, which mix the noise over its population, hold
    their levels over 300 simulated nights; the population model.json writes is the truth."""
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    post, rng = _at_truth_per_night(n_draws=256), np.random.default_rng(11)
    pop = post.noise_population()
    assert pop == pytest.approx({"log_sigma_mean": TRUE_LAMBDA, "log_sigma_sd": TRUE_OMEGA,
                                 "n_nights": 10})  # fmt: skip
    found = []
    for _ in range(300):
        noise = np.exp(TRUE_LAMBDA + TRUE_OMEGA * rng.normal())
        night = _simulated_night(base, rng, TRUE_MU + TRUE_TAU * rng.normal(size=5), noise)
        found.append(H.predict_unseen(post, night))
    assert np.mean([f["inside_68"] for f in found]) == pytest.approx(0.68, abs=0.03)
    assert np.mean([f["inside_95"] for f in found]) == pytest.approx(0.95, abs=0.02)


def test_lengthening_rule_and_bound_message():
    assert H._lengthened(1000, 10.0, 100_000) == 2000  # at least double
    assert H._lengthened(1000, 100.0, 100_000) == 8000  # 1.2 x 50 tau / (3/4)
    assert H._lengthened(1000, 100.0, 3000) == 3000  # never past the bound
    assert H._lengthened(1000, float("nan"), 100_000) == 2000
    from isp_jax.bayes.diagnostics import Diagnostics

    d = Diagnostics("emcee", 0.3, {}, {}, {}, 4000, 1000, 32, False,
                    "not to be trusted yet: split R-hat 1.2 > 1.05 (chains disagree)")  # fmt: skip
    text = H._bound_message(d, [1000, 2000, 4000], 4000)
    assert "bound of 4000 steps (--max-steps" in text and "1000, 2000, 4000" in text


@pytest.mark.slow
def test_a_short_chain_is_lengthened_until_it_converges_or_says_the_bound(simulated_small):
    """60 steps cannot hold 50 autocorrelation times: the chain is continued until its
    diagnostics pass; with the bound at 60 steps it is not trusted and says so."""
    grown = H.sample_nights(simulated_small, ("IA", "IE"), steps=60, max_steps=20_000, seed=3)
    assert grown.diagnostics.converged, grown.diagnostics.message
    assert grown.meta["steps"] > 60 and grown.diagnostics.extra["lengths"][0] == 60
    assert grown.chain.shape[0] == grown.meta["steps"] == grown.diagnostics.n_steps
    assert "lengthened from 60 steps" in grown.diagnostics.message
    bound = H.sample_nights(simulated_small, ("IA", "IE"), steps=60, max_steps=60, seed=3)
    assert not bound.diagnostics.converged and bound.chain.shape[0] == 60
    assert "not converged within the bound of 60 steps" in bound.diagnostics.message
    with pytest.raises(InputError):
        H.sample_nights(simulated_small, ("IA", "IE"), steps=60, max_steps=59)


@pytest.fixture(scope="module")
def simulated_small():
    base = load_input(DATA / "auxtel_20220406.dat", None, setup="altaz")
    rng = np.random.default_rng(4)
    mu, tau = np.array([-280.0, -230.0]), np.array([30.0, 25.0])
    x, _ = design(base, ("IA", "IE"))
    nights = []
    for _ in range(3):
        y = x @ (mu + tau * rng.normal(size=2)) + rng.normal(size=x.shape[0]) * TRUE_S
        nights.append(run_with_offsets(base, y))
    return nights
