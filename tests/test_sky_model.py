"""The regularised sky model, the staged FDR selection and the method choice, each against
an independent numpy/scipy implementation written here, and on simulated runs."""

import numpy as np
import pytest
from scipy import stats

from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.terms import corrections, lookup
from isp_jax.runtime.blas_threads import single_blas_thread
from isp_jax.selection import choice, fdr, sky_model
from isp_jax.selection.selection import candidate_terms
from isp_jax.units import ARCSEC

TRUE_STANDARD = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0}


def simulated_run(rng, n, extra=None, noise=1.0):
    """A run of ``n`` stars whose offsets are the standard terms above, ``extra`` terms
    (arcsec by name) and Gaussian noise (arcsec per coordinate), on the design's sky."""
    az = rng.uniform(0, 2 * np.pi, n)
    el = rng.uniform(np.radians(20), np.radians(80), n)
    terms = {**TRUE_STANDARD, **(extra or {})}
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, noise, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, noise, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


def brute_reml(x, z, d, y, tau2, sigma2):
    """REML log-likelihood the textbook way (Harville 1974): with V the marginal covariance,
    -1/2 [(N-p) log 2pi + log|V| + log|X^T V^-1 X| - log|X^T X| + r^T V^-1 r]."""
    n, p = x.shape
    v = sigma2 * np.eye(n) + tau2 * z @ np.diag(d) @ z.T
    vi = np.linalg.inv(v)
    b = np.linalg.solve(x.T @ vi @ x, x.T @ vi @ y)
    r = y - x @ b
    logdet = [np.linalg.slogdet(m)[1] for m in (v, x.T @ vi @ x, x.T @ x)]
    return -0.5 * ((n - p) * np.log(2 * np.pi) + logdet[0] + logdet[1] - logdet[2] + r @ vi @ r)


@pytest.fixture(scope="module")
def small():
    rng = np.random.default_rng(7)
    run = simulated_run(rng, 24, {"HASA2": 3.0, "HECE2": -2.0}, noise=1.0)
    return choice.run_data(run, order=3)


def test_reml_likelihood_matches_the_brute_force_gaussian_marginal(small):
    x, z = small.matrix(small.standard, range(24)), small.matrix(small.harmonics, range(24))
    d = sky_model.prior_variance(sky_model.harmonic_orders(small.harmonics), 1.5, 3.0)
    for tau2, sigma2 in ((4.0, 1.0), (0.3, 2.5)):
        np.testing.assert_allclose(
            sky_model.reml_log_likelihood(x, z, d, small.y, tau2, sigma2),
            brute_reml(x, z, d, small.y, tau2, sigma2),
            rtol=1e-10,
        )


def test_reml_maximum_is_not_beaten_by_a_brute_force_search(small):
    x, z = small.matrix(small.standard, range(24)), small.matrix(small.harmonics, range(24))
    orders = sky_model.harmonic_orders(small.harmonics)
    hyper = sky_model.reml(x, z, orders, small.y)
    best_d = sky_model.prior_variance(orders, hyper.decay_az, hyper.decay_el)
    at_best = brute_reml(x, z, best_d, small.y, hyper.tau_arcsec**2, hyper.sigma_arcsec**2)
    np.testing.assert_allclose(hyper.log_likelihood, at_best, rtol=1e-9)
    for sa in sky_model.DECAYS[::2]:
        for se in sky_model.DECAYS[::2]:
            d = sky_model.prior_variance(orders, sa, se)
            for tau2 in np.geomspace(1e-2, 1e2, 9):
                for sigma2 in np.geomspace(0.1, 10, 9):
                    assert brute_reml(x, z, d, small.y, tau2, sigma2) <= at_best + 1e-8


def _penalised(a, y, precision, sigma2):
    """Posterior mean and covariance of ``y = a theta + e`` with prior precision (numpy)."""
    cov = sigma2 * np.linalg.inv(a.T @ a + sigma2 * np.diag(precision))
    return cov @ a.T @ y / sigma2, cov


def test_posterior_mean_hat_trace_and_loo_match_brute_force_refits(small):
    stars = np.arange(24)
    x, z = small.matrix(small.standard, stars), small.matrix(small.harmonics, stars)
    orders = sky_model.harmonic_orders(small.harmonics)
    hyper = sky_model.Hyper(1.0, 2.0, 2.0, 1.1, 0.0)
    fit = sky_model.posterior(x, z, orders, small.y, hyper)
    a = np.concatenate([x, z], axis=1)
    prec = np.concatenate(
        [
            np.zeros(x.shape[1]),
            1 / (hyper.tau_arcsec**2 * sky_model.prior_variance(orders, 1.0, 2.0)),
        ]
    )
    mean, cov = _penalised(a, small.y, prec, hyper.sigma_arcsec**2)
    np.testing.assert_allclose(np.concatenate([fit.b, fit.c]), mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(
        sky_model.coefficient_covariance(x, z, orders, hyper), cov, rtol=1e-7, atol=1e-10
    )
    hat = a @ cov @ a.T / hyper.sigma_arcsec**2
    np.testing.assert_allclose(fit.effective_terms, np.trace(hat), rtol=1e-9)
    for i in range(24):
        rows = small.rows(np.delete(stars, i))
        theta = _penalised(a[rows], small.y[rows], prec, hyper.sigma_arcsec**2)[0]
        left = small.y[[i, 24 + i]] - a[[i, 24 + i]] @ theta
        np.testing.assert_allclose(fit.loo[i], left, rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_sky_model_recovers_the_noise_and_predicts_new_stars_better_than_the_standard_terms():
    rng = np.random.default_rng(3)
    extra = {"HASA2": 4.0, "HECE2": -3.0, "HESA3": 2.0, "HSCA2CE": 2.5}
    train = choice.run_data(simulated_run(rng, 60, extra, noise=0.8))
    fit, kept = sky_model.fit_clipped(
        train.matrix(train.standard, range(60)),
        train.matrix(train.harmonics, range(60)),
        sky_model.harmonic_orders(train.harmonics),
        train.y,
    )
    # the noise per coordinate, 0.8: REML's estimate within its sampling spread (120 residuals)
    assert abs(fit.hyper.sigma_arcsec - 0.8) < 0.25 and kept.all()
    assert 8 < fit.effective_terms < 60
    test = choice.run_data(simulated_run(rng, 200, extra, noise=0.0))
    truth = test.y
    smooth = (test.matrix(test.standard, range(200)) @ fit.b
              + test.matrix(test.harmonics, range(200)) @ fit.c)  # fmt: skip
    theta = np.linalg.lstsq(train.matrix(train.standard, range(60)), train.y, rcond=None)[0]
    standard = test.matrix(test.standard, range(200)) @ theta
    assert np.sqrt(np.mean((smooth - truth) ** 2)) < 0.5 * np.sqrt(np.mean((standard - truth) ** 2))


@pytest.mark.slow
def test_outliers_are_clipped_on_large_runs_only():
    rng = np.random.default_rng(11)
    run = simulated_run(rng, 40, noise=1.0)
    run.raw_el[5] -= 25.0 * ARCSEC  # a 25 sigma star
    data = choice.run_data(run, order=2)
    args = (data.matrix(data.standard, range(40)), data.matrix(data.harmonics, range(40)),
            sky_model.harmonic_orders(data.harmonics), data.y)  # fmt: skip
    _, kept = sky_model.fit_clipped(*args)
    assert np.flatnonzero(~kept).tolist() == [5]
    _, kept = sky_model.fit_clipped(*args, clip=False)
    assert kept.all()


def direct_fdr(columns, y, base, staged, q):
    """Staged forward selection with Benjamini-Gavrilov's stop, by brute-force refits."""
    names, pool = list(base), []
    for opened in staged:
        pool += [c for c in opened if c not in names]
        while pool:

            def rss(ns):
                m = np.stack([columns[c] for c in ns], 1)
                r = y - m @ np.linalg.lstsq(m, y, rcond=None)[0]
                return r @ r

            old = rss(names)
            trials = [rss([*names, c]) for c in pool]
            k = int(np.argmin(trials))
            dof = y.size - len(names) - 1
            p = stats.f.sf((old - trials[k]) / (trials[k] / dof), 1, dof)
            i = len(names) - len(base) + 1
            m = len(pool) + len(names) - len(base)
            if p > q * i / (m + 1 - i * (1 - q)):
                break
            names.append(pool.pop(k))
    return names


@pytest.mark.slow
def test_fdr_selection_matches_a_direct_implementation_and_finds_the_strong_harmonics():
    rng = np.random.default_rng(5)
    run = simulated_run(rng, 50, {"HASA2": 6.0, "HESA3": -5.0}, noise=1.0)
    data = choice.run_data(run, order=4)
    columns = choice._columns(data, np.arange(50))
    pool = [n for n in data.names if n not in data.base]
    staged = fdr.stages(pool)
    chosen = fdr.fdr_select(columns, data.y, data.base, staged, q=0.1)
    assert list(chosen.names) == direct_fdr(columns, data.y, data.base, staged, 0.1)
    assert {"HASA2", "HESA3"} <= set(chosen.names)
    assert all(p["p_value"] <= p["threshold"] for p in chosen.path)


@pytest.mark.slow
def test_fdr_false_additions_on_pure_noise_are_rare():
    # no structure beyond the standard terms: over 40 runs the mean number of harmonics
    # added stays small (the FDR rule keeps false discoveries at q = 0.1 of those made)
    rng = np.random.default_rng(9)
    added = []
    for _ in range(40):
        data = choice.run_data(simulated_run(rng, 30, noise=1.0), order=3)
        names = choice.fit_fdr(data, np.arange(30))[1]["selection"].names
        added.append(sum(n.startswith("H") for n in names))
    # measured mean 0.2: a Bonferroni-free rule admitting 1 false harmonic per run would fail
    assert np.mean(added) < 0.5


def brute_structure_statistic(x, z, orders, y, decays):
    """2 (max log L - log L(tau = 0)) by the textbook REML likelihood above, sigma^2 at its
    closed-form maximum for each lambda = tau^2 / sigma^2 of the grid and decay pair."""
    n, p = x.shape

    def profiled(d, lam):
        v0 = np.eye(n) + lam * z @ np.diag(d) @ z.T
        vi = np.linalg.inv(v0)
        r = y - x @ np.linalg.solve(x.T @ vi @ x, x.T @ vi @ y)
        sigma2 = r @ vi @ r / (n - p)
        return brute_reml(x, z, d, y, lam * sigma2, sigma2)

    lambdas = np.exp(sky_model._LOG_LAMBDA)
    best = max(profiled(sky_model.prior_variance(orders, a, e), lam)
               for a in decays for e in decays for lam in lambdas)  # fmt: skip
    return 2 * (best - profiled(np.zeros(len(orders)), 0.0))


def test_structure_statistic_matches_the_brute_force_likelihood_ratio(small):
    x, z = small.matrix(small.standard, range(24)), small.matrix(small.harmonics, range(24))
    orders = sky_model.harmonic_orders(small.harmonics)
    with single_blas_thread():
        found = sky_model.structure_test(x, z, orders, small.y, decays=(1.0,), draws=50)
        want = brute_structure_statistic(x, z, orders, small.y, (1.0,))
    np.testing.assert_allclose(found.statistic, want, rtol=1e-8)
    assert want > 10 and found.p_value == 1 / 51  # the simulated harmonics are found


def test_auto_is_the_sky_model_where_the_test_rejects_and_between_a_weighted_average(
    small, monkeypatch
):
    train, test = np.arange(18), np.arange(18, 24)
    with single_blas_thread():
        predict, info = choice.fit_auto(small, train)
        smooth, kept = choice.fit_smooth(small, train)
    # the simulated harmonics are far beyond the null's 95 % point: the sky model itself
    assert info["likelihood_ratio"] > np.quantile(small.null_ratios, 0.95)
    assert info["weight"] == 1.0
    np.testing.assert_allclose(predict(test), smooth(test), atol=1e-9)
    # within the Monte Carlo interval of the test's critical value: (1 - w) the standard
    # terms on the kept stars plus w the sky model
    monkeypatch.setattr(choice, "weight_of", lambda ratio, null: 0.3)
    with single_blas_thread():
        predict = choice.fit_auto(small, train)[0]
    stars = train[kept["kept"]]
    x = small.matrix(small.standard, stars)
    standard = small.matrix(small.standard, test) @ np.linalg.lstsq(
        x, small.y[small.rows(stars)], rcond=None)[0]  # fmt: skip
    np.testing.assert_allclose(predict(test), 0.7 * standard + 0.3 * smooth(test), atol=1e-9)


@pytest.mark.slow
def test_structure_test_false_alarm_rate_and_the_weight_without_harmonics():
    # no structure beyond the standard terms: the test's p-value is uniform (the statistic
    # does not depend on sigma, and the null is simulated on each run's own design), so
    # auto's sky-model weight is above 0 where T passes the lower end of the Monte Carlo
    # interval of the null's 90 % point (about its 88 % point with 1000 draws) and 1 past
    # the upper end (about its 92 % point)
    rng = np.random.default_rng(21)
    runs, alarms, some, full = 150, 0, 0, 0
    with single_blas_thread():
        for _ in range(runs):
            data = choice.run_data(simulated_run(rng, 20, noise=2.0), order=2)
            args = (data.matrix(data.standard, range(20)), data.matrix(data.harmonics, range(20)),
                    sky_model.harmonic_orders(data.harmonics), data.y)  # fmt: skip
            alarms += sky_model.structure_test(*args, draws=100).p_value < 0.05
            weight = choice.smooth_weight(data, np.arange(20))[0]
            some, full = some + (weight > 0), full + (weight == 1)
    # binomial(150, 0.05): mean 7.5, SD 2.7; [1, 16] holds 99.8 % of it; binomial(150,
    # 0.08): mean 12, SD 3.3, [3, 22] holds 99.8 %; binomial(150, 0.12): mean 18, SD 4.0,
    # [7, 31] holds 99.8 %
    assert 1 <= alarms <= 16, alarms
    assert 3 <= full <= 22 and full <= some and 7 <= some <= 31, (full, some)


@pytest.mark.slow
def test_auto_finds_weak_harmonics_on_most_runs():
    # power: 30 stars with one harmonic of twice the noise (HASA2 2", HECE2 -2" at 1" noise)
    rng = np.random.default_rng(22)
    runs, full = 60, 0
    with single_blas_thread():
        for _ in range(runs):
            run = simulated_run(rng, 30, {"HASA2": 2.0, "HECE2": -2.0}, noise=1.0)
            data = choice.run_data(run, order=2)
            full += choice.smooth_weight(data, np.arange(30))[0] == 1
    assert full >= 0.8 * runs, full


def test_the_outlier_threshold_is_the_bonferroni_chi_square_quantile():
    for n in (30, 54, 86):
        t = sky_model.clip_sigma(n)
        np.testing.assert_allclose(stats.chi2.sf(t**2, 2), sky_model.CLIP_ALPHA / n, rtol=1e-12)


def test_vectorised_harmonics_match_each_terms_basis():
    rng = np.random.default_rng(4)
    for mount in ("altaz", "equat"):
        names = [*candidate_terms(mount, 2), *(("HZCA2", "HZSZ3") if mount == "altaz" else ())]
        values = rng.normal(size=len(names))
        x, y = rng.uniform(-3, 3, 30), rng.uniform(0.1, 1.4, 30)
        d_x, d_y = corrections(values, names, x, y, mount=mount, latitude_rad=0.3)
        e_x, e_y = np.zeros(30), np.zeros(30)
        for v, n in zip(values, names, strict=True):
            b_x, b_y = lookup(n, mount).basis(x, y, 0.3)
            e_x, e_y = e_x + v * np.asarray(b_x), e_y + v * np.asarray(b_y)
        np.testing.assert_allclose(d_x, e_x, atol=1e-10)
        np.testing.assert_allclose(d_y, e_y, atol=1e-10)


def test_methods_refuse_runs_too_small_to_score_out_of_sample():
    from pathlib import Path

    from isp_jax.errors import InputError
    from isp_jax.io import read_tpoint
    from isp_jax.io.tpoint_file import mask_lines
    from isp_jax.selection.auto import plan

    run = read_tpoint(Path(__file__).parent / "data" / "auxtel_20200125.dat")
    small = mask_lines(run, list(run.lines[9:]))
    for word in ("auto", "smooth", "fdr:IA,IE"):
        with pytest.raises(InputError, match="at least 10"):
            plan(small, word)


def test_harmonic_corrections_inside_a_trace_match_each_terms_basis():
    # a sky model's hundreds of harmonics summed as the factor table's quadratic form
    # (harmonics.harmonic_corrections), jitted as the fits and predictions run it: its values
    # and its derivative along the pose against each term's own basis summed in numpy
    import jax

    rng = np.random.default_rng(5)
    every = [c for c in candidate_terms("altaz", 8) if c.startswith("H")]
    names = [*rng.choice(every, 150, replace=False), "HZCA2", "HSSZ3CA", "IA", "NPAE"]
    values = rng.normal(size=len(names))
    x, y = rng.uniform(-3, 3, 12), rng.uniform(0.1, 1.4, 12)

    def each(x, y):
        e_x, e_y = np.zeros(x.size), np.zeros(x.size)
        for v, n in zip(values, names, strict=True):
            b_x, b_y = lookup(n, "altaz").basis(x, y, 0.0)
            e_x, e_y = e_x + v * np.asarray(b_x), e_y + v * np.asarray(b_y)
        return e_x, e_y

    traced = jax.jit(lambda v, x, y: corrections(v, names, x, y, mount="altaz"))
    for got, want in zip(traced(values, x, y), each(x, y), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-11)
    h = 1e-6  # central differences: error ~ h^2 f''' ~ 1e-9 of the values
    slope = jax.jvp(lambda y: traced(values, x, y)[0], (y,), (np.ones_like(y),))[1]
    difference = (each(x, y + h)[0] - each(x, y - h)[0]) / (2 * h)
    np.testing.assert_allclose(slope, difference, rtol=1e-6, atol=1e-5)
