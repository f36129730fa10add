"""The link between a refreshed night's refresh stars' noise and the rest of its night
(``isp_jax.selection.night_noise_link``): its densities against scipy's distributions, the
training nights' posterior of ``(m, t)`` against scipy's quadrature, the rest of the night's
noise against an independent numpy computation of its conditional, the hierarchical model's
use of it, and ``(m, t)`` recovered on simulated nights."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import chi2, f, kstest, norm

from isp_jax.selection import hierarchical as H
from isp_jax.selection import night_noise_link as N


@pytest.mark.parametrize("nu1, nu2", [(2, 60), (1, 5), (4, 18)])
def test_the_log_f_and_log_chi_densities_are_scipys(nu1, nu2):
    """``eta = log F / 2`` and ``log(chi2 / nu) / 2``: densities ``f(e^{2 eta}) 2 e^{2 eta}``."""
    eta = np.linspace(-4.0, 2.0, 13)
    np.testing.assert_allclose(np.exp(N.log_ratio_density(eta, nu1, nu2)),
                               f.pdf(np.exp(2 * eta), nu1, nu2) * 2 * np.exp(2 * eta),
                               rtol=1e-10)  # fmt: skip
    w = nu1 * np.exp(2 * eta)
    np.testing.assert_allclose(np.exp(N.log_chi_density(eta, nu1)),
                               chi2.pdf(w, nu1) * 2 * w, rtol=1e-10)  # fmt: skip


def test_start_scatter_is_numpys_own_fits_of_the_first_and_the_later_stars():
    rng = np.random.default_rng(1)
    n, p, k = 12, 3, 4
    x, y = rng.normal(size=(2 * n, p)), rng.normal(size=2 * n)
    got = N.start_scatter(x, y, k)
    head = np.r_[np.arange(k), n + np.arange(k)]
    rest = np.setdiff1d(np.arange(2 * n), head)
    for rows, name in ((head, "first"), (rest, "rest")):
        r = y[rows] - x[rows] @ np.linalg.lstsq(x[rows], y[rows], rcond=None)[0]
        assert got[f"nu_{name}"] == rows.size - p
        assert got[f"ms_{name}"] == pytest.approx(r @ r / (rows.size - p), rel=1e-10)
    # one star: two rows, three terms: no degree of freedom
    assert np.isnan(N.start_scatter(x, y, 1)["ms_first"])


def test_the_link_posterior_is_scipys_quadrature_of_the_training_nights():
    """At a few grid points: prior ``N(m; 0, 1)`` x half-Cauchy(t; 1) t (on log t) x, per
    night, ``integral N(delta; m, t^2) p(v | delta) d delta`` with ``v`` half the log of the
    mean squares' ratio and ``p(v | delta)`` scipy's F density; differences of the log
    posterior between the points."""
    nights = [{"ms_first": 0.05, "nu_first": 2, "ms_rest": 0.6, "nu_rest": 40},
              {"ms_first": 1.3, "nu_first": 3, "ms_rest": 0.9, "nu_rest": 25}]  # fmt: skip
    post = N.link_posterior(nights)
    assert post["nights"] == 2
    points = [(40, 20), (50, 30), (45, 45), (60, 10)]

    def want(i, j):
        m, t = post["m"][i], np.exp(post["log_t"][j])
        lp = norm.logpdf(m) + np.log(t) - np.log1p(t**2)
        for night in nights:
            v = 0.5 * np.log(night["ms_first"] / night["ms_rest"])
            a, b = night["nu_first"], night["nu_rest"]

            def integrand(d, v=v, a=a, b=b, m=m, t=t):
                r = np.exp(2 * (v - d))
                return norm.pdf(d, m, t) * f.pdf(r, a, b) * 2 * r

            lp += np.log(quad(integrand, m - 12 * t, m + 12 * t, points=[v], limit=200)[0])
        return lp

    got = [post["log_post"][i, j] for i, j in points]
    ref = [want(i, j) for i, j in points]
    np.testing.assert_allclose(np.diff(got), np.diff(ref), atol=2e-4)
    assert np.exp(post["log_post"]).sum() == pytest.approx(1.0)


def test_the_rest_of_the_nights_noise_is_its_conditional_given_the_refresh_stars():
    """``log s ~ N(lambda, omega^2)``, ``u = log s + delta + log(chi2_2 / 2) / 2``, ``delta
    ~ N(m, t^2)``: 4,000 draws against the conditional's CDF computed in numpy on a grid of
    ``(log s, delta)`` (scipy's chi-square density, ``delta`` summed out; Kolmogorov-Smirnov
    p > 0.01). A wide ``t`` leaves the population's draw; no degree of freedom: the
    population's."""
    lam, omega, m, t, u, nu = 0.2, 0.5, -0.6, 0.4, -1.5, 2
    n = 4000
    draws = N.rest_log_noise(np.full(n, lam), np.full(n, omega), np.full(n, m), np.full(n, t),
                             u, nu, seed=3)  # fmt: skip
    grid = np.linspace(lam - 6 * omega, lam + 6 * omega, 601)
    delta = np.linspace(m - 8 * t, m + 8 * t, 801)
    w = nu * np.exp(2 * (u - grid[:, None] - delta[None, :]))
    like = (norm.pdf(delta, m, t)[None, :] * chi2.pdf(w, nu) * 2 * w).sum(axis=1)
    cdf = np.cumsum(norm.pdf(grid, lam, omega) * like)
    cdf /= cdf[-1]
    assert kstest(draws, lambda v: np.interp(v, grid, cdf)).pvalue > 0.01
    # the refresh stars' small scatter pulls the night's noise below the population's
    assert np.mean(draws) < lam - 0.1
    wide = N.rest_log_noise(np.full(n, lam), np.full(n, omega), np.full(n, m),
                            np.full(n, 50.0), u, nu, seed=3)  # fmt: skip
    assert kstest((wide - lam) / omega, norm.cdf).pvalue > 0.01
    none = N.rest_log_noise(np.full(n, lam), np.full(n, omega), np.full(n, m), np.full(n, t),
                            np.nan, 0, seed=3)  # fmt: skip
    assert kstest((none - lam) / omega, norm.cdf).pvalue > 0.01


def test_a_refreshed_per_night_posterior_draws_the_rest_of_its_night_through_the_link():
    """``refreshed_night``'s rest-of-night noise is :func:`rest_log_noise` at the
    posterior's noise population and the link's ``(m, t)`` draws (same seeds)."""
    rng = np.random.default_rng(0)
    terms, n_draws = ("IA", "IE"), 500
    layout = H._Layout(terms, 4, "per-night", refreshed=True)
    draws = np.column_stack([
        rng.normal(size=(n_draws, 2)), np.log(5.0) + 0.1 * rng.normal(size=(n_draws, 2)),
        0.3 * rng.normal(size=(n_draws, 3)), np.full(n_draws, -2.0),
        np.log(0.4) + 0.05 * rng.normal(size=n_draws), 0.05 * rng.normal(size=n_draws),
    ])  # fmt: skip
    link_post = N.link_posterior([{"ms_first": 0.1, "nu_first": 2, "ms_rest": 1.0,
                                   "nu_rest": 50}] * 3)  # fmt: skip
    link = {"refresh_ms": 0.02, "refresh_nu": 2, "training": [], "posterior": link_post}
    stats = {"gram": np.zeros((4, 2, 2)), "xty": np.zeros((4, 2))}
    post = H.HierarchicalPosterior(
        terms=terms, names=tuple(f"mu_{t}" for t in terms) + layout.names + ("lambda",),
        noise="per-night", per_night=terms, chain=None, log_prob=None, n_burn=0, draws=draws,
        diagnostics=None, stats=stats, spread_scales=np.ones(2), n_stars=(5,) * 4, seed=2,
        meta={"refreshed": True, "noise_link": link})  # fmt: skip
    part = post.parts()
    m, t = N.link_draws(link_post, n_draws, post.seed + 7)
    want = N.rest_log_noise(part["lam"], part["omega"], m, t, 0.5 * np.log(0.02), 2,
                            post.seed + 8)  # fmt: skip
    np.testing.assert_allclose(np.log(H.refreshed_night(post)["s"]), want, rtol=1e-12)


@pytest.mark.slow
def test_m_and_t_are_recovered_on_simulated_nights():
    """40 nights of 30 stars and 8 terms, the first 5 stars' noise ``exp(delta)`` times the
    night's, ``delta ~ N(-0.7, 0.5^2)``: the posterior means of ``m`` and ``log t`` lie
    within 2.5 posterior standard deviations of the truth, and ``m``'s within 0.3."""
    rng = np.random.default_rng(11)
    nights = []
    for _ in range(40):
        x = rng.normal(size=(60, 8))
        s = np.exp(rng.normal(0.0, 0.5))
        e = s * rng.normal(size=60)
        first = np.r_[np.arange(5), 30 + np.arange(5)]
        e[first] *= np.exp(rng.normal(-0.7, 0.5))
        nights.append(N.start_scatter(x, x @ rng.normal(size=8) * 10 + e, 5))
    post = N.link_posterior(nights)
    p = np.exp(post["log_post"])
    for grid, weights, truth in ((post["m"], p.sum(1), -0.7),
                                 (post["log_t"], p.sum(0), np.log(0.5))):  # fmt: skip
        mean = np.sum(weights * grid)
        sd = np.sqrt(np.sum(weights * (grid - mean) ** 2))
        assert abs(mean - truth) < 2.5 * sd, (mean, sd, truth)
    assert abs(np.sum(p.sum(1) * post["m"]) + 0.7) < 0.3
