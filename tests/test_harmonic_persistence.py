"""A carried sky model's harmonics refitted by one scale rho (``fit --from --refit-harmonics
scale``): against numpy's posterior written here (rho's SE the night's scatter's, the
standard terms moved with the harmonics), undetermined rho -> the prior, rho = 0 -> the
standard terms without the harmonics, and simulated nights whose harmonics are halved."""

from pathlib import Path

import numpy as np
import pytest

from isp_jax import fit
from isp_jax.io.tpoint_file import PointingRun
from isp_jax.models.tpoint.terms import corrections
from isp_jax.pointing.refresh import refresh_problem
from isp_jax.selection.persistence import (
    NEUTRAL_PRIOR,
    PRIOR_MEAN,
    PRIOR_WIDTH,
    harmonic_persistence,
)
from isp_jax.units import ARCSEC

STANDARD = {"IA": 30.0, "IE": -20.0, "CA": 8.0, "AN": 5.0, "AW": -4.0, "NPAE": 3.0}
HARMONICS = {"HASA2": 6.0, "HECE2": -5.0, "HESA2": 4.0}


def night(rng, n, terms, noise=1.0):
    """``n`` stars whose offsets are ``terms`` (arcsec) and Gaussian noise per coordinate."""
    az = rng.uniform(0, 2 * np.pi, n)
    el = rng.uniform(np.radians(20), np.radians(80), n)
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), az, el)
    d_x = np.asarray(d_x) + rng.normal(0, noise, n) / np.cos(el)
    d_y = np.asarray(d_y) + rng.normal(0, noise, n)
    return PointingRun(az, el, az - d_x * ARCSEC, el - d_y * ARCSEC, np.zeros(n, bool))


def on_sky(run, terms):
    """The correction of ``terms`` at the stars, on the sky: azimuths then elevations."""
    d_x, d_y = corrections(np.array(list(terms.values())), list(terms), run.obs_az, run.obs_el)
    return np.concatenate([np.asarray(d_x) * np.cos(run.obs_el), np.asarray(d_y)])


def offsets(run):
    d_x = (run.obs_az - run.raw_az) / ARCSEC
    return np.concatenate([d_x * np.cos(run.obs_el), (run.obs_el - run.raw_el) / ARCSEC])


def numpy_posterior(run, model, constrained=(), covariance=None, sigma=None, without=None,
                    prior_rho=NEUTRAL_PRIOR):  # fmt: skip
    """rho by the normal equations: IA, IE free, ``constrained`` under ``covariance``
    (with the stars' weight ``sigma``, default 1), the harmonics' field plus the standard
    terms' shift from ``without`` one column with rho ~ N(prior_rho), the rest held; the
    stars' noise and the covariance both scaled by the night's scatter about the fit with
    rho free (rss over n - trace H)."""
    free = ["IA", "IE", *constrained]
    columns = np.stack([on_sky(run, {n: 1.0}) for n in free], axis=1)
    harm = {n: v for n, v in model.items() if n.startswith("H")}
    field = on_sky(run, harm)
    shift = {n: model[n] - v for n, v in (without or {}).items() if n not in ("IA", "IE")}
    column = field + (on_sky(run, shift) if shift else 0.0)
    held = {n: v for n, v in model.items() if n not in harm and n not in ("IA", "IE")}
    y = offsets(run) - on_sky(run, held) - field  # constrained: the delta from the model
    sigma = 1.0 if sigma is None else sigma
    a = np.concatenate([columns, column[:, None]], axis=1) / sigma
    y = y / sigma
    prior = np.zeros((a.shape[1],) * 2)
    if constrained:
        prior[2:-1, 2:-1] = np.linalg.inv(covariance)
    data = np.linalg.inv(a.T @ a + prior)
    theta_data = data @ a.T @ y
    hat = np.trace(a @ data @ a.T)
    night = np.sum((y - a @ theta_data) ** 2) / (y.size - hat)
    mean, width = prior_rho
    prior[-1, -1] = night / width**2
    post = np.linalg.inv(a.T @ a + prior)
    theta = post @ (a.T @ y + prior[:, -1] * (mean - 1))
    return (1 + theta[-1], np.sqrt(night * post[-1, -1]), 1 + theta_data[-1],
            np.sqrt(night * data[-1, -1]), theta[:2])  # fmt: skip


@pytest.mark.parametrize("prior", [False, True])
def test_rho_is_numpys_posterior_of_the_harmonics_scale(prior):
    rng = np.random.default_rng(3)
    model = STANDARD | HARMONICS
    run = night(rng, 40, STANDARD | {n: 0.5 * v for n, v in HARMONICS.items()} | {"IA": 35.0})
    options, want = {}, {}
    if prior:
        constrained, cov = ["CA", "AN"], np.array([[4.0, 0.5], [0.5, 2.0]])
        options = {"constrained": constrained, "covariance": cov, "sigma_arcsec": 1.3}
        want = {"constrained": constrained, "covariance": cov, "sigma": 1.3}
    found = harmonic_persistence(run, model, ["IA", "IE"], **options)
    rho, se, rho_data, se_data, _ = numpy_posterior(run, model, **want)
    np.testing.assert_allclose([found["rho"], found["rho_se"]], [rho, se], rtol=1e-8)
    np.testing.assert_allclose([found["rho_data"], found["rho_data_se"]], [rho_data, se_data],
                               rtol=1e-8)  # fmt: skip
    assert found["harmonics"] == list(HARMONICS)
    assert (found["prior_mean"], found["prior_width"]) == NEUTRAL_PRIOR


def test_a_sky_models_standard_terms_move_with_rho_under_the_persistence_prior():
    # the model records its standard terms without the harmonics: their shift joins the
    # harmonics' column, rho gets the persistence prior, and the refresh holds every
    # standard term at its value plus (rho - 1) times its shift
    rng = np.random.default_rng(7)
    model = STANDARD | HARMONICS
    without = {"CA": 5.0, "AN": 6.5, "AW": -4.0, "NPAE": 1.0, "IA": 20.0}
    run = night(rng, 40, STANDARD | {"CA": 6.0, "NPAE": 2.0} | {n: 0.3 * v for n, v in
                                                             HARMONICS.items()})  # fmt: skip
    found = harmonic_persistence(run, model, ["IA", "IE"], without=without)
    prior = (PRIOR_MEAN, PRIOR_WIDTH)
    rho, se, rho_data, se_data, _ = numpy_posterior(run, model, without=without, prior_rho=prior)
    got = [found[k] for k in ("rho", "rho_se", "rho_data", "rho_data_se")]
    np.testing.assert_allclose(got, [rho, se, rho_data, se_data], rtol=1e-8)
    assert (found["prior_mean"], found["prior_width"]) == (PRIOR_MEAN, PRIOR_WIDTH)
    assert found["standard_shift_arcsec"] == {"CA": 3.0, "AN": -1.5, "AW": 0.0, "NPAE": 2.0}
    problem = refresh_problem(run, model, "IA,IE", persist=harmonic_persistence,
                              without_harmonics=without)  # fmt: skip
    for name, value in HARMONICS.items():
        np.testing.assert_allclose(problem.fixed[name], rho * value, rtol=1e-8)
    for name, shift in found["standard_shift_arcsec"].items():
        np.testing.assert_allclose(problem.fixed[name], model[name] + (rho - 1) * shift,
                                   rtol=1e-8)  # fmt: skip
    assert problem.fixed["AW"] == model["AW"]  # a zero shift: where it was


def test_at_rho_zero_the_carried_model_is_the_standard_terms_without_the_harmonics():
    rng = np.random.default_rng(9)
    model = STANDARD | HARMONICS
    without = {"CA": 5.0, "AN": 6.5, "AW": -4.0, "NPAE": 1.0}
    run = night(rng, 30, STANDARD)

    def gone(*args, **kwargs):  # rho's prior at 0 with no width: the harmonics gone
        return harmonic_persistence(*args, **kwargs, mean=0.0, width=1e-9)

    # the prior refresh: the constrained terms' prior mean is their values without harmonics
    names = ["CA", "AN", "AW", "NPAE"]
    problem = refresh_problem(run, model, "IA,IE", persist=gone, without_harmonics=without,
                              prior=True, covariance=np.diag([4.0, 2.0, 3.0, 1.0]),
                              covariance_names=names)  # fmt: skip
    assert abs(problem.info.refresh["carried_harmonics"]["persistence"]["rho"]) < 1e-6
    assert all(abs(problem.fixed[n]) < 1e-5 for n in HARMONICS)
    np.testing.assert_allclose(problem.data["prior_mean"], [without[n] for n in names],
                               atol=1e-5)  # fmt: skip


def _halved_refresh(seed):
    rng = np.random.default_rng(seed)
    model = STANDARD | HARMONICS
    run = night(rng, 40, STANDARD | {n: 0.5 * v for n, v in HARMONICS.items()})
    return run, model, refresh_problem(run, model, "IA,IE", persist=harmonic_persistence)


def test_the_refresh_holds_the_harmonics_scaled_and_says_so():
    from isp_jax.report.pointing import refresh_markdown

    run, model, problem = _halved_refresh(4)
    rho, se, _, _, _ = numpy_posterior(run, model)
    for name, value in HARMONICS.items():
        np.testing.assert_allclose(problem.fixed[name], rho * value, rtol=1e-8)
    assert problem.fixed["CA"] == STANDARD["CA"]
    block = problem.info.refresh | {"reasons": [], "notes": []}
    scaled = block["carried_harmonics"]["persistence"]
    np.testing.assert_allclose([scaled["rho"], scaled["rho_se"]], [rho, se], rtol=1e-8)
    assert f"scale rho = {rho:.2f} ± {se:.2f}" in "\n".join(refresh_markdown(block))


@pytest.mark.slow
def test_the_refreshed_ia_ie_are_the_joint_fits_with_rho():
    from isp_jax.workflows.fit_json import refresh_block

    run, model, problem = _halved_refresh(4)
    result = fit(problem)
    *_, ia_ie = numpy_posterior(run, model)
    np.testing.assert_allclose(result.value, ia_ie, atol=1e-6)  # the joint posterior mode
    assert refresh_block(result)["carried_harmonics"]["persistence"]["rho"] < 0.8


def test_an_undetermined_rho_returns_the_carried_model():
    rng = np.random.default_rng(5)
    tiny = {n: 1e-4 * v for n, v in HARMONICS.items()}  # a field far below the noise
    run = night(rng, 30, STANDARD)
    found = harmonic_persistence(run, STANDARD | tiny, ["IA", "IE"])
    assert found["rho_data_se"] > 100  # the stars alone cannot tell
    # the Gaussian product of the stars' rho and the prior: the prior's, nearly exactly
    mean, width = NEUTRAL_PRIOR
    w_data, w_prior = found["rho_data_se"] ** -2, width**-2
    want = mean + (found["rho_data"] - mean) * w_data / (w_data + w_prior)
    np.testing.assert_allclose(found["rho"], want, rtol=1e-8)
    assert abs(found["rho"] - mean) < 0.01 and abs(found["rho_se"] - width) < 1e-3
    one = PointingRun(run.obs_az, run.obs_el, run.raw_az, run.raw_el, np.arange(30) > 0)
    problem = refresh_problem(one, STANDARD | HARMONICS, "IA,IE", persist=harmonic_persistence)
    scaled = problem.info.refresh["carried_harmonics"]["persistence"]
    assert scaled["rho"] == 1.0 and scaled["rho_data"] is None  # one star: rho is the prior's
    assert all(problem.fixed[n] == v for n, v in HARMONICS.items())


def test_halved_harmonics_give_rho_one_half_within_its_standard_error():
    """120 simulated nights whose harmonics are half the carried model's: rho's +-1 SE
    interval covers 0.5 at 68.3 % within 4 binomial SDs (the prior's pull toward 1 is a
    few per cent of an SE here)."""
    rng = np.random.default_rng(6)
    model = STANDARD | HARMONICS
    half = STANDARD | {n: 0.5 * v for n, v in HARMONICS.items()}
    draws = 120
    found = [harmonic_persistence(night(rng, 40, half), model, ["IA", "IE"])
             for _ in range(draws)]  # fmt: skip
    rho = np.array([f["rho"] for f in found])
    se = np.array([f["rho_se"] for f in found])
    covered = np.mean(np.abs(rho - 0.5) < se)
    assert abs(covered - 0.683) < 4 * np.sqrt(0.683 * 0.317 / draws)
    assert abs(np.mean(rho) - 0.5) < 4 * np.std(rho) / np.sqrt(draws)
    assert np.all(se < 0.15)  # determined: the prior hardly matters


def test_refit_harmonics_needs_from_and_a_known_choice(capsys):
    from helpers import refused_in_one_line, run_cli

    data = Path(__file__).parent / "data" / "auxtel_20220406.dat"
    code, err, _ = run_cli(["fit", data, "--refit-harmonics", "hold", "--out", "/nonexistent/x"],
                           capsys)  # fmt: skip
    refused_in_one_line(code, err, "--refit-harmonics", "--from")


def test_the_refresh_check_counts_rho_as_a_refitted_degree():
    """rho fitted on the night's stars uses one of their degrees of freedom: the refresh
    scatter check's chi2 test has dof = residuals - (IA, IE, rho) (scipy's F test here)."""
    from types import SimpleNamespace

    from scipy import stats

    from isp_jax.fitting.verdict import refresh_check

    _, _, problem = _halved_refresh(5)
    block = dict(problem.info.refresh)
    assert block["carried_harmonics"]["persistence"]["rho_data"] is not None
    block["model_noise"] = {"sigma_arcsec": 1.0, "dof": 30, "statistic": "sky RMS"}
    stars = (np.asarray(problem.channels) != "prior") & (np.asarray(problem.mask) > 0)
    n = int(stars.sum())
    r = np.where(stars, np.random.default_rng(0).normal(0.0, 1.0, stars.size), 0.0)
    result = SimpleNamespace(
        problem=SimpleNamespace(info=SimpleNamespace(refresh=block), channels=problem.channels,
                                mask=problem.mask),  # fmt: skip
        residuals=r, converged=True)  # fmt: skip
    _, notes = refresh_check(result)
    dof = n - 3
    p = stats.f.sf(np.sum(r[stars] ** 2) / dof, dof, 30)
    assert f"on {dof} dof, F({dof}, 30), p = {p:.2g}" in notes[-1]


def test_a_sky_models_plan_records_its_standard_terms_without_the_harmonics():
    # least squares of the standard terms on the stars the sky model kept (numpy here);
    # model.json's statistics carry them, checked at the edge like every field
    from isp_jax.apply.model_schema import check_model_json
    from isp_jax.errors import InputError
    from isp_jax.io import read_tpoint
    from isp_jax.runtime.blas_threads import single_blas_thread
    from isp_jax.selection import choice
    from isp_jax.selection.model_plan import method_plan

    run = read_tpoint(Path(__file__).parent / "data" / "auxtel_20200125.dat")
    with single_blas_thread():
        plan = method_plan(run, "smooth", score=False)
    record = plan.meta["smooth"]["standard_terms_without_harmonics"]
    data = choice.run_data(run)
    kept = np.flatnonzero(~np.asarray(plan.run.masked, bool)[~np.asarray(run.masked, bool)])
    x = data.matrix(data.standard, kept)
    want = np.linalg.lstsq(x, data.y[data.rows(kept)], rcond=None)[0]
    assert list(record) == list(data.standard)
    np.testing.assert_allclose(list(record.values()), want, rtol=1e-9, atol=1e-9)
    bad = {"terms": {}, "free": [], "statistics": {"standard_terms_without_harmonics": {"CA": "x"}}}
    with pytest.raises(InputError, match="standard_terms_without_harmonics.CA"):
        check_model_json(bad)


def test_rhos_standard_error_is_the_nights_when_the_night_scatters_more_than_the_model():
    """120 simulated nights whose scatter is 3 times the noise the stars are weighted by
    (the model's, as the default refresh weighs them), harmonics at 0.3 of the model's:
    the stars-alone rho's +-1 SE interval covers 0.3 at 68.3 % within 4 binomial SDs (with
    the model's noise as its scale it would cover about 26 %)."""
    rng = np.random.default_rng(12)
    model = STANDARD | HARMONICS
    truth = STANDARD | {n: 0.3 * v for n, v in HARMONICS.items()}
    draws, covered = 120, 0
    for _ in range(draws):
        run = night(rng, 40, truth, noise=3.0)
        found = harmonic_persistence(run, model, ["IA", "IE"], sigma_arcsec=1.0)
        covered += abs(found["rho_data"] - 0.3) < found["rho_data_se"]
        assert 2.4 < found["sigma_arcsec"] < 3.6  # the night's scatter, not the model's 1"
    p = 0.683
    assert abs(covered / draws - p) < 4 * np.sqrt(p * (1 - p) / draws), covered


@pytest.mark.parametrize("prior", [False, "integrated"])
def test_a_refreshed_sky_model_records_its_terms_without_the_harmonics_for_the_next_carry(prior):
    # the refreshed model.json's statistics: its terms less rho times the carried shift (the
    # part of them that came with the harmonics), so a second carry scales between the same
    # two models and keeps rho's informative prior
    from isp_jax.apply.model import CalibrationModel
    from isp_jax.pointing.refresh import WITHOUT_HARMONICS, refresh_from_model

    rng = np.random.default_rng(21)
    model = STANDARD | HARMONICS
    without = {"CA": 5.0, "AN": 6.5, "AW": -4.0, "NPAE": 1.0}
    run = night(rng, 30, STANDARD | {n: 0.4 * v for n, v in HARMONICS.items()})
    names = ["CA", "AN", "AW", "NPAE"]
    extra = {} if not prior else {"covariance": np.diag([4.0, 2.0, 3.0, 1.0]),
                                  "covariance_names": names}  # fmt: skip
    problem = refresh_problem(run, model, "IA,IE", persist=harmonic_persistence,
                              without_harmonics=without, prior=prior, **extra)  # fmt: skip
    result = fit(problem)
    rho = problem.info.refresh["carried_harmonics"]["persistence"]["rho"]
    values = dict(zip(result.names, np.asarray(result.value), strict=True)) | problem.fixed
    saved = CalibrationModel.from_fit(result)
    recorded = saved.statistics[WITHOUT_HARMONICS]
    assert sorted(recorded) == sorted(without)
    for name, value in without.items():
        want = values[name] - rho * (model[name] - value)
        np.testing.assert_allclose(recorded[name], want, rtol=1e-9, atol=1e-9)
    # carried again: the harmonics' scale gets the persistence prior, not N(1, 1)
    again = refresh_from_model(night(rng, 30, STANDARD), saved, "IA,IE", prior=False,
                               persist=harmonic_persistence)  # fmt: skip
    scaled = again.info.refresh["carried_harmonics"]["persistence"]
    assert (scaled["prior_mean"], scaled["prior_width"]) == (PRIOR_MEAN, PRIOR_WIDTH)
