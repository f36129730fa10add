"""Monte Carlo coverage of the prediction bands at held-out poses.

Many grids are simulated from one truth (:func:`isp_jax.simulate_grid`'s noise model:
independent Gaussian readout noise), each is fitted (:func:`isp_jax.fit_batch`), and the
68 % / 95 % bands of the predicted error at poses that were not measured must cover the
truth's error at about those rates. The covariance of each grid's fit is the one rule's
(:func:`isp_jax.information.covariance.predicted_covariance` at the grid's solution, scaled
by its residual variance), as ``fit`` reports it.
"""

import numpy as np
import pytest

from isp_jax import build_problem, fit_batch, simulate_grid
from isp_jax.apply.model import CalibrationModel
from isp_jax.data import parse_grid_spec
from isp_jax.information.covariance import predicted_covariance
from isp_jax.units import ARCSEC

TRUTH = {"ac_zero_az": -40.0, "ac_zero_el": 25.0, "platform_el_tilt_y": 150.0,
         "platform_az_tilt_y": -90.0, "platform_el_zero": 30.0}  # fmt: skip
NOISE = 2.0


def _coverage(n_grids: int, spec: str, seed: int):
    poses = parse_grid_spec(spec)
    grid = simulate_grid(truth_arcsec=TRUTH, poses=poses)
    # the default free set, and only the readouts stacked, in chunks of 35 grids: on the
    # paper's poses the batch program of test_fitting_batch's kinematic_batch, which the
    # suite then compiles once
    problem = build_problem(grid)
    rng = np.random.default_rng(seed)
    stack = dict(problem.data)
    for ch in ("az", "el"):
        clean = np.asarray(problem.data[f"readout_{ch}"])
        stack[f"readout_{ch}"] = clean + NOISE * ARCSEC * rng.standard_normal((n_grids, clean.size))
    batch = fit_batch(problem, stack, chunk_size=35)
    assert np.all(batch.converged)
    # held-out poses: between and beyond the measured ones
    held_out = problem.setup.pose_commands(np.deg2rad([-17.5, -2.5, 12.5, 25.0, 7.5]),
                                           np.deg2rad([-12.5, 2.5, -7.5, 15.0, -25.0]))  # fmt: skip
    truth = CalibrationModel.from_problem(problem, [TRUTH.get(n, 0.0) for n in problem.names])
    true_error = truth.predict(held_out)
    hits = {"68": [], "95": []}
    for i in range(n_grids):
        # the Jacobian depends on the poses and the solution, not on the readouts
        cov = predicted_covariance(problem, batch.value[i]).covariance
        cov = cov * batch.residual_variance[i]
        model = CalibrationModel.from_problem(problem, batch.value[i], covariance=cov)
        pred = model.predict(held_out, uncertainty=True, method="linear")
        for ch, true in (("az", true_error.error_az), ("el", true_error.error_el)):
            for level in hits:
                lo, hi = pred.bands[ch][f"lo{level}"], pred.bands[ch][f"hi{level}"]
                hits[level].append((lo <= true) & (true <= hi))
    cover = {k: float(np.mean(v)) for k, v in hits.items()}
    print(f"coverage over {n_grids} grids: {cover}")
    return cover


def test_bands_cover_the_truth_at_held_out_poses():
    cover = _coverage(120, "paper", seed=1)
    # 120 grids: the binomial sd of a rate is 0.043 (68 %) and 0.02 (95 %) per grid;
    # the poses of one grid are correlated, so allow about 2.5 of those
    assert abs(cover["68"] - 0.6827) < 0.10, cover
    assert abs(cover["95"] - 0.95) < 0.05, cover


@pytest.mark.slow
def test_bands_cover_the_truth_at_held_out_poses_many_grids():
    cover = _coverage(800, "paper", seed=2)
    assert abs(cover["68"] - 0.6827) < 0.04, cover
    assert abs(cover["95"] - 0.95) < 0.02, cover
