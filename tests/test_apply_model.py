"""CalibrationModel from a fit and from a posterior: model.json, draws bands, short reprs."""

import numpy as np
import pytest

from isp_jax import build_problem, fit, sample, simulate_grid
from isp_jax.apply.model import CalibrationModel, load_model
from isp_jax.data import parse_grid_spec
from isp_jax.errors import InputError

TRUTH = {"ac_zero_az": -40.0, "platform_el_tilt_y": 150.0, "platform_az_tilt_y": -90.0}


@pytest.fixture(scope="module")
def fitted():
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=2.0, seed=3,
                         poses=parse_grid_spec("-20:20:10,-20:10:10"))  # fmt: skip
    result = fit(build_problem(grid, free=tuple(TRUTH)))
    return result


def test_fit_result_repr_is_short_and_summary_lists_the_terms(fitted):
    assert len(repr(fitted)) < 120 and repr(fitted).startswith("FitResult(kinematic")
    text = fitted.summary()
    assert all(name in text for name in TRUTH)
    assert "<table>" in fitted._repr_html_()


def test_posterior_model_json_keeps_thinned_draws_and_gives_draw_bands(fitted, tmp_path):
    post = sample(fitted.problem, start=fitted, walkers=16, steps=600, burn=200, seed=1)
    assert len(repr(post)) < 120 and "<table>" in post._repr_html_()
    model = CalibrationModel.from_posterior(post, max_draws=300)
    assert model.draws.shape == (300, 3)
    # the sampled noise, its median per channel, with the data's degrees of freedom
    noise = model.noise
    assert noise["dof"] == fitted.problem.n_used - 3 and noise["statistic"] == "residual_rms"
    sigma = np.asarray(post.samples)[:, 3:]
    per = noise.get("channels") or dict.fromkeys(("az", "el"), noise["sigma_arcsec"])
    np.testing.assert_allclose(sorted(per.values()), sorted(np.median(sigma, axis=0)),
                               rtol=1e-12)  # fmt: skip
    path = model.save(tmp_path / "model.json")
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.draws, model.draws)
    poses = {"turntable_az": np.deg2rad([-15.0, 5.0, 25.0]),
             "turntable_el": np.deg2rad([-5.0, 15.0, -25.0])}  # fmt: skip
    draws = loaded.predict(poses, uncertainty=True)
    assert draws.method == "draws"
    linear = loaded.predict(poses, uncertainty=True, method="linear")
    # a near-linear model: the draws' percentiles agree with the propagated covariance
    for ch in ("az", "el"):
        width_d = draws.bands[ch]["hi95"] - draws.bands[ch]["lo95"]
        width_l = linear.bands[ch]["hi95"] - linear.bands[ch]["lo95"]
        np.testing.assert_allclose(width_d, width_l, rtol=0.25)


def test_draws_method_without_draws_is_an_input_error(fitted):
    model = CalibrationModel.from_fit(fitted)
    with pytest.raises(InputError, match="draws"):
        model.predict({"turntable_az": 0.0, "turntable_el": 0.0}, uncertainty=True,
                      method="draws")  # fmt: skip


def test_residual_table_from_the_fits_residuals_equals_the_evaluated_one():
    from isp_jax.apply.residuals import residual_table

    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=2.0, seed=4,
                         poses=parse_grid_spec("-20:20:6,-20:10:5"))  # fmt: skip
    result = fit(build_problem(grid, free=tuple(TRUTH)))
    evaluated = residual_table(result.problem, result.value, grid)
    given = residual_table(result.problem, result.value, grid, residuals=result.residuals)
    assert evaluated.keys() == given.keys() and "residual_az_arcsec" in given
    for name in evaluated:
        np.testing.assert_allclose(given[name], evaluated[name], rtol=1e-12, atol=1e-9)
