"""fit(): optimistix least squares against scipy, uncertainty, verdicts, robust losses."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize as so

from isp_jax.build import ARCSEC, build_problem
from isp_jax.data import Grid, paper_poses
from isp_jax.errors import InputError
from isp_jax.fit import FitResult, fit
from isp_jax.models.paper_model import predict_az
from isp_jax.problem import Problem

X = np.linspace(-1.0, 1.0, 63)
TRUTH = np.array([3.0, 20.0, 5.0, -7.0])


def _model(theta, x):
    # nonlinear in theta[2]; all four terms seen from any start with theta[1] != 0
    return theta[0] + theta[1] * jnp.sin(2.0 * x + 0.1 * theta[2]) + theta[3] * x**2


def _residual_fn(theta, data):
    return data["y"] - _model(theta, data["x"])


def generic_problem(rng, *, outlier=None, sigma=0.5):
    y = np.asarray(_model(TRUTH, X)) + rng.normal(0.0, 0.5, X.shape)
    if outlier is not None:
        y[outlier] += 40.0
    data = {"x": X, "y": y, "sigma": np.full(63, sigma), "mask": np.ones(63)}
    return Problem(
        names=("a", "b", "c", "d"), units=("arcsec",) * 4, residual_fn=_residual_fn,
        data=data, channels=np.array(["az"] * 63), theta0=jnp.array([1.0, 10.0, 0.0, 0.0]),
        model="generic", fixed={"e": 2.0},
    )  # fmt: skip


def scipy_fit(problem, **kwargs):
    """scipy's least_squares on the same whitened residuals, with the exact (autodiff) Jacobian."""

    white_fn = jax.jit(problem.whitened)
    jac_fn = jax.jit(jax.jacfwd(problem.whitened))

    def white(theta):
        return np.asarray(white_fn(jnp.asarray(theta)))

    def jac(theta):
        return np.asarray(jac_fn(jnp.asarray(theta)))

    tight = {"xtol": 1e-15, "ftol": 1e-15, "gtol": 1e-15, "jac": jac}
    return so.least_squares(white, np.asarray(problem.theta0), **(tight | kwargs))


@pytest.mark.parametrize("solver", ["lm", "gauss_newton", "dogleg"])
def test_same_optimum_as_scipy_least_squares(rng, solver):
    problem = generic_problem(rng)
    result = fit(problem, solver=solver)
    ref = scipy_fit(problem, method="lm")
    assert result.converged and result.message == "converged"
    np.testing.assert_allclose(result.value, ref.x, rtol=1e-8)
    assert result.cost == pytest.approx(2.0 * ref.cost, rel=1e-12)  # scipy's cost is chi2/2


def test_stderr_is_jacobian_covariance_scaled_by_residual_variance(rng):
    problem = generic_problem(rng)
    result = fit(problem)
    ref = scipy_fit(problem, method="lm")
    s2 = np.sum(ref.fun**2) / (63 - 4)
    cov = s2 * np.linalg.inv(ref.jac.T @ ref.jac)
    np.testing.assert_allclose(result.covariance, cov, rtol=1e-6)
    np.testing.assert_allclose(result.stderr, np.sqrt(np.diag(cov)), rtol=1e-6)
    assert result.residual_variance == pytest.approx(s2, rel=1e-9) and result.dof == 59
    np.testing.assert_allclose(np.diag(result.correlation), 1.0)
    # sigma sets weights only: a 10x sigma leaves the standard errors unchanged
    wide = fit(generic_problem(np.random.default_rng(20161771), sigma=5.0))
    np.testing.assert_allclose(wide.stderr, result.stderr, rtol=1e-6)
    assert wide.residual_variance == pytest.approx(result.residual_variance / 100, rel=1e-6)


def test_max_steps_reached_is_reported_not_raised(rng):
    result = fit(generic_problem(rng), max_steps=1)
    assert isinstance(result, FitResult) and not result.converged
    assert "maximum number of steps" in result.message
    assert result.to_json()["converged"] is False


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_robust_loss_matches_scipy_and_downweights_the_outlier(rng, loss):
    problem = generic_problem(rng, outlier=17)
    result = fit(problem, robust=loss, robust_scale=2.0)
    ref = scipy_fit(problem, method="trf", loss=loss, f_scale=2.0)
    assert result.converged and result.robust == loss
    np.testing.assert_allclose(result.value, ref.x, rtol=1e-5)
    assert 17 in [d["pose"] for d in result.downweighted]
    assert all(d["weight"] < 0.5 for d in result.downweighted)
    plain = fit(problem)
    truth_err = np.abs(result.value - TRUTH) / result.stderr
    assert np.all(truth_err < 4) and np.max(np.abs(plain.value - TRUTH)) > np.max(
        np.abs(result.value - TRUTH)
    )


def _flat_grid():
    """The paper's azimuths at elevation 0 only: tan E = 0 and sec E = 1 at every pose.

    63 poses (each azimuth seven times), the shape of the other paper-model
    tests, so the compiled solve is shared.
    """
    omega = paper_poses()[0]
    zero = np.zeros(63)
    az = np.asarray(predict_az({"az_zero": 5 * ARCSEC}, omega, zero, zero))
    az = az + np.random.default_rng(1).normal(0, ARCSEC, 63)
    return Grid(omega, zero, -omega, zero, az, zero, source="flat.csv")


def test_not_identifiable_free_set_reports_no_stderr_and_names_combinations():
    result = fit(build_problem(_flat_grid(), model="paper"))
    ident = result.identifiability
    assert not ident.identifiable and ident.rank == 1
    assert result.stderr is None and result.covariance is None and result.correlation is None
    texts = [c.text() for c in ident.combinations]
    assert "az_nonorth has no effect on the readouts of this grid" in texts
    assert (
        "az_collim + az_zero cannot be separated: az_collim acts on the readouts like az_zero"
        in texts
    )
    doc = result.to_json()
    assert doc["parameters"]["az_zero"]["stderr"] is None
    assert doc["correlation"]["matrix"] is None
    assert "NOT identifiable" in doc["identifiability"]["verdict"]
    json.dumps(doc, allow_nan=False)


def test_fit_json_layout_of_issue_4(rng):
    omega, alpha = paper_poses()
    truth = {"az_zero": 40.0, "az_nonorth": -25.0, "az_collim": 10.0}
    az = np.asarray(predict_az({k: v * ARCSEC for k, v in truth.items()}, omega, alpha, -alpha))
    az = az + rng.normal(0, 1.0, 63) * ARCSEC
    grid = Grid(omega, alpha, -omega, -alpha, az, np.zeros(63), source="g.csv")
    result = fit(build_problem(grid, model="paper"))
    doc = json.loads(json.dumps(result.to_json(), allow_nan=False))
    assert doc["model"] == "paper" and doc["converged"] is True
    assert isinstance(doc["iterations"], int) and doc["message"] == "converged"
    assert set(doc["parameters"]) == {"az_zero", "az_nonorth", "az_collim", "el_zero"}
    assert doc["parameters"]["el_zero"] == {
        "value": 0.0,
        "stderr": None,
        "unit": "arcsec",
        "free": False,
    }
    for name, value in truth.items():
        p = doc["parameters"][name]
        assert p["free"] and p["unit"] == "arcsec"
        assert abs(p["value"] - value) < 5 * p["stderr"]
    assert doc["correlation"]["names"] == ["az_zero", "az_nonorth", "az_collim"]
    assert np.shape(doc["correlation"]["matrix"]) == (3, 3)
    stages = doc["residuals"]["az"]
    assert list(stages) == ["before", "eta_only", "after"]
    assert set(stages["after"]) >= {"mean", "variance", "max", "min", "rms", "unit"}
    assert doc["identifiability"]["identifiable"] is True


def test_bad_options_raise_input_error(rng):
    problem = generic_problem(rng)
    with pytest.raises(InputError, match="solver"):
        fit(problem, solver="newton")
    with pytest.raises(InputError, match="robust"):
        fit(problem, robust="tukey")
    with pytest.raises(InputError, match="robust_scale"):
        fit(problem, robust="huber", robust_scale=-1.0)
    with pytest.raises(InputError, match="theta0"):
        fit(problem, theta0=np.zeros(3))


def test_kinematic_default_fit_recovers_a_noise_free_truth():
    from test_build import DEFAULT_PAPER_SETUP, simulated_grid
    from test_build import TRUTH as KINEMATIC_TRUTH

    result = fit(build_problem(simulated_grid(KINEMATIC_TRUTH)))
    assert result.converged and result.names == DEFAULT_PAPER_SETUP
    expect = [KINEMATIC_TRUTH[n] for n in result.names]
    np.testing.assert_allclose(result.value, expect, atol=1e-6)
    assert result.identifiability.identifiable


def test_robust_fit_of_a_grid_lists_the_outlier_pose_with_its_file_line(rng):
    omega, alpha = paper_poses()
    truth = {"az_zero": 40.0, "az_nonorth": -25.0, "az_collim": 10.0}
    az = np.asarray(predict_az({k: v * ARCSEC for k, v in truth.items()}, omega, alpha, -alpha))
    az = az + rng.normal(0, 1.0, 63) * ARCSEC
    az[20] += 60.0 * ARCSEC
    lines = np.arange(63) + 12
    grid = Grid(omega, alpha, -omega, -alpha, az, np.zeros(63), source="g.csv", lines=lines)
    problem = build_problem(grid, model="paper")
    result = fit(problem, robust="huber")
    assert result.converged
    flagged = {d["pose"]: d for d in result.downweighted}
    assert 20 in flagged and flagged[20]["line"] == 32 and flagged[20]["channel"] == "az"
    assert flagged[20]["residual"] == pytest.approx(60.0, abs=5.0)
    assert len(flagged) <= 4  # the default scale (MAD of the plain fit) spares ordinary noise
    doc = result.to_json()
    assert doc["robust"] == "huber" and doc["downweighted"][0]["pose"] in flagged
    plain = fit(problem)
    for i, name in enumerate(result.names):
        assert abs(result.value[i] - truth[name]) < abs(plain.value[i] - truth[name]) + 1.0
