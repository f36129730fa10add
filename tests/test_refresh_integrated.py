"""The integrated refresh (``fit --from MODEL``'s default, ``--refit-prior integrated``): the
carried covariance scaled by ``k``, with ``k`` and the stars' noise averaged over their
posterior (:func:`isp_jax.pointing.prior_scale.drift_posterior`)."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import null_space

from isp_jax.cli import main
from isp_jax.pointing.prior_scale import D_BOUNDS, NOISE_WIDTH, drift_posterior

DATA = Path(__file__).parent / "data"


def _case(rng, rows, k0, free=2, constrained=3, noise=0.7):
    matrix = rng.normal(size=(rows, free + constrained))
    root = rng.normal(size=(constrained, constrained))
    cov = root @ root.T / constrained + 0.1 * np.eye(constrained)
    mean = rng.normal(size=constrained)
    moved = mean + np.linalg.cholesky(k0 * cov) @ rng.normal(size=constrained)
    target = matrix @ np.r_[5.0, -3.0, moved] + rng.normal(0, noise, rows)
    return matrix, target, mean, cov


def _quadrature(matrix, target, mean, cov, noise, free=2, nodes=(160, 100)):
    """E[log k], E[log s] and the log evidence, written independently: scipy's null space of
    the refitted columns, the dense Gaussian density of the projected residuals (batched
    Cholesky), and Gauss-Legendre quadrature over log d (k = 1 + d) and log s (within 7 SD
    of its prior) under the stated priors."""
    q = null_space(matrix[:, :free].T)
    z = q.T @ (target - matrix[:, free:] @ mean)
    x = q.T @ matrix[:, free:]
    d_range = np.log(D_BOUNDS)
    s_range = np.log(noise) + np.array([-7, 7]) * NOISE_WIDTH
    grids = []
    for (a, b), n in zip((d_range, s_range), nodes, strict=True):
        t, w = np.polynomial.legendre.leggauss(n)
        grids.append(((b - a) * t + a + b) / 2)
        grids.append(w * (b - a) / 2)
    log_d, w_d, log_s, w_s = (g[:, None] if i < 2 else g[None, :] for i, g in enumerate(grids))
    k, s2 = 1 + np.exp(log_d), np.exp(2 * log_s)
    spread = s2[..., None, None] * np.eye(z.size) + k[..., None, None] * (x @ cov @ x.T)
    lower = np.linalg.cholesky(spread)
    white = np.linalg.solve(lower, np.broadcast_to(z, (*spread.shape[:2], z.size))[..., None])
    like = -0.5 * (
        z.size * np.log(2 * np.pi)
        + np.sum(white[..., 0] ** 2, axis=-1)
        + 2 * np.sum(np.log(np.diagonal(lower, axis1=-2, axis2=-1)), axis=-1)
    )
    prior = (
        -0.5 * ((log_s - np.log(noise)) / NOISE_WIDTH) ** 2
        - np.log(NOISE_WIDTH * np.sqrt(2 * np.pi))
        - np.log(d_range[1] - d_range[0])
    )
    log_f = like + prior
    top = log_f.max()
    f = np.exp(log_f - top) * w_d * w_s
    mass = f.sum()
    return (np.sum(f * np.log(k)) / mass, np.sum(f * log_s) / mass, top + np.log(mass))


@pytest.mark.parametrize(("rows", "k0"), [(8, 1.0), (12, 50.0)])
def test_the_posterior_means_and_evidence_are_scipys_quadrature(rows, k0):
    matrix, target, mean, cov = _case(np.random.default_rng(rows), rows, k0)
    found = drift_posterior(matrix, target, mean, cov, noise=0.7)
    log_k, log_s, evidence = _quadrature(matrix, target, mean, cov, 0.7)
    assert np.log(found["k"]) == pytest.approx(log_k, abs=2e-3)
    assert np.log(found["s"]) == pytest.approx(log_s, abs=1e-3)
    assert found["log_evidence"] == pytest.approx(evidence, abs=2e-3)
    lo, hi = found["k_interval"]
    assert lo < found["k"] < hi and found["prior"]["s"] == "lognormal"


def test_few_stars_keep_k_where_the_prior_and_stars_agree_many_follow_the_stars():
    # 60 rows drifted by k0 = 300: the posterior interval holds it; the maximum-likelihood
    # k of 5 rows of a night without drift can be anything, the posterior's stays moderate
    rng = np.random.default_rng(3)
    matrix, target, mean, cov = _case(rng, 60, 300.0)
    found = drift_posterior(matrix, target, mean, cov, noise=0.7)
    assert found["k_interval"][0] < 300 < found["k_interval"][1]
    ks = [drift_posterior(*_case(rng, 5, 1.0), noise=0.7)["k"] for _ in range(40)]
    assert np.median(ks) < 10 and min(ks) >= 1.0


def test_the_cli_default_refresh_is_integrated_and_says_so(tmp_path):
    first, second = DATA / "mmt_raw_20230924.dat", DATA / "mmt_raw_20250326.dat"
    assert main(["fit", str(first), "--out", str(tmp_path / "a")]) in (0, 3)
    code = main(["fit", str(second), "--from", str(tmp_path / "a" / "model.json"),
                 "--out", str(tmp_path / "b")])  # fmt: skip
    assert code in (0, 3)
    refresh = json.loads((tmp_path / "b" / "fit.json").read_text())["refresh"]
    scale = refresh["prior_scale"]
    assert refresh["prior"] and scale["method"] == "integrated"
    assert scale["k_interval"][0] <= scale["k"] <= scale["k_interval"][1]
    assert refresh["star_sigma_arcsec"] == pytest.approx(scale["s"])
    assert f"k = {scale['k']:.3g}" in (tmp_path / "b" / "report.md").read_text()
    # the stars determine the refitted terms and part of the constrained ones
    assert 2 < refresh["effective_terms"] < 2 + len(refresh["constrained"])
    assert main(["fit", str(second), "--from", str(tmp_path / "a" / "model.json"),
                 "--refit-prior", "model", "--out", str(tmp_path / "c")]) in (0, 3)  # fmt: skip
    model = json.loads((tmp_path / "c" / "fit.json").read_text())["refresh"]["prior_scale"]
    assert model["method"] == "model" and model["k"] == 1.0


def test_the_scatter_checks_dof_counts_the_constrained_terms_by_the_stars_share():
    # the trace of the star rows' hat matrix, IA and IE free, CA and NPAE under the prior
    # (numpy's normal equations here, the stars weighted by the refresh's sigma)
    from isp_jax.fitting.verdict import refresh_effective_terms
    from isp_jax.io import read_tpoint
    from isp_jax.pointing.refresh import refresh_problem
    from isp_jax.selection.selection import design

    run = read_tpoint(DATA / "auxtel_20220406.dat")
    terms = {"IA": -240.0, "IE": 10.0, "CA": 20.0, "NPAE": 90.0, "AN": 39.0}
    cov = np.array([[9.0, 2.0], [2.0, 16.0]])
    problem = refresh_problem(
        run,
        terms,
        "IA,IE",
        prior=True,
        covariance=cov,
        covariance_names=["CA", "NPAE"],
        noise={"sigma_arcsec": 3.0},
    )
    x = design(run, ["IA", "IE", "CA", "NPAE"])[0] / 3.0
    precision = np.zeros((4, 4))
    precision[2:, 2:] = np.linalg.inv(cov)
    want = np.trace(x @ np.linalg.solve(x.T @ x + precision, x.T))
    assert refresh_effective_terms(problem) == pytest.approx(want, rel=1e-9)
    assert 2 < want < 4


def test_without_drift_the_integrated_refresh_costs_little_on_few_stars():
    """40 simulated pairs whose constrained terms did not drift (only the refitted two
    moved): the first night's least squares carried with its covariance, refreshed on 12 of
    the second night's 40 stars (5 random sets each) predicting the other 28, by the
    posterior mode under N(mu, k C) (numpy here) with the integrated k and s, and with k = 1
    at the model's noise. The integrated refresh's RMS over the model refresh's exceeds 1.05
    on at most 5 % of the pairs + 3 binomial SD, and is 1.03 at most on average."""
    rng = np.random.default_rng(8)
    free, constrained, noise = 2, 6, 1.0
    ratios = []
    for _ in range(40):
        truth = rng.normal(0, 5, free + constrained)
        first = rng.normal(size=(80, free + constrained))
        y1 = first @ truth + rng.normal(0, noise, 80)
        mu = np.linalg.lstsq(first, y1, rcond=None)[0]
        s2 = np.sum((y1 - first @ mu) ** 2) / (80 - mu.size)
        cov = s2 * np.linalg.inv(first.T @ first)[free:, free:]
        moved = truth.copy()
        moved[:free] += rng.normal(0, 10, free)
        second = rng.normal(size=(80, free + constrained))
        y2 = second @ moved + rng.normal(0, noise, 80)
        errors = {"model": 0.0, "integrated": 0.0}
        for _ in range(5):
            stars = rng.choice(40, 12, replace=False)
            keep = np.zeros(80, bool)
            keep[np.r_[stars, 40 + stars]] = True
            found = drift_posterior(second, y2, mu[free:], cov, keep, noise=np.sqrt(s2))
            for how, k, s in (("model", 1.0, np.sqrt(s2)), ("integrated", found["k"],
                                                            found["s"])):  # fmt: skip
                a = second[keep] / s
                precision = np.zeros((mu.size,) * 2)
                precision[free:, free:] = np.linalg.inv(k * cov)
                prior_mean = np.r_[np.zeros(free), mu[free:]]
                theta = np.linalg.solve(
                    a.T @ a + precision, a.T @ (y2[keep] / s) + precision @ prior_mean
                )
                errors[how] += np.sum((y2 - second @ theta)[~keep] ** 2)
        ratios.append(np.sqrt(errors["integrated"] / errors["model"]))
    ratios = np.asarray(ratios)
    allowed = 40 * 0.05 + 3 * np.sqrt(40 * 0.05 * 0.95)
    assert np.sum(ratios > 1.05) <= allowed, np.sort(ratios)[-5:]
    assert ratios.mean() < 1.03, ratios.mean()
