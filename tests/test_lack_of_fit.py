"""Repeated readings and per-pose sigmas in the grid CSV (isp_jax.data), and the lack-of-fit
test they make possible (isp_jax.fitting.lack_of_fit): against numpy and scipy written
here, and its false-alarm rate measured by simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

import isp_jax as ij
from isp_jax.data import Grid, average_repeats, read_grid, write_grid
from isp_jax.errors import InputError
from isp_jax.fitting.lack_of_fit import ALPHA, f_survival, lack_of_fit

ARCSEC = math.pi / 648000
TRUTH = {"ac_zero_az": -300.0, "ac_zero_el": 40.0, "platform_az_zero": 60.0,
         "platform_el_zero": -120.0, "platform_el_tilt_y": 150.0, "platform_el_tilt_z": 45.0,
         "platform_az_tilt_x": 90.0, "platform_az_tilt_y": -90.0}  # fmt: skip


def _repeated(seed: int, k: int = 2, systematic_arcsec: float = 0.0) -> Grid:
    """The paper's 63 poses read ``k`` times each (1 arcsec of noise), plus a systematic
    azimuth error no term of the model can take up (``cos(12 Ω + 9 α)``)."""
    grids = [ij.simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=seed * 10 + i)
             for i in range(k)]  # fmt: skip
    omega, alpha = grids[0].commands["turntable_az"], grids[0].commands["turntable_el"]
    extra = systematic_arcsec * ARCSEC * np.cos(12 * omega + 9 * alpha)
    commands = {c: np.concatenate([g.commands[c] for g in grids]) for c in grids[0].commands}
    return Grid(commands, np.concatenate([g.readout_az + extra for g in grids]),
                np.concatenate([g.readout_el for g in grids]))  # fmt: skip


def test_f_survival_is_scipys():
    for f, d1, d2 in [(0.5, 3, 7), (1.0, 118, 126), (2.5, 10, 4), (6.0, 1, 1)]:
        assert f_survival(f, d1, d2) == pytest.approx(stats.f.sf(f, d1, d2), rel=1e-9)


def test_repeated_rows_are_averaged_and_their_scatter_kept(tmp_path):
    """Three readings of one pose and one of another, unweighted, then weighted by σ
    columns: the means, the mean's σ and the scatter are numpy's."""
    path = tmp_path / "grid.csv"
    path.write_text(
        "turntable_az_deg,turntable_el_deg,readout_az_arcsec,readout_el_arcsec\n"
        "0,0,10,1\n5,0,20,2\n0,0,13,\n0,0,16,4\n"
    )
    grid = read_grid(path)
    assert grid.n_poses == 2 and list(grid.lines) == [1 + 1, 2 + 1]
    np.testing.assert_allclose(grid.readout_az / ARCSEC, [13.0, 20.0])
    np.testing.assert_allclose(grid.readout_el / ARCSEC, [2.5, 2.0])  # the empty cell left out
    assert list(grid.repeats.count["az"]) == [3, 1] and list(grid.repeats.count["el"]) == [2, 1]
    assert grid.repeats.pure_error("az", ARCSEC) == pytest.approx((18.0, 2))
    assert grid.repeats.pure_error("el", ARCSEC) == pytest.approx((4.5, 1))
    assert grid.repeats.lines == ((2, 4, 5), (3,))
    weighted = tmp_path / "weighted.csv"
    weighted.write_text(
        "turntable_az_deg,turntable_el_deg,readout_az_arcsec,sigma_az_arcsec\n"
        "0,0,10,1\n0,0,16,2\n5,0,20,0.5\n"
    )
    grid = read_grid(weighted)
    w = np.array([1.0, 0.25])
    mean = np.sum(w * [10.0, 16.0]) / np.sum(w)
    np.testing.assert_allclose(grid.readout_az / ARCSEC, [mean, 20.0])
    np.testing.assert_allclose(grid.sigma_az / ARCSEC, [np.sum(w) ** -0.5, 0.5])
    chi2, dof = grid.repeats.pure_error("az")
    assert dof == 1 and chi2 == pytest.approx(np.sum(w * (np.array([10.0, 16.0]) - mean) ** 2))


@pytest.mark.parametrize(("body", "match"), [
    ("0,0,10,\n", "needs its sigma"),
    ("0,0,10,-1\n", "needs its sigma"),
])  # fmt: skip
def test_a_measured_readout_needs_a_positive_sigma(tmp_path, body, match):
    path = tmp_path / "grid.csv"
    path.write_text("turntable_az_deg,turntable_el_deg,readout_az_arcsec,sigma_az_arcsec\n"
                    + body)  # fmt: skip
    with pytest.raises(InputError, match=match):
        read_grid(path)


def test_sigma_columns_weight_the_fit_and_round_trip(tmp_path):
    """σ per pose (some poses 10 times noisier): the fit's weights are 1/σ², its χ² is
    numpy's; written and read back, the grid is the same."""
    grid = ij.simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=5)
    sigma = np.where(np.arange(grid.n_poses) % 3 == 0, 10.0, 1.0) * ARCSEC
    grid = Grid(grid.commands, grid.readout_az, grid.readout_el, sigma_az=sigma,
                sigma_el=sigma)  # fmt: skip
    assert read_grid(write_grid(tmp_path / "g.csv", grid)) == grid
    problem = ij.build_problem(grid)
    np.testing.assert_allclose(problem.data["sigma"], np.tile(sigma / ARCSEC, 2))
    assert problem.info.sigma_stated  # the verdict checks the scatter against it
    result = ij.fit(problem)
    whitened = result.residuals / np.tile(sigma / ARCSEC, 2)
    assert result.cost == pytest.approx(np.sum(whitened**2), rel=1e-9)


def test_an_adequate_model_passes_and_a_missed_error_is_not_trusted():
    """The F statistic from numpy (residuals at the means, weighted k/σ², against the
    readings' scatter about them) and scipy's tail; a systematic error of 3 arcsec that
    no term can take up fails the test and the verdict."""
    raw = _repeated(1)
    grid = average_repeats(raw)
    result = ij.fit(ij.build_problem(grid))
    test = lack_of_fit(result)
    assert test is not None and test.n_repeated_poses == 63
    readings = np.stack([raw.readout_az.reshape(2, -1), raw.readout_el.reshape(2, -1)])
    pure = float(np.sum((readings - readings.mean(axis=1, keepdims=True)) ** 2)) / ARCSEC**2
    assert test.chi2_pure == pytest.approx(pure, rel=1e-9) and test.dof_pure == 126
    lack = float(np.sum(2 * result.residuals**2))  # each mean weighs as two readings
    assert test.chi2_lack == pytest.approx(lack, rel=1e-9) and test.dof_lack == 126 - 8
    f = (lack / 118) / (pure / 126)
    assert test.f == pytest.approx(f, rel=1e-9)
    assert test.p_value == pytest.approx(stats.f.sf(f, 118, 126), rel=1e-6)
    assert test.noise_arcsec == pytest.approx(math.sqrt(pure / 126), rel=1e-9)
    assert result.verdict.trusted and any("lack of fit" in n for n in result.verdict.notes)
    missed = ij.fit(ij.build_problem(average_repeats(_repeated(1, systematic_arcsec=3.0))))
    assert lack_of_fit(missed).p_value < ALPHA
    assert not missed.verdict.trusted
    assert any("misses a systematic error" in r for r in missed.verdict.reasons)


def test_no_repeated_pose_no_test():
    result = ij.fit(ij.build_problem(ij.simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0)))
    assert lack_of_fit(result) is None and result.to_json()["lack_of_fit"] is None


@pytest.mark.slow
def test_false_alarm_rate_on_adequate_models():
    """400 simulated grids of 63 poses read twice, the model the truth's: the test at 5 %
    rejects 5 % of them (binomial: 20 expected, sd 4.4; within 3.5 sd), and at the
    verdict's ALPHA almost none."""
    p = np.array([lack_of_fit(ij.fit(ij.build_problem(average_repeats(_repeated(100 + s)))))
                  .p_value for s in range(400)])  # fmt: skip
    n = p.size
    sd = math.sqrt(n * 0.05 * 0.95)
    assert abs(np.sum(p < 0.05) - 0.05 * n) < 3.5 * sd
    assert np.sum(p < ALPHA) <= 3  # expected 0.4
