"""Sequential design: ``isp-jax design --given measured.csv --from model.json`` plans the
next poses around what the measured poses have taught (the fitted model as the prior)."""

import json

import numpy as np
import pytest

from isp_jax import build_problem, fit
from isp_jax.apply.model import CalibrationModel
from isp_jax.cli import main
from isp_jax.data import MAX_READOUT_DEG, read_grid, write_grid
from isp_jax.models import chain
from isp_jax.models.setups import load_setup
from isp_jax.simulate import simulate_grid
from isp_jax.units import ARCSEC

TRUTH = {"ac_zero_az": 820.0, "ac_zero_el": -400.0, "platform_az_zero": 300.0,
         "platform_el_zero": -250.0, "platform_el_tilt_y": 150.0,
         "platform_az_tilt_x": 90.0}  # fmt: skip


@pytest.fixture(autouse=True)
def _no_persistent_cache(monkeypatch):
    monkeypatch.setenv("ISP_JAX_CACHE_DIR", "off")


def test_from_needs_the_measured_poses(tmp_path):
    code = main(["design", "--n-poses", "3", "--from", str(tmp_path / "model.json"),
                 "--out", str(tmp_path / "next")])  # fmt: skip
    assert code == 2 and not (tmp_path / "next").exists()


@pytest.mark.slow  # whole processes or long CLI runs: the slow tier
def test_next_poses_are_readable_for_the_fitted_gimbal_and_add_to_the_measured(tmp_path):
    az, el = np.meshgrid(np.arange(-20.0, 21.0, 10.0), np.arange(-20.0, 21.0, 20.0))
    poses = (np.deg2rad(az.ravel()), np.deg2rad(el.ravel()))
    grid = simulate_grid(truth_arcsec=TRUTH, noise_arcsec=1.0, seed=2, poses=poses)
    write_grid(tmp_path / "measured.csv", grid)
    result = fit(build_problem(grid, sigma_arcsec=1.0))
    CalibrationModel.from_fit(result).save(tmp_path / "model.json")
    out = tmp_path / "next"
    argv = ["design", "--n-poses", "4", "--given", str(tmp_path / "measured.csv"), "--from",
            str(tmp_path / "model.json"), "--free", ",".join(result.names),
            "--resolution-deg", "1", "--restarts", "2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    js = json.loads((out / "design.json").read_text(encoding="utf-8"))
    assert js["n_given"] == 15 and js["n_poses"] == 4
    assert js["constraints"]["prior"]["kind"] == "gaussian"
    nxt = read_grid(out / "design.csv", "paper")
    setup = load_setup("paper")
    errors = {k: v * ARCSEC for k, v in TRUTH.items()}
    a, e = chain.readout(setup, errors, nxt.commands)  # the true gimbal reads them
    assert np.max(np.abs(np.degrees(np.stack([a, e])))) <= MAX_READOUT_DEG
    # the measured poses' information is counted: the combined plan beats the measured one
    before = np.max(result.stderr) / np.sqrt(result.residual_variance)
    assert max(js["predicted_stderr_arcsec"].values()) < before


@pytest.mark.slow  # one campaign of experiments/sequential_design.py: minutes
def test_a_sequential_campaign_reaches_the_target_with_fewer_poses_than_the_fixed_plan():
    """The experiment's campaign 0 (truth within +-820 arcsec, 1 arcsec noise, 1 deg
    lattice, target 1 arcsec): every measured pose readable by the true gimbal, the
    target reached, and with fewer poses than the fixed robust plan needs."""
    import importlib.util
    from pathlib import Path

    from isp_jax.design.plan import smallest_design

    script = Path(__file__).resolve().parents[1] / "experiments" / "sequential_design.py"
    spec = importlib.util.spec_from_file_location("sequential_design_experiment", script)
    exp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(exp)
    fixed = smallest_design(exp.TARGET, constraints=exp._box, restarts=3,
                            noise_arcsec=exp.NOISE)  # fmt: skip
    assert max(fixed.result.stderr_arcsec.values()) <= exp.TARGET
    seq = exp.campaign(0)
    assert seq["n_poses"] is not None and seq["n_poses"] < fixed.result.n_poses
    assert seq["rounds"][-1]["worst_stderr_arcsec"] <= exp.TARGET
    assert max(r["largest_readout_deg"] for r in seq["rounds"]) <= MAX_READOUT_DEG
