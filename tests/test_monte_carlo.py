"""A small Monte Carlo of calibration campaigns: the fit's standard errors are honest.

``experiments/monte_carlo.py`` at 300 campaigns (the experiment runs >= 1000): the
paper's 63-pose grid, 8 default free terms ~ N(0, 300 arcsec), 5 arcsec readout noise,
all fitted in one ``fit_batch`` call. ``(fitted - truth) / stderr`` must then look like
Student's t with 118 dof: coverage of ±1σ and ±2σ near 68.1% and 95.2%. A wrong
standard error (the unscaled ``(JᵀJ)⁻¹`` with σ = 1 arcsec when the noise is 5) must
fail the same check, so the test has the power to see a mistake.
"""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

N_CAMPAIGNS = 300
SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "monte_carlo.py"


def _load_experiment():
    spec = importlib.util.spec_from_file_location("monte_carlo_experiment", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def campaigns():
    mc = _load_experiment()
    # the default batch solver in chunks of 35 grids: the program of test_fitting_batch's
    # kinematic_batch (the same problem and stack), which the suite then compiles once
    return mc, mc.run_campaigns(N_CAMPAIGNS, seed=7, solver="chord", chunk_size=35)


def _pooled_coverage(z: np.ndarray, k: float) -> float:
    return float(np.mean(np.abs(z) <= k))


def test_monte_carlo_coverage_of_1_and_2_sigma_matches_student_t(campaigns):
    _, summary = campaigns
    z = np.asarray(summary["z"])
    assert summary["n_used"] >= 0.99 * N_CAMPAIGNS
    assert z.shape == (summary["n_used"], 8)
    expected = summary["expected_coverage"]
    assert expected["1sigma"] == pytest.approx(0.681, abs=1e-3)
    assert expected["2sigma"] == pytest.approx(0.952, abs=1e-3)
    # Pooled over 8 terms x 300 campaigns (terms are correlated within a campaign, so the
    # binomial sd is an underestimate: bounds of 4 binomial sd of a single term's 300).
    for k in (1, 2):
        p = expected[f"{k}sigma"]
        tol = 4 * np.sqrt(p * (1 - p) / N_CAMPAIGNS)
        assert abs(_pooled_coverage(z, k) - p) < tol
    for name, t in summary["terms"].items():
        p1 = expected["1sigma"]
        assert abs(t["coverage_1sigma"] - p1) < 5 * np.sqrt(p1 * (1 - p1) / N_CAMPAIGNS), name
        assert 0.85 < t["spread_over_stderr"] < 1.15, name
        assert abs(t["bias_arcsec"]) < 5 * t["bias_se_arcsec"], name


def test_monte_carlo_check_rejects_unscaled_standard_errors(campaigns):
    """Assume σ = 1 arcsec (noise is 5) and skip the s² scaling: the check must fail.

    The campaigns are fitted with σ = 5 arcsec; ``stderr / sqrt(s²)`` is the unscaled
    ``(JᵀJ)⁻¹`` error for that σ, and with σ = 1 assumed it is 5 times smaller again.
    """
    _, summary = campaigns
    z = np.asarray(summary["z"])
    s2 = np.asarray(summary["residual_variance"])
    assert np.mean(s2) == pytest.approx(1.0, abs=0.05)  # σ = noise: s² near 1
    z_wrong = z * 5.0 * np.sqrt(s2)[:, None]
    p = summary["expected_coverage"]["1sigma"]
    assert abs(_pooled_coverage(z_wrong, 1) - p) > 0.4


def test_monte_carlo_term_summary_of_known_gaussian_errors():
    """The summary itself on exact N(0, 2) errors with stderr 2: coverage 68.3%, ratio 1."""
    mc = _load_experiment()
    error = np.random.default_rng(1).normal(0.0, 2.0, 20000)
    t = mc.term_summary(error, np.full(error.size, 2.0))
    assert t["coverage_1sigma"] == pytest.approx(0.6827, abs=0.01)
    assert t["coverage_2sigma"] == pytest.approx(0.9545, abs=0.005)
    assert t["spread_over_stderr"] == pytest.approx(1.0, abs=0.02)
    assert abs(t["bias_arcsec"]) < 4 * t["bias_se_arcsec"]


TWO_PROCESSES = """
import sys
sys.path.insert(0, {experiments!r})
import monte_carlo
pid, port, out = sys.argv[1], sys.argv[2], sys.argv[3]
sys.exit(monte_carlo.main(["--n", "1000", "--seed", "11", "--solver", "gauss_newton_fixed",
                           "--distributed", "--coordinator", f"localhost:{{port}}",
                           "--num-processes", "2", "--process-id", pid, "--out", out]))
"""


@pytest.mark.slow
def test_the_campaign_study_is_one_command_under_jax_distributed(tmp_path):
    import json

    from helpers import run_two_processes

    outs = [tmp_path / "p0", tmp_path / "p1"]
    run_two_processes(TWO_PROCESSES.format(experiments=str(SCRIPT.parent)), outs, timeout=600)
    assert not outs[1].exists()  # process 0 writes, the others only compute
    got = json.loads((outs[0] / "monte_carlo.json").read_text())
    one = _load_experiment().run_campaigns(1000, seed=11, solver="gauss_newton_fixed")
    assert got["n_used"] == one["n_used"] and got["n_campaigns"] == 1000
    for name, term in one["terms"].items():  # the one-process study, number for number
        for key, value in term.items():
            assert got["terms"][name][key] == value, (name, key)
    assert (outs[0] / "monte_carlo.png").stat().st_size > 10_000
