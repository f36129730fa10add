"""Refreshing a model on a new night (``--from MODEL --refit IA,IE``, ``--prior-from-model``,
``--fix`` for pointing runs), on the real MMT and AuxTel runs."""

import json
from pathlib import Path

import numpy as np
import pytest

from isp_jax import fit
from isp_jax.apply import load_model
from isp_jax.cli import main
from isp_jax.io import read_tpoint
from isp_jax.pointing import tpoint_problem
from isp_jax.pointing.refresh import refresh_from_model, refresh_problem
from isp_jax.selection.selection import design

DATA = Path(__file__).parent / "data"
MMT_2021 = DATA / "mmt_k_and_e_20210821.dat"
MMT_2023 = DATA / "mmt_raw_20230702.dat"
#: pytelpoint's published eight-term model of the 2021-08-21 run (tests/data/README.md)
MODEL_2021 = {"IA": 1209.2612, "IE": -2.9933, "NPAE": -3.4724, "CA": -5.9455, "AN": 2.4950,
              "AW": -10.3347, "TF": 21.4118, "TX": -2.7165}  # fmt: skip


@pytest.fixture(scope="module")
def night():
    from isp_jax.data import load_input

    return load_input(MMT_2023, None, setup="altaz")


def test_held_refresh_refits_ia_ie_and_keeps_every_other_term(night):
    result = fit(refresh_problem(night, MODEL_2021, "IA,IE"))
    assert result.converged and result.names == ("IA", "IE")
    assert result.problem.fixed == {k: v for k, v in MODEL_2021.items() if k not in ("IA", "IE")}
    # independent: least squares of IA, IE on the offsets less the held terms' corrections
    held = [n for n in MODEL_2021 if n not in ("IA", "IE")]
    x_held, target = design(night, held)
    x_free, _ = design(night, ["IA", "IE"])
    want = np.linalg.lstsq(x_free, target - x_held @ [MODEL_2021[n] for n in held], rcond=None)[0]
    np.testing.assert_allclose(result.value, want, atol=1e-6)


def test_a_refresh_records_the_harmonics_it_carries(night):
    from isp_jax.report.pointing import refresh_markdown
    from isp_jax.workflows.fit_json import refresh_block

    carried = MODEL_2021 | {"HASA2": 3.0, "HECE3": -4.0, "HSCA2SE": 0.0}
    result = fit(refresh_problem(night, carried, "IA,IE"))
    block = refresh_block(result)
    assert block["carried_harmonics"]["n"] == 3
    np.testing.assert_allclose(block["carried_harmonics"]["rms_arcsec"], np.sqrt(25 / 3))
    assert "Carried: 3 harmonics of a sky model" in "\n".join(refresh_markdown(block))
    plain = refresh_block(fit(refresh_problem(night, MODEL_2021, "IA,IE")))
    assert plain["carried_harmonics"] is None
    assert "Carried:" not in "\n".join(refresh_markdown(plain))


def test_prior_refresh_is_the_gaussian_posterior_mode(night):
    """MAP of flat IA, IE and a N(mu, C) prior on the others, against the closed form
    (X^T X / s^2 + P)^-1 (X^T y / s^2 + P mu), P = C^-1 on the constrained terms."""
    names = list(MODEL_2021)
    sig = np.array([0.9, 0.3, 1.5, 1.8, 0.12, 0.12, 0.9, 0.3])  # arcsec, the model's size
    cov = np.diag(sig**2)
    problem = refresh_problem(night, MODEL_2021, "IA,IE", covariance=cov,
                              covariance_names=names, prior=True)  # fmt: skip
    result = fit(problem)
    assert result.converged and result.names == tuple(names)
    s = problem.info.refresh["star_sigma_arcsec"]
    x, y = design(night, names)
    precision = np.diag(np.r_[0.0, 0.0, 1.0 / sig[2:] ** 2])
    mu = np.array([MODEL_2021[n] for n in names])
    want = np.linalg.solve(x.T @ x / s**2 + precision, x.T @ y / s**2 + precision @ mu)
    np.testing.assert_allclose(result.value, want, atol=1e-5)
    # s is the held fit's per-coordinate scatter on the same stars
    held = fit(refresh_problem(night, MODEL_2021, "IA,IE"))
    r = np.asarray(held.problem.residuals(held.value))
    np.testing.assert_allclose(s, np.sqrt(np.sum(r**2) / (2 * night.n_used - 2)), rtol=1e-9)


def test_prior_refresh_spans_held_and_free(night):
    """A very tight prior gives the held refresh, a very wide one the free fit of all terms."""
    names = list(MODEL_2021)
    free = fit(tpoint_problem(night, ",".join(names)))
    held = fit(refresh_problem(night, MODEL_2021, "IA,IE"))
    for scale, want in ((1e-6, np.r_[held.value, list(MODEL_2021.values())[2:]]),
                        (1e6, np.asarray(free.value))):  # fmt: skip
        cov = np.eye(8) * scale**2
        result = fit(refresh_problem(night, MODEL_2021, "IA,IE", covariance=cov,
                                     covariance_names=names, prior=True))  # fmt: skip
        np.testing.assert_allclose(result.value, want, atol=2e-3)


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_refresh_from_a_saved_model_json_and_mod_on_the_next_night(tmp_path, night):
    fitted = tmp_path / "fit2021"
    assert main(["fit", str(MMT_2021), "--out", str(fitted)]) == 0
    for name in ("model.json", "model.mod"):
        out = tmp_path / name
        # two years on, IA and IE refreshed do not bring the 2021 model back to its noise
        # (4.7 arcsec against 0.68 on the 86 stars): not trusted, the check's numbers said
        assert main(["fit", str(MMT_2023), "--from", str(fitted / name), "--refit", "IA,IE",
                     "--refit-prior", "none", "--out", str(out)]) == 3  # fmt: skip
        result = json.loads((out / "fit.json").read_text())
        assert "at the model's noise" in " ".join(result["verdict"]["reasons"])
        assert result["refresh"]["prior"] is False
        assert result["refresh"]["coverage"]["warning"] is None
        assert list(result["parameters"])[:2] == ["IA", "IE"]
        saved = json.loads((fitted / "fit.json").read_text())["parameters"]
        for term in ("NPAE", "CA", "AN", "AW", "TF", "TX"):
            # held at the model's value (the .mod file rounds to 4 decimals)
            assert abs(result["parameters"][term]["value"] - saved[term]["value"]) < 1e-4
    out = tmp_path / "prior"
    assert (
        main(["fit", str(MMT_2023), "--from", str(fitted / "model.json"), "--out", str(out)]) == 3
    )  # fmt: skip  (the prior refresh: the default)
    result = json.loads((out / "fit.json").read_text())
    assert len(result["parameters"]) == 8 and result["refresh"]["prior"] is True


def test_refresh_an_auxtel_model_with_tx10_on_a_later_run():
    model = load_model(DATA / "auxtel_20200125_manual_same_coeff_as_before.mod")
    run = read_tpoint(DATA / "auxtel_20200314.dat")
    result = fit(refresh_from_model(run, model, "IA,IE", fixed={"NPAE": -36.0}))
    assert result.converged and result.problem.fixed["NPAE"] == -36.0
    assert result.problem.fixed["TX10"] == pytest.approx(-13.7374)


def test_fix_works_for_pointing_runs_and_bad_combinations_exit_2(tmp_path):
    out = tmp_path / "fix"
    assert main(["fit", str(MMT_2021), "--terms", "IA,IE,CA,AN,AW,TF,TX", "--fix",
                 "NPAE=-3.4724", "--out", str(out)]) == 0  # fmt: skip
    result = json.loads((out / "fit.json").read_text())
    npae = result["parameters"]["NPAE"]
    assert npae["free"] is False and npae["value"] == -3.4724
    assert sum(p["free"] for p in result["parameters"].values()) == 7
    assert main(["fit", str(MMT_2021), "--fix", "NPAE=-3.4724", "--out",
                 str(tmp_path / "fix_default")]) == 0  # fmt: skip
    for argv in (["--terms", "IA,IE", "--model", "kinematic"], ["--refit", "IA"],
                 ["--prior-from-model"]):  # fmt: skip
        assert main(["fit", str(MMT_2021), *argv, "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()


# ---------------------------------------------------------------- a refresh you can trust

AUXTEL = DATA / "auxtel_20220406.dat"


@pytest.fixture(scope="module")
def carried():
    """The default TPOINT model of one AuxTel night (it carries its noise and covariance)."""
    from isp_jax import build_problem
    from isp_jax.apply.model import CalibrationModel

    run = read_tpoint(AUXTEL)
    return run, CalibrationModel.from_fit(fit(build_problem(run, model="tpoint")))


def _only(run, keep):
    import dataclasses

    masked = np.ones(run.n_obs, bool)
    masked[list(keep)] = False
    return dataclasses.replace(run, masked=masked)


@pytest.mark.slow
def test_the_refresh_scatter_is_checked_against_the_models_noise(carried):
    """Eleven stars of the model's own night: consistent, with the F test's numbers (checked
    against scipy); the same stars of a night two years earlier: not trusted."""
    from scipy import stats

    from isp_jax.fitting.verdict import refresh_check

    run, model = carried
    spread = range(0, run.n_obs, 5)
    result = fit(refresh_from_model(_only(run, spread), model, "IA,IE", prior=False))
    reasons, notes = refresh_check(result)
    assert reasons == [] and result.verdict.trusted
    used = np.asarray(result.problem.mask) > 0
    r = np.asarray(result.residuals)[used]
    dof, s, nu = r.size - 2, model.noise["sigma_arcsec"], model.noise["dof"]
    p = stats.f.sf(np.sum(r**2) / s**2 / dof, dof, nu)
    assert f"F({dof}, {nu}), p = {p:.2g}" in notes[-1] and "consistent" in notes[-1]
    other = read_tpoint(DATA / "auxtel_20200314.dat")
    bad = fit(refresh_from_model(_only(other, range(0, other.n_obs, 4)), model, "IA,IE",
                                 prior=False))  # fmt: skip
    assert not bad.verdict.trusted
    assert any("does not fit its stars at the model's noise" in x for x in bad.verdict.reasons)


def test_the_refresh_check_false_alarm_rate_by_simulation(carried):
    """2000 refreshes of IA, IE on 11 stars whose residuals are the model's noise (numpy
    least squares in the test, the model's noise estimated with its dof): 'not trusted' at
    a rate within 4 binomial standard deviations of REFRESH_ALPHA."""
    from types import SimpleNamespace

    from isp_jax.fitting.verdict import REFRESH_ALPHA, refresh_check

    run, model = carried
    problem = refresh_from_model(_only(run, range(0, run.n_obs, 5)), model, "IA,IE", prior=False)
    used = np.asarray(problem.mask) > 0
    base = np.asarray(problem.residuals(np.zeros(2)))
    x = np.stack([base - np.asarray(problem.residuals(np.eye(2)[j])) for j in range(2)], 1)[used]
    rng = np.random.default_rng(11)
    sigma, nu, m = 2.0, model.noise["dof"], 2000
    fails = 0
    for _ in range(m):
        y = sigma * rng.standard_normal(x.shape[0])
        r = np.zeros(base.size)
        r[used] = y - x @ np.linalg.lstsq(x, y, rcond=None)[0]
        noise = {"sigma_arcsec": sigma * np.sqrt(rng.chisquare(nu) / nu), "dof": nu,
                 "statistic": "sky_rms"}  # fmt: skip
        noisy = problem.with_info(refresh={**problem.info.refresh, "model_noise": noise})
        result = SimpleNamespace(problem=noisy,
                                 residuals=r, converged=True)  # fmt: skip
        fails += bool(refresh_check(result)[0])
    sd = np.sqrt(m * REFRESH_ALPHA * (1 - REFRESH_ALPHA))
    assert abs(fails - m * REFRESH_ALPHA) < 4 * sd, fails


def test_one_star_is_exactly_determined_and_fewer_residuals_than_terms_are_refused(carried):
    from isp_jax.errors import InputError

    run, model = carried
    one = _only(run, [10])
    result = fit(refresh_from_model(one, model, "IA,IE", prior=False))
    text = " ".join(result.verdict.reasons)
    assert not result.verdict.trusted and "exactly determined" in text
    assert "not identifiable" not in text
    with pytest.raises(InputError, match="-1 degrees of freedom"):
        refresh_from_model(one, model, "IA,IE,CA", prior=False)


def test_shrinkage_is_the_default_when_the_model_has_a_covariance(carried, tmp_path):
    run, model = carried
    some = _only(run, range(0, run.n_obs, 5))
    assert refresh_from_model(some, model, "IA,IE", prior=None).info.refresh["prior"]
    bare = load_model(DATA / "auxtel_20220406_six_terms.mod")
    held = refresh_from_model(some, bare.__class__(**{**bare.__dict__, "covariance": None}),
                              "IA,IE", prior=None)  # fmt: skip
    assert held.info.refresh["prior"] is False
    # the default prior refresh scales the carried covariance by the night's drift (its
    # posterior); the model refresh weighs its stars by the model's noise
    default = refresh_from_model(some, model, "IA,IE", prior=None).info.refresh
    assert default["prior_scale"]["method"] == "integrated"
    assert default["star_sigma_arcsec"] == default["prior_scale"]["s"]
    problem = refresh_from_model(some, model, "IA,IE", prior=True)
    assert problem.info.refresh["star_sigma_arcsec"] == model.noise["sigma_arcsec"]
    assert problem.info.refresh["prior_scale"]["method"] == "model"
    # every term refitted: nothing for a prior to constrain, the plain refit (it crashed)
    every = refresh_from_model(some, model, ",".join(model.names), prior=True)
    assert every.info.refresh["prior"] is False and every.names == model.names


def test_the_sky_coverage_of_the_refresh_stars():
    """Two stars at azimuths 0 and 90 deg, elevations 0 and 30 deg: a box of pi/2 x
    (sin 30 - sin 0) sr = 1/8 of the sky above the horizon, warned; across the sky not."""
    import dataclasses

    from isp_jax.pointing.refresh import COVERAGE_WARN, sky_coverage

    run = read_tpoint(AUXTEL)
    two = dataclasses.replace(run, obs_az=np.deg2rad([350.0, 80.0] + [0.0] * (run.n_obs - 2)),
                              obs_el=np.deg2rad([0.0, 30.0] + [0.0] * (run.n_obs - 2)),
                              masked=np.r_[False, False, np.ones(run.n_obs - 2, bool)])  # fmt: skip
    cover = sky_coverage(two)
    np.testing.assert_allclose(cover["sky_fraction"], 0.125, rtol=1e-12)
    assert cover["first_from_deg"] == pytest.approx(350.0) and cover["first_width_deg"] == 90.0
    assert "azimuth 350 to 80 deg" in cover["warning"]
    whole = sky_coverage(run)
    assert whole["sky_fraction"] > COVERAGE_WARN and whole["warning"] is None
