"""The verdict's comparison with the standard terms: a paired test of the same stars'
out-of-sample errors, against scipy's paired t test and brute-force refits, and its false
alarm rate on simulated runs without structure."""

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from isp_jax.io import read_tpoint
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.terms import corrections
from isp_jax.runtime.blas_threads import single_blas_thread
from isp_jax.selection import choice
from isp_jax.selection.auto import method_line, method_worse_than_standard
from isp_jax.selection.model_plan import method_plan
from isp_jax.selection.selection import WORSE_ALPHA, design, loo_errors, paired_comparison
from isp_jax.units import ARCSEC

RUN_0125 = Path(__file__).parent / "data" / "auxtel_20200125.dat"
STANDARD = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0}


def structureless_run(rng, n, noise):
    """``n`` stars whose offsets are standard terms and Gaussian noise (arcsec per
    coordinate) only: no harmonic structure."""
    az, el = rng.uniform(0, 2 * np.pi, n), rng.uniform(np.radians(20), np.radians(80), n)
    d_x, d_y = corrections(np.array(list(STANDARD.values())), list(STANDARD), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, noise, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, noise, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


def test_paired_comparison_is_scipys_one_sided_paired_t_test():
    rng = np.random.default_rng(3)
    standard = rng.chisquare(2, 25)
    for shift in (0.0, 0.3, 1.5):
        errors = standard * rng.uniform(0.7, 1.5, 25) + shift
        found = paired_comparison(errors, standard)
        d = errors - standard
        np.testing.assert_allclose(found["paired_difference_arcsec2"], np.mean(d), rtol=1e-12)
        se = np.sqrt(np.sum((d - d.mean()) ** 2) / (d.size - 1) / d.size)
        np.testing.assert_allclose(found["paired_difference_se_arcsec2"], se, rtol=1e-12)
        want = stats.ttest_rel(errors, standard, alternative="greater")
        np.testing.assert_allclose(found["paired_t"], want.statistic, rtol=1e-10)
        np.testing.assert_allclose(found["paired_p_value"], want.pvalue, rtol=1e-8)
        assert found["worse_beyond_noise"] == (want.pvalue < WORSE_ALPHA)
    assert paired_comparison([1.0, np.inf], [1.0, 2.0])["worse_beyond_noise"]


def test_exact_loo_errors_are_refits_without_each_star_on_a_real_run():
    run = read_tpoint(RUN_0125)
    matrix, target = design(run, ["IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX"])
    n = target.size // 2
    brute = []
    for i in range(n):
        keep = np.ones(2 * n, bool)
        keep[[i, n + i]] = False
        theta = np.linalg.lstsq(matrix[keep], target[keep], rcond=None)[0]
        left = target[[i, n + i]] - matrix[[i, n + i]] @ theta
        brute.append(left @ left)
    np.testing.assert_allclose(loo_errors(matrix, target), brute, rtol=1e-9)


def _record(errors, standard, chosen="average"):
    rms = {"nested_loo_rms_arcsec": float(np.sqrt(np.mean(errors))),
           "standard_loo_rms_arcsec": float(np.sqrt(np.mean(standard))),
           "leave_block_out_rms_arcsec": 1.0, "standard_leave_block_out_rms_arcsec": 1.0,
           "blocks": 10}  # fmt: skip
    return {"method": "auto", "chosen": chosen, **rms, **paired_comparison(errors, standard)}


def test_worse_within_noise_is_a_note_and_beyond_it_a_verdict_reason():
    rng = np.random.default_rng(5)
    standard = rng.chisquare(2, 30)
    scatter = rng.normal(0.0, 1.0, 30)
    noisy = standard + scatter - scatter.mean() + 0.05  # worse on average, inside its noise
    within = _record(noisy, standard)
    assert within["paired_difference_arcsec2"] > 0 and not within["worse_beyond_noise"]
    assert method_worse_than_standard(within) is None
    assert "only within noise" in method_line(within)
    beyond = _record(standard + 0.5 + rng.uniform(0, 0.1, 30), standard)
    assert "paired t" in method_worse_than_standard(beyond)
    assert "within noise" not in method_line(beyond)
    assert method_worse_than_standard(_record(standard + 1.0, standard, "standard")) is None


def test_the_method_record_carries_each_stars_errors_and_their_paired_test():
    run = read_tpoint(RUN_0125)
    record = method_plan(run, "smooth").meta
    data = choice.run_data(run)
    with single_blas_thread():
        nested = choice.nested_loo_errors(data, choice.fit_smooth)
    np.testing.assert_allclose(record["nested_loo_errors_arcsec2"], nested, rtol=1e-9)
    stars = np.arange(data.n_stars)
    standard = loo_errors(data.matrix(data.standard, stars), data.y)
    np.testing.assert_allclose(record["standard_loo_errors_arcsec2"], standard, rtol=1e-9)
    d = nested - standard
    np.testing.assert_allclose(record["paired_difference_se_arcsec2"],
                               d.std(ddof=1) / np.sqrt(d.size), rtol=1e-9)  # fmt: skip
    np.testing.assert_allclose(record["nested_loo_rms_arcsec"], np.sqrt(nested.mean()))


@pytest.mark.slow
def test_auto_is_rarely_called_worse_than_the_standard_terms_on_runs_without_structure():
    # the standard terms and Gaussian noise only, 20 stars: the whole verdict (auto's nested
    # LOO against the standard terms' LOO, the paired test) run as fit does
    rng = np.random.default_rng(33)
    runs, alarms = 100, 0
    with single_blas_thread():
        for _ in range(runs):
            data = choice.run_data(structureless_run(rng, 20, noise=2.0), order=3)
            stars = np.arange(data.n_stars)
            nested = choice.nested_loo_errors(data, choice.fit_auto)
            standard = loo_errors(data.matrix(data.standard, stars), data.y)
            alarms += paired_comparison(nested, standard)["worse_beyond_noise"]
    # at most WORSE_ALPHA: binomial(100, 0.05) has mean 5, SD 2.2; <= 11 holds 99.7 % of it
    assert alarms <= 11, alarms


def test_the_sky_models_weight_ramps_across_the_monte_carlo_interval_of_the_10_percent_point():
    # the interval: order statistics of the draws, by brute force from the binomial
    null = stats.chi2(3).rvs(size=1000, random_state=np.random.default_rng(3))
    ordered = np.sort(null)
    counts = np.arange(1001)
    cdf = stats.binom(1000, 0.9).cdf(counts)
    r = int(np.argmax(cdf >= 0.025))  # smallest r with P(B <= r) >= 2.5 %
    s = int(np.argmax(cdf >= 0.975)) + 1
    lo, hi = choice.critical_interval(null)
    assert (lo, hi) == (ordered[r - 1], ordered[s - 1])
    assert lo < np.quantile(null, 0.9) < hi
    for ratio in (0.0, lo - 1e-9, lo, (lo + hi) / 2, hi, hi + 1e-9, 40.0):
        want = min(max((ratio - lo) / (hi - lo), 0.0), 1.0)
        np.testing.assert_allclose(choice.weight_of(ratio, null), want, rtol=1e-12, atol=0)
    near = [choice.weight_of(hi + e, null) - choice.weight_of(hi - e, null)
            for e in (1e-6, 1e-9)]  # fmt: skip
    assert max(near) < 1e-4  # continuous: no switch that one star can flip
    # coverage of the true 90 % point, chi2(3)'s, over 400 sets of 1000 draws: at least 95 %
    # by construction; binomial(400, 0.95) has SD 4.4 covered sets, so >= 367 holds 99.9 %
    rng = np.random.default_rng(4)
    truth = stats.chi2(3).ppf(0.9)
    covered = sum(a <= truth <= b for a, b in (choice.critical_interval(stats.chi2(3).rvs(
        size=1000, random_state=rng)) for _ in range(400)))  # fmt: skip
    assert covered >= 367, covered
    # AuxTel 2020-01-25 (17 stars): T = 1.25 on all stars, so exactly the standard terms
    run = read_tpoint(RUN_0125)
    data = choice.run_data(run)
    stars = np.arange(data.n_stars)
    with single_blas_thread():
        predict, info = choice.fit_auto(data, stars)
        t90 = np.quantile(data.null_ratios, 0.9)
    assert info["weight"] == 0.0 and 0 < info["likelihood_ratio"] < 2 < t90
    x = data.matrix(data.standard, stars)
    b = np.linalg.lstsq(x, data.y, rcond=None)[0]
    np.testing.assert_allclose(predict(stars), x @ b, atol=1e-9)


def test_auto_without_evidence_of_harmonics_says_it_is_the_standard_terms():
    from isp_jax.report.pointing import method_markdown

    rng = np.random.default_rng(8)
    standard = rng.chisquare(2, 20)
    record = _record(standard + rng.normal(0, 0.01, 20), standard, "standard")
    record |= {"smooth_weight": 0.0, "structure_test": {"p_value": 0.37}}
    assert "the model is the standard terms" in method_markdown(record)
    assert "averaged" not in method_line(record) and "weight 0" in method_line(record)
