"""Calibration design: criteria against independent formulas, exchange, refinement, baselines."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from isp_jax.build import build_problem
from isp_jax.data import Grid, paper_poses
from isp_jax.design import criteria
from isp_jax.design.candidates import Candidates
from isp_jax.design.criteria import CRITERIA
from isp_jax.design.exchange import exchange, random_start
from isp_jax.design.plan import design, evaluate
from isp_jax.information.covariance import predicted_covariance
from isp_jax.models import chain
from isp_jax.models.setups import load_setup

YAW_PITCH = Path(__file__).parent / "data" / "yaw_pitch.toml"


def _random_jac(seed, n=30, p=5):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, p)) * rng.uniform(0.1, 10, size=p)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_criteria_match_independent_numpy_formulas(seed):
    jac = _random_jac(seed)
    info = jac.T @ jac
    inv = np.linalg.inv(info)
    sens = np.random.default_rng(seed + 10).normal(size=(7, 2, jac.shape[1]))
    expected = {
        "D": -np.linalg.slogdet(info)[1] / jac.shape[1],
        "A": np.trace(inv),
        "E": 1.0 / np.linalg.eigvalsh(info).min(),
        "G": max(sum(s @ inv @ s for s in pose) for pose in sens),
    }
    for name, want in expected.items():
        assert CRITERIA[name].values(info, sens) == pytest.approx(want, rel=1e-9)
        traced = CRITERIA[name].traced(jnp.asarray(info), jnp.asarray(sens))
        assert float(traced) == pytest.approx(want, rel=1e-9)


def test_criteria_are_inf_for_a_singular_set():
    jac = _random_jac(3)
    jac[:, 2] = jac[:, 0] - 2 * jac[:, 1]
    for criterion in CRITERIA.values():
        sens = np.ones((2, 1, jac.shape[1]))
        assert criterion.values(jac.T @ jac, sens) == np.inf


def test_observability_indices_as_the_literature_defines_them():
    jac = _random_jac(4, n=40, p=6)
    s = np.linalg.svd(jac, compute_uv=False)
    got = criteria.observability(jac, n_poses=20)
    assert got["O1"] == pytest.approx(np.prod(s) ** (1 / 6) / np.sqrt(20), rel=1e-12)
    assert got["O2"] == pytest.approx(s.min() / s.max(), rel=1e-12)
    assert got["O3"] == pytest.approx(s.min(), rel=1e-12)
    assert got["O4"] == pytest.approx(s.min() ** 2 / s.max(), rel=1e-12)
    # O5 = 1 / trace((JᵀJ)⁻¹): the A-optimal index
    assert got["O5"] == pytest.approx(1 / np.trace(np.linalg.inv(jac.T @ jac)), rel=1e-12)


def test_predicted_stderr_is_the_fit_rule_on_a_grid_of_ideal_readouts():
    """The design's covariance is predicted_covariance of the problem a fit would build."""
    setup = load_setup("paper")
    first, second = paper_poses()
    az, el = (np.asarray(x) for x in chain.readout(setup, {}, setup.pose_commands(first, second)))
    grid = Grid.from_poses(setup, first, second, readout_az=az, readout_el=el)
    problem = build_problem(grid, sigma_arcsec=2.5)
    want = predicted_covariance(problem, problem.theta0).stderr
    from isp_jax.design.model import design_model

    dm = design_model("paper", "kinematic", None, 2.5, first, second)
    got = evaluate(dm, first, second, "D", None)
    assert dm.names == problem.names
    np.testing.assert_allclose([got.stderr_arcsec[n] for n in dm.names], want, rtol=1e-10)


def _candidates():
    from isp_jax.design.model import design_model

    f, s = np.meshgrid(np.deg2rad(np.linspace(-40, 40, 17)), np.deg2rad(np.linspace(-25, 25, 11)))
    f, s = f.ravel(), s.ravel()
    dm = design_model("paper", "kinematic", None, 1.0, f, s)
    keep = dm.visible(f, s)
    return Candidates.of(f[keep], s[keep], dm.numpy_rows(f[keep], s[keep]))


@pytest.mark.parametrize("name", ["D", "A", "E"])
def test_exchange_improves_a_random_start_and_never_worsens(name):
    cand = _candidates()
    rng = np.random.default_rng(5)
    start = random_start(cand, 12, 0.0, rng)
    before = CRITERIA[name].values(cand.info[start].sum(axis=0))
    idx, value, history = exchange(cand, start, CRITERIA[name])
    assert value < before
    assert np.all(np.diff(history) <= 0)
    assert len(set(idx.tolist())) == 12
    assert value == pytest.approx(CRITERIA[name].values(cand.info[idx].sum(axis=0)), rel=1e-9)


def test_exchange_keeps_the_minimum_spacing():
    cand = _candidates()
    start = random_start(cand, 10, 12.0, np.random.default_rng(1))
    idx, _, _ = exchange(cand, start, CRITERIA["D"], min_spacing=12.0)
    d = cand.distance[np.ix_(idx, idx)] + np.diag(np.full(len(idx), np.inf))
    assert d.min() >= 12.0


@pytest.mark.slow
def test_design_of_21_beats_the_papers_63_in_the_full_envelope():
    """Exchange only (the quick version): every term better than the paper's grid."""
    d = design(n_poses=21, restarts=1, refine_steps=0)
    paper = d.baselines["paper_grid"]
    assert paper.n_poses == 63 and d.result.n_poses == 21
    for name in d.names:
        assert d.result.stderr_arcsec[name] < paper.stderr_arcsec[name], name
    assert d.result.criterion_value < d.baselines["uniform"].criterion_value
    assert np.all(d.dm.visible(d.first_rad, d.second_rad))


@pytest.mark.slow
def test_design_for_a_toml_setup():
    d = design(setup=str(YAW_PITCH), n_poses=8, restarts=2, refine_steps=0, noise_arcsec=2.0)
    assert d.dm.setup.name == "yaw_pitch"
    assert all(np.isfinite(v) for v in d.result.stderr_arcsec.values())
    pitch = np.degrees(d.second_rad)
    assert pitch.min() >= -60 - 1e-9 and pitch.max() <= 60 + 1e-9
    # the predicted errors scale with the noise
    d1 = design(setup=str(YAW_PITCH), n_poses=8, restarts=2, refine_steps=0, noise_arcsec=1.0)
    ratio = [d.result.stderr_arcsec[n] / d1.result.stderr_arcsec[n] for n in d.names]
    np.testing.assert_allclose(ratio, 2.0, rtol=1e-8)


def test_design_for_tpoint_altaz_terms():
    d = design(model="tpoint", envelope="-180:180,15:85", n_poses=12, restarts=2, refine_steps=0)
    assert d.names == ("IA", "IE", "NPAE", "CA", "AN", "AW", "TF", "TX")
    assert all(np.isfinite(v) for v in d.result.stderr_arcsec.values())
    assert d.baselines["paper_grid"] is None  # the paper's poses are not in this envelope
    el = np.degrees(d.second_rad)
    assert el.min() >= 15 - 1e-9 and el.max() <= 85 + 1e-9


def test_given_poses_augmented():
    setup = load_setup("paper")
    first, second = paper_poses()
    az, el = (np.asarray(x) for x in chain.readout(setup, {}, setup.pose_commands(first, second)))
    grid = Grid.from_poses(setup, first, second, readout_az=az, readout_el=el)
    d = design(n_poses=4, given=grid, restarts=1, refine_steps=0)
    paper = d.baselines["paper_grid"]  # the paper's poses, given twice: still a baseline
    assert d.result.n_poses == 4 and d.to_json()["n_given"] == 63
    alone = design(n_poses=4, restarts=1, refine_steps=0, envelope="-20:20,-20:10")
    assert max(d.result.stderr_arcsec.values()) < max(
        alone.baselines["paper_grid"].stderr_arcsec.values()
    )
    assert paper is not None


@pytest.mark.slow
def test_refinement_never_worsens_and_all_criteria_run():
    for name in ("D", "A", "E", "G"):
        d = design(n_poses=21, criterion=name, restarts=2, refine_steps=60)
        assert d.result.criterion_value <= d.exchange_value + 1e-12 * abs(d.exchange_value)
        paper = d.baselines["paper_grid"]
        assert all(d.result.stderr_arcsec[n] < paper.stderr_arcsec[n] for n in d.names)


def test_g_sensitivities_agree_with_the_apply_packages_error_sensitivity():
    """G's envelope rows (the chain's Jacobian) = apply's d(predicted error)/d(terms)."""
    from isp_jax.apply.prediction import error_sensitivity
    from isp_jax.design.model import design_model

    setup = load_setup("paper")
    first, second = paper_poses()
    first, second = first * 1.7, second * 1.3  # off the paper's grid
    az, el = (np.asarray(x) for x in chain.readout(setup, {}, setup.pose_commands(first, second)))
    grid = Grid.from_poses(setup, first, second, readout_az=az, readout_el=el)
    problem = build_problem(grid)
    dm = design_model("paper", "kinematic", None, 2.0, first, second)
    rows = dm.numpy_rows(first, second) * dm.noise_arcsec
    theirs = np.asarray(error_sensitivity(problem, grid.commands))
    np.testing.assert_allclose(np.abs(rows), np.abs(theirs), rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_smallest_design_reaches_the_target():
    from isp_jax.design import smallest_design

    d = smallest_design(350.0, setup=str(YAW_PITCH), noise_arcsec=2.0, restarts=2)
    assert max(d.result.stderr_arcsec.values()) <= 350.0
    assert d.to_json()["target_arcsec"] == 350.0
    fewer = design(
        setup=str(YAW_PITCH), noise_arcsec=2.0, n_poses=d.result.n_poses // 2, restarts=2
    )
    assert max(fewer.result.stderr_arcsec.values()) > 350.0
