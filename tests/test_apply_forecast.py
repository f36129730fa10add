"""The noise a model carries and ``apply``'s forecast check of a new night (issue 29).

The noise block is checked against numpy sums of the fit's residuals and against
TPOINT's own ``.mod`` files; the check's false-alarm rate against nights simulated (in
the test, with numpy) from the model's predictive distribution, its power on clearly bad
nights, and the verdicts on the real runs of ``tests/data``.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from isp_jax import build_problem, fit
from isp_jax.apply.calibration import Calibration
from isp_jax.apply.forecast import Forecast, check_night, forecast_check, predictive
from isp_jax.apply.model import CalibrationModel, load_model
from isp_jax.apply.modelfile import model_to_json
from isp_jax.apply.noise import read_noise
from isp_jax.apply.residuals import problem_for
from isp_jax.cli import main
from isp_jax.errors import InputError
from isp_jax.information.jacobian import jacobian
from isp_jax.io import read_tpoint
from isp_jax.io.modfile import read_mod

DATA = Path(__file__).parent / "data"
TRAIN, NEXT = DATA / "auxtel_20220406.dat", DATA / "auxtel_20200314.dat"


@pytest.fixture(scope="module")
def trained():
    """The default TPOINT fit of one AuxTel night, its model, and the next night's run."""
    run = read_tpoint(TRAIN)
    result = fit(build_problem(run, model="tpoint"))
    return run, result, CalibrationModel.from_fit(result), read_tpoint(NEXT)


# ---------------------------------------------------------------- every model carries its noise


def test_a_pointing_fit_carries_its_sky_noise_with_its_dof(trained):
    run, result, model, _ = trained
    problem = result.problem
    used = np.asarray(problem.mask) > 0
    r = np.asarray(result.residuals)[used]
    n, m = int(used.sum()), len(result.names)  # residuals, free terms
    assert model.noise["statistic"] == "sky_rms" and model.noise["dof"] == n - m
    np.testing.assert_allclose(model.noise["sigma_arcsec"], np.sqrt(np.sum(r**2) / (n - m)),
                               rtol=1e-12)  # fmt: skip
    # the sky RMS per coordinate corrected for the terms: sky_rms sqrt(stars / (2 stars - m))
    stars = n // 2
    sky_rms = np.sqrt(np.sum(r**2) / stars)
    np.testing.assert_allclose(model.noise["sigma_arcsec"],
                               sky_rms * np.sqrt(stars / (2 * stars - m)), rtol=1e-12)  # fmt: skip
    saved = model_to_json(model)
    assert saved["sigma_arcsec"] == saved["noise"]["sigma_arcsec"] == model.noise["sigma_arcsec"]
    assert saved["statistics"]["sigma_arcsec"] == 1.0  # the sigma the fit was weighted with


def test_a_regularised_sky_model_carries_its_reml_noise_with_its_effective_dof(trained):
    """``--terms smooth`` fits its standard terms with the harmonics held: chi^2 / (n - m)
    would count 8 terms where about trace H were fitted. The noise is the REML sigma with
    ``n - trace H`` degrees of freedom."""
    import dataclasses

    _, result, _, _ = trained
    smooth = {"sigma_arcsec": 0.8138, "effective_terms": 41.82}
    problem = result.problem.with_info(sky_model={"method": "smooth", "smooth": smooth})
    smoothed = dataclasses.replace(result, problem=problem)
    noise = CalibrationModel.from_fit(smoothed).noise
    n = int(np.sum(np.asarray(result.problem.mask) > 0))
    assert noise["statistic"] == "sky_rms" and noise["dof"] == n - 42
    np.testing.assert_allclose(noise["sigma_arcsec"], 0.8138, rtol=1e-12)


def test_a_given_sigma_is_the_noise_and_a_grid_fit_carries_its_own():
    from isp_jax.simulate import simulate_grid

    run = read_tpoint(TRAIN)
    given = CalibrationModel.from_fit(fit(build_problem(run, model="tpoint", sigma_arcsec=60.0)))
    assert given.noise == {"sigma_arcsec": 60.0, "dof": None, "statistic": "given",
                           "n_residuals": 2 * run.n_used, "population": None}  # fmt: skip
    grid = simulate_grid(noise_arcsec=1.0, seed=3)
    result = fit(build_problem(grid))
    noise = CalibrationModel.from_fit(result).noise
    r = np.asarray(result.residuals)[np.asarray(result.problem.mask) > 0]
    assert noise["statistic"] == "residual_rms" and noise["dof"] == r.size - len(result.names)
    np.testing.assert_allclose(noise["sigma_arcsec"], np.sqrt(np.sum(r**2) / noise["dof"]),
                               rtol=1e-12)  # fmt: skip
    assert 0.8 < noise["sigma_arcsec"] < 1.2  # the simulated 1 arcsec


def test_tpoint_sigmas_become_standard_errors_and_the_T_record_the_noise():
    """TPOINT's six-term model of 2022-04-06, against our refit of the run: the file's
    sigmas x sqrt(n/(2n - m)) are our standard errors within 1 %, its T record our noise."""
    path = DATA / "auxtel_20220406_six_terms.mod"
    mod = read_mod(path)
    model = load_model(path)
    ours = fit(build_problem(read_tpoint(TRAIN), model="tpoint", free=list(mod.names)))
    np.testing.assert_allclose(model.stderr, ours.stderr, rtol=0.01)
    factor = math.sqrt(54 / (108 - 6))
    np.testing.assert_allclose(model.stderr, np.array(mod.sigmas) * factor, rtol=1e-12)
    noise = CalibrationModel.from_fit(ours).noise
    assert model.noise["statistic"] == "mod_T_record" and model.noise["dof"] == 108 - 6
    np.testing.assert_allclose(model.noise["sigma_arcsec"], noise["sigma_arcsec"], rtol=1e-3)
    assert model.statistics["correlations"] == "missing"
    assert "no correlations" in model.statistics["covariance_note"]
    assert np.count_nonzero(model.covariance - np.diag(np.diag(model.covariance))) == 0


def test_the_noise_block_is_read_back_and_checked(tmp_path, trained):
    _, _, model, _ = trained
    path = model.save(tmp_path / "model.json")
    assert load_model(path).noise == model.noise
    obj = json.loads(path.read_text())
    del obj["noise"]
    path.write_text(json.dumps(obj))
    assert load_model(path).noise is None  # an older file: noise unknown
    for bad in ({"sigma_arcsec": -1, "statistic": "sky_rms"}, {"sigma_arcsec": 1.0},
                {"sigma_arcsec": 1.0, "statistic": "population"},
                {"sigma_arcsec": 1.0, "statistic": "sky_rms", "dof": 2.5}):  # fmt: skip
        with pytest.raises(InputError, match="noise"):
            read_noise(bad)


# ---------------------------------------------------------------- forecast, then check


def _simulated_nights(trained, sigma, n_nights, rng, *, scale=1.0):
    """Nights from the model's own predictive law (numpy): the fit's noise estimate
    s^2 = sigma^2 chi2(nu)/nu and covariance s^2 K0, a new night r = J dtheta + e with
    dtheta ~ N(0, sigma^2 K0) and e ~ N(0, (scale sigma)^2)."""
    _, result, model, nxt = trained
    k0 = result.covariance / result.residual_variance  # arcsec^2 per unit sigma^2
    problem = problem_for(model, nxt)
    used = np.asarray(problem.mask) > 0
    jac = jacobian(problem, model.values, sigma=1.0)[used]
    nu = model.noise["dof"]
    lower = np.linalg.cholesky(k0)
    for _ in range(n_nights):
        s2 = sigma**2 * rng.chisquare(nu) / nu
        theta = sigma * lower @ rng.standard_normal(lower.shape[0])
        r = jac @ theta + scale * sigma * rng.standard_normal(jac.shape[0])
        w, v = np.linalg.eigh(s2 * k0)
        forecast = Forecast(d=np.full(r.size, s2), a=jac @ (v * np.sqrt(w)),
                            channels=np.asarray(problem.channels)[used],
                            noise={"sigma_arcsec": math.sqrt(s2), "dof": nu,
                                   "statistic": "sky_rms"})  # fmt: skip
        yield forecast, r


@pytest.mark.parametrize("alpha", [0.01, 0.05])
def test_the_false_alarm_rate_is_alpha_on_nights_from_the_models_forecast(trained, alpha):
    """2000 simulated nights of the next AuxTel night's stars: the rate of 'recalibrate'
    within 4 binomial standard deviations of alpha."""
    rng = np.random.default_rng(29)
    m = 2000
    fails = sum(check_night(f, r, alpha=alpha)["verdict"] == "recalibrate"
                for f, r in _simulated_nights(trained, 2.0, m, rng))  # fmt: skip
    sd = math.sqrt(m * alpha * (1 - alpha))
    assert abs(fails - m * alpha) < 4 * sd, (fails, m * alpha)


def test_the_check_finds_a_night_twice_as_noisy_as_claimed(trained):
    rng = np.random.default_rng(30)
    verdicts = [check_night(f, r)["verdict"]
                for f, r in _simulated_nights(trained, 2.0, 200, rng, scale=2.0)]  # fmt: skip
    assert verdicts.count("recalibrate") >= 198


def test_the_statistic_is_the_quadratic_form_of_the_dense_covariance(trained):
    """Q = r^T C^-1 r (Woodbury in the code) against numpy's dense solve; the predicted RMS
    is sqrt(trace C / n)."""
    _, _, model, nxt = trained
    problem = problem_for(model, nxt)
    used = np.asarray(problem.mask) > 0
    jac = jacobian(problem, model.values, sigma=1.0)[used]
    cov = jac @ model.covariance @ jac.T + model.noise["sigma_arcsec"] ** 2 * np.eye(jac.shape[0])
    r = np.asarray(problem.residuals(model.values))[used]
    check = forecast_check(model, problem, problem.residuals(model.values))
    np.testing.assert_allclose(check["test"]["value"], r @ np.linalg.solve(cov, r), rtol=1e-9)
    np.testing.assert_allclose(check["predicted_rms_arcsec"], np.sqrt(np.trace(cov) / r.size),
                               rtol=1e-12)  # fmt: skip
    want = stats.f.sf(check["test"]["value"] / r.size, r.size, model.noise["dof"])
    np.testing.assert_allclose(check["test"]["p_value"], want, rtol=1e-9)


def _population(model, mean, sd):
    noise = {"sigma_arcsec": math.exp(mean), "dof": None, "statistic": "population",
             "n_residuals": None, "population": {"log_sigma_mean": mean, "log_sigma_sd": sd,
                                                 "n_nights": 5}}  # fmt: skip
    fields = {k: getattr(model, k) for k in ("kind", "setup", "names", "values", "fixed",
                                             "covariance", "mount", "latitude_rad")}  # fmt: skip
    return Calibration(**fields, noise=noise)


def test_a_population_noise_without_spread_is_the_chi2_test(trained):
    """log sd 0: the Monte Carlo mixture is chi2(n) of Q at the one noise, to its MC error."""
    _, _, model, nxt = trained
    pop = _population(model, math.log(2.5), 0.0)
    problem = problem_for(pop, nxt)
    rng = np.random.default_rng(5)
    forecast = predictive(pop, problem)
    r = np.sqrt(forecast.d) * rng.standard_normal(forecast.d.size) * 1.1
    check = check_night(forecast, r)
    want = stats.chi2.sf(check["test"]["value"], r.size)
    assert abs(check["test"]["p_value"] - want) < 4 * math.sqrt(want * (1 - want) / 20_000) + 1e-4


@pytest.mark.slow
def test_the_false_alarm_rate_of_a_population_noise_by_simulation(trained, monkeypatch):
    """400 nights whose noise is drawn from the lognormal population: 'recalibrate' at a
    rate within 4 binomial standard deviations of alpha = 0.05 (2000 Monte Carlo nights
    per p-value: resolution 1/2001)."""
    monkeypatch.setattr("isp_jax.apply.forecast.DRAWS", 2000)
    _, _, model, nxt = trained
    mean, sd, alpha, m = math.log(2.0), 0.4, 0.05, 400
    pop = _population(model, mean, sd)
    forecast = predictive(pop, problem_for(pop, nxt))
    rng = np.random.default_rng(31)
    fails = 0
    for _ in range(m):
        sigma = math.exp(mean + sd * rng.standard_normal())
        r = (forecast.a @ rng.standard_normal(forecast.a.shape[1])
             + sigma * rng.standard_normal(forecast.d.size))  # fmt: skip
        fails += check_night(forecast, r, alpha=alpha)["verdict"] == "recalibrate"
    assert abs(fails - m * alpha) < 4 * math.sqrt(m * alpha * (1 - alpha)), fails


# ---------------------------------------------------------------- apply on the real runs


def test_apply_on_the_real_runs_holds_in_sample_and_fails_the_other_night(tmp_path, trained,
                                                                          capsys):  # fmt: skip
    _, _, model, _ = trained
    path = model.save(tmp_path / "model.json")
    assert main(["apply", str(path), str(TRAIN), "--out", str(tmp_path / "same")]) == 0
    check = json.loads((tmp_path / "same" / "apply.json").read_text())["check"]
    assert check["verdict"] == "holds" and check["test"]["null"] == "Q/n ~ F(108, 100)"
    capsys.readouterr()
    out = tmp_path / "next"
    assert main(["apply", str(path), str(NEXT), "--alpha", "0.001", "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "observed RMS" in err and "predicted" in err and "p = " in err
    check = json.loads((out / "apply.json").read_text())["check"]
    assert check["verdict"] == "recalibrate" and check["alpha"] == 0.001
    assert check["observed_rms_arcsec"] > 10 * check["predicted_rms_arcsec"]
    assert "## Forecast check" in (out / "report.md").read_text()


def test_apply_and_predict_of_a_mod_file_say_its_correlations_are_missing(tmp_path, capsys):
    path = DATA / "auxtel_20220406_six_terms.mod"
    assert main(["apply", str(path), str(TRAIN), "--out", str(tmp_path / "a")]) == 0
    assert "no correlations" in capsys.readouterr().out
    assert "no correlations" in (tmp_path / "a" / "report.md").read_text()
    assert main(["predict", str(path), "--grid=0:90:45,20:60:20", "--out",
                 str(tmp_path / "p.csv")]) == 0  # fmt: skip
    assert "no correlations" in capsys.readouterr().out


def test_apply_without_noise_is_undetermined_and_a_bad_alpha_is_refused(tmp_path, trained,
                                                                         capsys):  # fmt: skip
    _, _, model, _ = trained
    path = model.save(tmp_path / "model.json")
    obj = json.loads(path.read_text())
    obj["noise"] = obj["sigma_arcsec"] = None
    path.write_text(json.dumps(obj))
    assert main(["apply", str(path), str(TRAIN), "--out", str(tmp_path / "u")]) == 0
    check = json.loads((tmp_path / "u" / "apply.json").read_text())["check"]
    assert check["verdict"] == "undetermined" and "carries no noise" in check["reason"]
    for bad in ("0", "1", "nan"):
        assert main(["apply", str(path), str(TRAIN), "--alpha", bad, "--out",
                     str(tmp_path / "b")]) == 2  # fmt: skip
    assert "--alpha" in capsys.readouterr().err
