"""A design delivers the standard errors it predicts: simulated campaigns fitted in a batch."""

import numpy as np
import pytest

import isp_jax as ij
from isp_jax.design import design
from isp_jax.models import chain
from isp_jax.units import ARCSEC


@pytest.mark.slow
def test_empirical_spread_at_a_design_matches_the_prediction():
    """400 campaigns: the sd of fitted - truth within 15 % of the predicted stderr per term
    (the sampling error of an sd from 400 draws is 3.5 %)."""
    noise, n = 4.0, 400
    d = design(n_poses=21, noise_arcsec=noise, restarts=1, refine_steps=0)
    # the grid is only the problem's template (its poses: the readouts are drawn below);
    # noise-free, since the plan's poses may read within a few noise sd of the field's edge
    grid = ij.simulate_grid(noise_arcsec=0.0, seed=3, poses=(d.first_rad, d.second_rad))
    problem = ij.build_problem(grid, free=list(d.names), sigma_arcsec=noise)
    rng = np.random.default_rng(21)
    truth = rng.normal(0.0, 40.0, (n, len(d.names)))
    errors = {k: truth[:, i : i + 1] * ARCSEC for i, k in enumerate(d.names)}
    commands = {k: np.asarray(v)[None, :] for k, v in problem.data["commands"].items()}
    az, el = (np.asarray(x) for x in chain.readout("paper", errors, commands))
    draws = rng.normal(0.0, noise * ARCSEC, (2, *az.shape))
    stack = dict(problem.data) | {"readout_az": az + draws[0], "readout_el": el + draws[1]}
    result = ij.fit_batch(problem, stack)
    assert np.all(result.converged)
    empirical = np.std(result.value - truth, axis=0, ddof=1)
    predicted = np.array([d.result.stderr_arcsec[k] for k in d.names])
    np.testing.assert_allclose(empirical / predicted, 1.0, atol=0.15)
    # and a wrong prediction (the paper grid's) is far off: the test can fail
    paper = np.array([d.baselines["paper_grid"].stderr_arcsec[k] for k in d.names])
    assert np.max(np.abs(empirical / paper - 1.0)) > 0.5
