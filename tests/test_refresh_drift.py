"""The drift refresh (``fit --from MODEL --refit-prior drift``): the carried covariance
scaled by ``k``, with ``k`` and the stars' noise by maximum marginal likelihood
(:mod:`isp_jax.pointing.prior_scale`)."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import null_space
from scipy.stats import multivariate_normal

from isp_jax.cli import main
from isp_jax.errors import InputError
from isp_jax.pointing.prior_scale import K_BOUNDS, LEVEL, drift_likelihood, log_marginal

DATA = Path(__file__).parent / "data"


def _system(rng, rows=40, free=2, constrained=4):
    matrix = rng.normal(size=(rows, free + constrained))
    root = rng.normal(size=(constrained, constrained))
    cov = root @ root.T / constrained + 0.1 * np.eye(constrained)
    return matrix, cov, rng.normal(size=constrained)


def _scipy_density(matrix, target, mean, cov, k, s, free=2):
    """The projected residuals' Gaussian density, written independently: scipy's null space
    of the refitted columns (another orthonormal basis) and its multivariate normal."""
    q = null_space(matrix[:, :free].T)
    z = q.T @ (target - matrix[:, free:] @ mean)
    x = q.T @ matrix[:, free:]
    return multivariate_normal(np.zeros(z.size), s**2 * np.eye(z.size) + k * x @ cov @ x.T
                               ).logpdf(z)  # fmt: skip


def test_the_marginal_likelihood_is_scipys_and_the_found_k_s_its_maximum():
    rng = np.random.default_rng(4)
    matrix, cov, mean = _system(rng)
    drifted = mean + np.linalg.cholesky(30.0 * cov) @ rng.normal(size=mean.size)
    target = matrix @ np.r_[5.0, -3.0, drifted] + rng.normal(0, 0.7, matrix.shape[0])
    for k, s in ((1.0, 1.0), (30.0, 0.7), (0.05, 2.5)):
        np.testing.assert_allclose(
            log_marginal(matrix, target, mean, cov, k, s),
            _scipy_density(matrix, target, mean, cov, k, s),
            rtol=1e-10,
        )
    found = drift_likelihood(matrix, target, mean, cov)
    k, s = found["k"], found["s"]
    best = _scipy_density(matrix, target, mean, cov, k, s)
    np.testing.assert_allclose(found["log_likelihood"], best, rtol=1e-10)
    for dk, ds in ((1.05, 1), (1 / 1.05, 1), (1, 1.01), (1, 1 / 1.01)):
        assert _scipy_density(matrix, target, mean, cov, k * dk, s * ds) < best
    # the interval: where the profile drops by chi2_1(0.68) / 2 = 0.494 from its maximum
    lo, hi = found["k_interval"]
    assert lo < k < hi and found["level"] == LEVEL and not found["at_bound"]

    def profile(k):
        return max(_scipy_density(matrix, target, mean, cov, k, s) for s in
                   found["s"] * np.geomspace(0.8, 1.25, 121))  # fmt: skip

    for end in (lo, hi):
        assert abs(best - profile(end) - 0.4944) < 0.01
    # the noise given: k alone, the maximum at that s
    given = drift_likelihood(matrix, target, mean, cov, s=1.3)
    assert given["s"] == pytest.approx(1.3)
    at = _scipy_density(matrix, target, mean, cov, given["k"], 1.3)
    assert at > max(_scipy_density(matrix, target, mean, cov, given["k"] * f, 1.3)
                    for f in (1.05, 1 / 1.05))  # fmt: skip
    # a fold: the rows of keep only
    keep = np.arange(matrix.shape[0]) % 4 != 0
    np.testing.assert_allclose(
        log_marginal(matrix, target, mean, cov, 2.0, 0.8, keep=keep),
        _scipy_density(matrix[keep], target[keep], mean, cov, 2.0, 0.8),
    )


def test_k_is_recovered_within_its_interval_on_simulated_nights():
    # nights whose constrained terms moved from the carried values by N(0, k0 C): the 68 %
    # profile interval holds k0 on 68 % of them (binomial, 60 nights: 3 SD = 18 points;
    # the profile interval is asymptotic, with 12 constrained terms a little narrow)
    rng = np.random.default_rng(11)
    held = []
    for k0 in (1.0, 25.0):
        for _ in range(30):
            matrix, cov, mean = _system(rng, rows=60, constrained=12)
            theta = mean + np.linalg.cholesky(k0 * cov) @ rng.normal(size=mean.size)
            target = matrix @ np.r_[rng.normal(0, 10, 2), theta] + rng.normal(0, 0.5, 60)
            lo, hi = drift_likelihood(matrix, target, mean, cov)["k_interval"]
            held.append(lo <= k0 <= hi)
    assert abs(np.mean(held) - LEVEL) < 3 * np.sqrt(LEVEL * (1 - LEVEL) / len(held))


def test_k_is_bounded_and_says_so():
    # the terms did not drift and the stars say nothing of them (their columns ~ 0): the
    # likelihood is flat in k, which stays inside the stated range
    rng = np.random.default_rng(2)
    matrix, cov, mean = _system(rng)
    matrix[:, 2:] *= 1e-9
    target = matrix @ np.r_[1.0, 2.0, mean] + rng.normal(0, 1.0, matrix.shape[0])
    found = drift_likelihood(matrix, target, mean, cov)
    assert K_BOUNDS[0] <= found["k"] <= K_BOUNDS[1]
    assert found["k_interval"][0] == pytest.approx(K_BOUNDS[0])
    assert found["k_interval"][1] == pytest.approx(K_BOUNDS[1])
    # two stars: 4 residuals, 2 left after IA and IE, for the two variances: refused
    with pytest.raises(InputError, match="too few stars"):
        drift_likelihood(matrix[:4], target[:4], mean, cov)


def test_the_drift_refresh_of_a_mod_file_end_to_end(tmp_path):
    # TPOINT's .mod of 2020-02-19 (sigmas: a diagonal covariance) on the next night: fit.json
    # records k, its interval and s, the stars are weighted by s, and the scatter check
    # counts k and s among the estimated beside the terms the stars determined (2n - 2 -
    # effective terms degrees of freedom); the report says k
    out = tmp_path / "drift"
    assert main(["fit", str(DATA / "auxtel_20200314.dat"), "--from",
                 str(DATA / "auxtel_20200219_manual.mod"), "--refit-prior", "drift", "--out",
                 str(out)]) == 0  # fmt: skip
    result = json.loads((out / "fit.json").read_text())
    refresh, scale = result["refresh"], result["refresh"]["prior_scale"]
    assert refresh["prior"] is True and refresh["constrained"] == ["CA", "AN", "AW", "NRX", "NRY"]
    lo, hi = scale["k_interval"]
    assert K_BOUNDS[0] < lo < scale["k"] < hi < K_BOUNDS[1] and not scale["at_bound"]
    assert refresh["star_sigma_arcsec"] == scale["s"]
    effective = refresh["effective_terms"]
    assert 2 < effective < 2 + len(refresh["constrained"])
    assert f"on {2 * result['n_stars'] - 2 - effective:.3g} dof" in " ".join(refresh["notes"])
    assert f"k = {scale['k']:.3g}" in (out / "report.md").read_text()


@pytest.mark.slow  # two CLI fits
def test_the_drift_refresh_end_to_end(tmp_path):
    # MMT 2021's model carried two years on: its terms drifted by far more than its
    # covariance says (k >> 1); the drift refresh weighs the stars by the night's own
    # scatter, and fit.json's refresh block records k, its interval and s. The night
    # scatters more than the 2021 model's noise (0.97 against 0.68 arcsec per coordinate):
    # the scatter check, k and s counted as estimated, says so (not trusted, exit 3)
    fitted = tmp_path / "fit2021"
    assert main(["fit", str(DATA / "mmt_raw_20210821.dat"), "--out", str(fitted)]) == 0
    out = tmp_path / "drift"
    assert (
        main(
            [
                "fit",
                str(DATA / "mmt_raw_20230702.dat"),
                "--from",
                str(fitted / "model.json"),
                "--refit-prior",
                "drift",
                "--out",
                str(out),
            ]
        )
        == 3
    )
    result = json.loads((out / "fit.json").read_text())
    refresh, scale = result["refresh"], result["refresh"]["prior_scale"]
    assert refresh["prior"] is True and 100 < scale["k"] < K_BOUNDS[1]
    assert scale["k_interval"][0] < scale["k"] < scale["k_interval"][1]
    assert refresh["star_sigma_arcsec"] == scale["s"]
    # the night's own scatter (not the 2021 model's noise), k and s counted as estimated
    # beside the effective terms
    assert 0.5 < scale["s"] / (result["sky_rms_arcsec"] / np.sqrt(2)) < 1.5
    n, effective = 2 * result["n_stars"], refresh["effective_terms"]
    assert 2 < effective < 2 + len(refresh["constrained"])  # k >> 1: nearly every term free
    assert f"on {n - effective - 2:.3g} dof" in " ".join(refresh["reasons"])
    assert "at the model's noise" in " ".join(result["verdict"]["reasons"])
    assert f"k = {scale['k']:.3g}" in (out / "report.md").read_text()


@pytest.mark.slow  # a sky model's fit and its refresh
def test_the_drift_refresh_of_a_sky_model_estimates_k_and_s_with_its_harmonics_scaled(tmp_path):
    # auto's sky model of 2020-03-14 carried to 2022-04-06, where its harmonics are nearly
    # gone (rho ~ 0.05): k and s estimated again with them scaled, so the stars' weight s
    # is the refreshed fit's own scatter (chi2/dof ~ 1), and the scatter check counts rho,
    # k and s among the estimated beside the terms the stars determined (2n - 3 - effective
    # terms degrees of freedom)
    fitted = tmp_path / "auto"
    assert main(["fit", str(DATA / "auxtel_20200314.dat"), "--terms", "auto", "--out",
                 str(fitted)]) == 0  # fmt: skip
    out = tmp_path / "drift"
    assert main(["fit", str(DATA / "auxtel_20220406.dat"), "--from", str(fitted / "model.json"),
                 "--refit-prior", "drift", "--out", str(out)]) == 0  # fmt: skip
    result = json.loads((out / "fit.json").read_text())
    refresh = result["refresh"]
    assert refresh["carried_harmonics"]["persistence"]["rho"] < 0.3
    assert 0.8 < result["residual_variance"] < 1.25
    dof = 2 * result["n_stars"] - refresh["effective_terms"] - 3
    assert f"on {dof:.3g} dof" in " ".join(refresh["notes"])
